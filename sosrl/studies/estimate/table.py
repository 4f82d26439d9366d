"""The estimate as ``sosrl study --estimate`` prints it: what its figures rest on, for the
study at hand (:func:`study_notes`), and the table of trainings, cells and the study's totals
(:func:`format_estimate`)."""

from __future__ import annotations

from sosrl.studies.estimate.calibrate import CALIBRATION_SECONDS, CALIBRATION_STEPS
from sosrl.studies.estimate.price import (
    COMPILE_SECONDS,
    MOSTLY,
    CellEstimate,
    StudyEstimate,
    TrainingEstimate,
    compiled_speedup,
)

SIDE_BY_SIDE = (1.1, 1.4)
"""How much slower two trainings ran side by side than alone on this project's 2-core VM
(docs/cluster.md): quoted in the output of a local cluster's estimate, not applied."""


def study_notes(est: StudyEstimate) -> list[str]:
    """What the figures rest on, for the study at hand."""
    notes = [*_step_notes(est)]
    wall = _wall_note(est)
    if wall:
        notes.append(wall)
    notes.append(
        "eval s: the greedy test ending the training and the study's tests (noise levels × "
        "team sizes × network sets × episodes, in transfer_test's batches), each batch counted "
        "at its step cap with min(eval.sets, runs) sets, every world stepped: an upper bound (a "
        "batch ends with its slowest episode and stops stepping its finished worlds once half "
        "have ended; box-pushing tests only the runs that passed their greedy test)."
    )
    notes += _memory_notes(est)
    if any(t.resumes_at for t in est.trainings):
        notes.append("a training with a checkpoint is counted from its step there.")
    writes = sum(t.checkpoints for t in est.trainings)
    notes.append(
        "left out: the start of the process"
        + (" and of the Dask cluster" if not est.workers.local else "")
        + ", TensorBoard's writes, checkpoint writes (train.checkpoint_every"
        + (f"; {writes:,} in all here" if writes else "")
        + ") and episode videos."
    )
    return notes


def _step_notes(est: StudyEstimate) -> list[str]:
    """How the env steps a run and the seconds an env step were priced."""
    notes = []
    marks = {e.mark for t in est.trainings for e in t.cells}
    steps = []
    if "=" in marks:
        steps.append("'=' the env-step budget (train.env_steps), exact")
    if marks & {"~", "≥", "≤"}:
        steps.append(
            ("otherwise " if steps else "")
            + "train.episodes × the mean episode length of the calibration's first, "
            "nearly random episodes (ε at its start), at most × the time limit ('at most'): "
            f"'≥' a lower bound where over {MOSTLY:.0%} of them ended in collisions (trained "
            "teams avoid them), '≤' an upper one where they ran to the time limit, '~' a rough "
            "figure either way where they ended both ways (trained teams also finish sooner)"
        )
    if steps:
        notes.append(
            "env steps/run: "
            + "; ".join(steps)
            + ". A pack trains until its slowest cell ends; a cell's mean run is counted, not "
            "its slowest."
        )
    notes.append(
        f"s/step: acting + update ÷ train.learn_every after train.learning_starts (the "
        f"trainer's schedule), from up to {CALIBRATION_STEPS} timed env steps with an update "
        f"each (at most {CALIBRATION_SECONDS:g} s) after the memories held a mini-batch, "
        f"eager, {est.threads} torch thread(s), {est.device}."
    )
    compiled = [t for t in est.trainings if t.compiled]
    if compiled:
        factors = sorted({f"{compiled_speedup(t.task, t.runs, est.device):.2f}" for t in compiled})
        notes.append(
            "compiled trainings (train.compile) were calibrated eagerly (a compile takes tens of "
            f"seconds a shape): step time ÷ {', '.join(factors)}, sosrl bench's compiled "
            f"speed-up at their runs (docs/performance.md), + {COMPILE_SECONDS:g} s of "
            "compilation each."
        )
    return notes


def _wall_note(est: StudyEstimate) -> str | None:
    """How the wall time was simulated over the workers (None for one local process)."""
    workers = est.workers
    if not (workers.slots > 1 or not workers.local):
        return None
    text = (
        "wall time: the trainings handed out in the runner's order (largest first by "
        f"cost) to the first free of {workers.slots} workers (simulated)"
    )
    if est.slowdown > 1:
        text += (
            f"; {workers.slots} workers × {est.threads} thread(s) share {workers.cores} "
            f"cores: every time × {est.slowdown:.2f}"
        )
    if workers.remote:
        text += "; timed on this machine: the cluster's workers may be faster or slower"
    else:
        low, high = (_duration(est.wall_s * f) for f in SIDE_BY_SIDE)
        text += (
            "; trainings side by side also share caches and memory bandwidth, not counted "
            f"here: {SIDE_BY_SIDE[0]}–{SIDE_BY_SIDE[1]}× slower, as measured on a 2-core VM "
            f"(docs/cluster.md), would make it {low}–{high}"
        )
    return text + "."


