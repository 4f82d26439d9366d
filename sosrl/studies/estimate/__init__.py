"""``sosrl study STUDY --estimate``: a study's wall time and peak memory on this machine,
predicted from short calibrations of the trainer's own loop, nothing written (the rules, and
how close they come: docs/studies.md, "Estimating a study"). In the order they run:
:mod:`~sosrl.studies.estimate.study` (the plan and totals),
:mod:`~sosrl.studies.estimate.calibrate` (the calibrations),
:mod:`~sosrl.studies.estimate.price` (a training's prediction, with
:mod:`~sosrl.studies.estimate.spread` for its runs' spread and
:mod:`~sosrl.studies.estimate.lengths` for its tests' episode lengths),
:mod:`~sosrl.studies.estimate.table` (the printed table)."""

from sosrl.studies.estimate.calibrate import Calibrator
from sosrl.studies.estimate.study import StudyEstimate, estimate_study
from sosrl.studies.estimate.table import format_estimate

__all__ = ["Calibrator", "StudyEstimate", "estimate_study", "format_estimate"]
