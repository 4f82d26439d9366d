"""A study's prediction: planned as a run plans it, each training priced, the trainings handed
out to the workers as a Dask scheduler hands them out, the study's wall time and peak memory."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from sosrl.studies.cluster import Slot, Workers, end_of, peak_at_once, schedule
from sosrl.studies.config import StudyConfig
from sosrl.studies.estimate.calibrate import Calibrator
from sosrl.studies.estimate.price import Pricer, TrainingEstimate
from sosrl.studies.layout import cell_dir, cell_state
from sosrl.studies.runner import planned_here, trainings_to_do
from sosrl.studies.status import study_status
from sosrl.trainers.memory import resident_bytes


@dataclass
class StudyEstimate:
    """A study's prediction: its trainings (each with its :class:`Slot`), where they run,
    the measured factors applied, the totals, what the calibrations cost."""

    name: str
    cells: int
    trainings: list[TrainingEstimate]
    slots: list[Slot]
    workers: Workers
    threads: int
    device: str
    side_by_side: float
    wall_s: float
    wall_most_s: float
    peak_bytes: int
    base_bytes: int
    calibrator: Calibrator
    done: list[str] = field(default_factory=list)
    """Cells with nothing left to do."""


def estimate_study(
    study: StudyConfig,
    scale: str,
    overrides: list[str],
    out: Path,
    *,
    workers: Workers | None = None,
    pack: bool = True,
    pack_max: int | None = None,
    threads: int = 1,
    calibrator: Calibrator | None = None,
) -> StudyEstimate:
    """Plan ``study`` as :func:`~sosrl.studies.runner.run_study` would (the same refusals of
    bad input, the same cells, packs and order) and predict every training's and the study's
    wall time and peak memory from calibrations on this machine. Nothing is written."""
    workers, cal = workers or Workers(), calibrator or Calibrator()
    base = resident_bytes()
    study_dir, cells = planned_here(study, scale, overrides, out, workers.local)  # as run_study
    _, todo, _ = trainings_to_do(
        study_dir, cells, pack, pack_max, workers.slots, workers.slot_bytes
    )
    resumes = {}
    if study_dir.is_dir():  # each unfinished cell's checkpoint, its env steps
        rows = study_status(study_dir, cells)
        resumes = {r["cell"]: int(r["env_steps"]) for r in rows if r["state"] != "done"}
    side = 1.0
    if workers.cores and todo:  # a local cluster: its workers share this machine
        side = cal.side_by_side([c.config for c in todo[0]], workers.slots, threads)
    pricer = Pricer(cal, study.at(scale)[2], side, base)
    trainings = [pricer.training(unit, study_dir, resumes) for unit in todo]
    slots = schedule([t.seconds for t in trainings], workers.slots)
    most = schedule([t.most_seconds for t in trainings], workers.slots)
    peaks = [t.peak_bytes for t in trainings]
    if workers.local or workers.remote:  # this process, or a remote worker: the largest one
        peak = max(peaks, default=base)
    else:  # the driver, and every worker with its base or its training
        peak = base + peak_at_once(slots, peaks, base, workers.slots)
    return StudyEstimate(
        study_dir.name, len(cells), trainings, slots, workers, threads,
        cells[0].config.train.device, side, end_of(slots), end_of(most), peak, base, cal,
        [c.id for c in cells if cell_state(cell_dir(study_dir, c.id)) == "done"],
    )  # fmt: skip
