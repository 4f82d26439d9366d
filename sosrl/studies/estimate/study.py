"""A study's prediction: planned as a run plans it, each training priced, the trainings
scheduled over the workers, the study's wall time and peak memory (see
:mod:`sosrl.studies.estimate`)."""

from __future__ import annotations

from pathlib import Path

from sosrl.studies.config import Cell, StudyConfig
from sosrl.studies.estimate.calibrate import Calibrator, rss_bytes
from sosrl.studies.estimate.price import Pricer, StudyEstimate
from sosrl.studies.estimate.schedule import Workers, end_of, peak_at_once, schedule
from sosrl.studies.estimate.table import study_notes
from sosrl.studies.layout import cell_dir, cell_state
from sosrl.studies.runner import planned_here, trainings_to_do
from sosrl.studies.status import study_status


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
    wall time and peak memory from calibrations on this machine (see
    :mod:`sosrl.studies.estimate`). Nothing is written."""
    workers = workers or Workers()
    calibrator = calibrator or Calibrator()
    base = rss_bytes()
    study_dir, cells = planned_here(study, scale, overrides, out, workers.local)  # as run_study
    spec = study.at(scale)[2]
    slots, slot_bytes = workers.slots, workers.slot_bytes
    _, todo, _ = trainings_to_do(study_dir, cells, pack, pack_max, slots, slot_bytes)
    states = {c.id: cell_state(cell_dir(study_dir, c.id)) for c in cells}
    done_steps = _steps_done(study_dir, cells)
    slowdown = 1.0
    if workers.cores:
        slowdown = max(1.0, workers.slots * threads / workers.cores)
    pricer = Pricer(calibrator, spec, slowdown, base)
    trainings = [pricer.training(unit, study_dir, states, done_steps) for unit in todo]
    slots = schedule([t.seconds for t in trainings], workers.slots)
    slots_most = schedule([t.most_seconds for t in trainings], workers.slots)
    for t, s, m in zip(trainings, slots, slots_most, strict=True):
        t.slot, t.slot_most = s, m
    peaks = [t.peak_bytes for t in trainings]
    if workers.local or workers.remote:  # this process, or a remote worker: the largest one
        peak = max(peaks, default=base)
    else:  # the driver, and every worker with its base or its training
        peak = base + peak_at_once(slots, peaks, base, workers.slots)
    est = StudyEstimate(
        name=study_dir.name,
        study_dir=study_dir,
        cells=len(cells),
        trainings=trainings,
        workers=workers,
        threads=threads,
        device=cells[0].config.train.device,
        slowdown=slowdown,
        wall_s=end_of(slots),
        wall_most_s=end_of(slots_most),
        peak_bytes=peak,
        base_bytes=base,
        calibration_s=calibrator.spent,
        trainings_calibrated=len(calibrator.trainings),
        tests_calibrated=len(calibrator.tests),
        cache_hits=calibrator.hits,
        done=[c.id for c in cells if states[c.id] == "done"],
    )
    est.notes = study_notes(est)
    return est


def _steps_done(study_dir: Path, cells: list[Cell]) -> dict[str, int]:
    """Env steps each unfinished cell's training has done (its checkpoint's), by cell id."""
    if not study_dir.is_dir():
        return {}
    rows = study_status(study_dir, cells)
    return {r["cell"]: int(r["env_steps"]) for r in rows if r["state"] != "done"}