def _memory_notes(est: StudyEstimate) -> list[str]:
    """How the peak memory was priced, and the trainings that may not fit a worker."""
    workers, notes = est.workers, []
    notes.append(
        f"peak MB: this process's RSS before the calibration ({_mb(est.base_bytes)} MB) + the "
        "memory estimate that sizes packs (replay memories twice, for checkpoints; networks, "
        "gradients and Adam; episode log) + the calibration's RSS growth beyond it; the tests' "
        "from their calibration"
        + (
            "; every worker process counted at that base too."
            if not workers.local and not workers.remote
            else "."
        )
    )
    if workers.slot_bytes:
        over = [str(i) for i, t in enumerate(est.trainings, 1) if t.peak_bytes > workers.slot_bytes]
        if over:
            notes.append(
                f"warning: training {', '.join(over)} would exceed a worker's memory limit "
                f"({_mb(workers.slot_bytes)} MB): Dask may stop it (give the workers more "
                "memory, or fewer runs a cell)."
            )
    if not est.device.startswith("cpu"):
        notes.append(
            f"on {est.device}, peak MB adds the memory estimate, which lies on the device "
            "(replay memories, networks), to this process's RSS; the CUDA path's figures were "
            "never checked against a run."
        )
    return notes


def format_estimate(est: StudyEstimate) -> str:
    """The estimate as the table ``sosrl study --estimate`` prints."""
    workers = est.workers
    n = len(est.trainings)
    head = (
        f"estimate for {est.name}: {est.cells} cells, {n} training{'s' * (n != 1)} to run "
        f"{workers.label}; nothing is written"
    )
    lines = [head]
    if est.done:
        lines.append(f"done already (nothing to do): {', '.join(est.done)}")
    if not est.trainings:
        lines.append("nothing left to train or evaluate")
        return "\n".join(lines)
    parallel = workers.slots > 1
    width = max(len("training"), *(len(t.name) for t in est.trainings))
    header = (
        f"{'#':>3}  {'training':<{width}}  {'cells':>5}  {'runs':>5}  {'N':>3}  "
        f"{'env steps/run':>14}  {'s/step':>8}  {'train s':>9}  {'eval s':>8}  {'peak MB':>8}"
    )
    if parallel:
        header += f"  {'worker':>6}  {'start s':>8}"
    lines += ["", header]
    for i, t in enumerate(est.trainings, 1):
        steps = f"{_slowest(t).mark}{t.steps:,}" if t.steps else "trained"
        if t.cached:
            steps += "*"
        row = (
            f"{i:>3}  {t.name:<{width}}  {len(t.cells):>5}  {t.runs:>5}  {t.agents:>3}  "
            f"{steps:>14}  {t.seconds_per_step:>8.4f}  {t.train_s:>9,.1f}  {t.eval_s:>8,.1f}  "
            f"{_mb(t.peak_bytes):>8}"
        )
        if parallel and t.slot is not None:
            row += f"  {t.slot.worker + 1:>6}  {t.slot.start:>8,.0f}"
        lines.append(row)
    cell_width = max(len("cell"), *(len(e.id) for t in est.trainings for e in t.cells))
    lines += [
        "",
        f"{'cell':<{cell_width}}  {'training':>8}  {'env steps/run':>14}  {'at most':>9}  "
        f"{'episode':>7}  {'train s':>9}  {'eval s':>8}  calibration episodes ended by",
    ]
    for i, t in enumerate(est.trainings, 1):
        for e in t.cells:
            trained = e.basis == "trained"
            steps = "trained" if trained else f"{e.mark}{e.steps:,}"
            most = "-" if trained else f"{e.steps_most:,}"
            length = "-" if trained else f"{e.length:.1f}"
            ended = "" if trained else _ended(e.endings)
            lines.append(
                f"{e.id:<{cell_width}}  {i:>8}  {steps:>14}  {most:>9}  {length:>7}  "
                f"{e.train_s:>9,.1f}  {e.eval_s:>8,.1f}  {ended}"
            )
    most = ""
    if est.wall_most_s > est.wall_s * 1.01:
        most = f" (up to {_duration(est.wall_most_s)} with every episode to its time limit)"
    shared = " (* shares another training's)" if any(t.cached for t in est.trainings) else ""
    memory = f"peak memory about {_mb(est.peak_bytes)} MB"
    if workers.remote:  # what one worker needs, not a sum over hosts
        memory += " on a worker"
    lines += [
        "",
        f"study: about {_duration(est.wall_s)} of wall time{most}, {memory}",
        f"calibration: {est.trainings_calibrated} training(s){shared} and "
        f"{est.tests_calibrated} test batch shape(s) in {est.calibration_s:,.1f} s",
        "",
        *(f"- {note}" for note in est.notes),
    ]
    return "\n".join(lines)


def _mb(n: float) -> str:
    return f"{n / 2**20:,.0f}"


def _duration(seconds: float) -> str:
    """``7.4 s``, ``74 s``, ``12.3 min`` or ``2.4 h``."""
    if seconds < 10:
        return f"{seconds:.1f} s"
    if seconds < 600:
        return f"{seconds:,.0f} s"
    if seconds < 3 * 3600:
        return f"{seconds / 60:,.1f} min"
    return f"{seconds / 3600:,.1f} h"


def _ended(endings: dict[str, float]) -> str:
    """``70% collision, 30% time limit``: how a cell's calibration episodes ended."""
    if not endings:
        return "none ended"
    parts = [f"{share:.0%} {name}" for name, share in endings.items() if share > 0]
    return ", ".join(parts)


def _slowest(t: TrainingEstimate) -> CellEstimate:
    """The cell that sets a training's steps (the most)."""
    return max(t.cells, key=lambda e: e.steps)
