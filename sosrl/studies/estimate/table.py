"""The estimate as ``sosrl study --estimate`` prints it: a row a cell, the study's totals, and
what the figures rest on for the study at hand (the rules: docs/studies.md)."""

from __future__ import annotations

from sosrl.studies.estimate.lengths import SAMPLE_WORLDS
from sosrl.studies.estimate.price import CellEstimate
from sosrl.studies.estimate.study import StudyEstimate


def study_notes(est: StudyEstimate) -> list[str]:
    """What the figures rest on, for the study at hand (the rules: docs/studies.md)."""
    cal, workers = est.calibrator, est.workers
    notes = [
        f"s/step: {cal.steps} env steps timed a training (at most {cal.seconds:g} s), each with "
        f"an update, by the trainer's own loop; {est.threads} thread(s), {est.device}."
    ]
    cells = [e for t in est.trainings for e in t.cells]
    if any(e.mark == "~" and e.spread is None for e in cells):
        notes.append(
            "env steps/run '~': train.episodes × the mean length of the calibration's first "
            "episodes (ε at its start), the mean run's; training lengthens or shortens them, "
            "and a cell lasts as long as its slowest run, often several times the mean."
        )
    for path in sorted({str(e.spread) for e in cells if e.spread is not None}):
        notes.append(
            f"env steps/run '~' of {', '.join(e.id for e in cells if str(e.spread) == path)}: "
            f"the slowest run's, from {path} (each run's lengths, extended to the budget at "
            "the mean of its last 250 episodes); priced run by run, finished runs dropped."
        )
    notes += [
        f"compiled ({task}): acting {c.acting:.2f}×, update {c.update:.2f}× as fast, "
        f"{c.compile_s:.0f} s to compile (measured on its first training)."
        for task, c in cal.compiled.items()
    ]
    if workers.cores and workers.slots > 1:
        how = "measured"
        if cal.side_alone is not None:  # the drift of the machine over the timing, shown
            before, after = (f"{1e3 * s:.2f}" for s in cal.side_alone)
            how = f"measured; alone {before} ms an env step just before, {after} ms just after"
        notes.append(
            f"side by side: a training stepped {est.side_by_side:.2f}× as slow beside "
            f"{workers.slots - 1} other(s) ({how}); every time × that."
        )
    limit = workers.slot_bytes or float("inf")
    if over := [str(i) for i, t in enumerate(est.trainings, 1) if t.peak_bytes > limit]:
        notes.append(f"warning: training {', '.join(over)} would exceed a worker's memory limit.")
    notes += _eval_notes(cells)
    return [
        *notes,
        "left out: process and cluster start, TensorBoard (its videos' memory too), checkpoints.",
    ]


def _eval_notes(cells: list[CellEstimate]) -> list[str]:
    """How each cell's tests are priced: by a smaller scale's networks, or the bound."""
    notes, sources = [], sorted({e.eval_from.parent.parent for e in cells if e.eval_from})
    for source in sources:
        ids = ", ".join(e.id for e in cells if e.eval_from and e.eval_from.parent.parent == source)
        notes.append(
            f"eval s of {ids}: the study's tests with episodes as long as {source}'s networks "
            f"of the same cell play them (a sample of {SAMPLE_WORLDS} worlds a setting), "
            "stepped as the tests step them; an extrapolation (the greedy test and the 'up to' "
            "keep every world to its cap)."
        )
    if any(e.eval_from is None and e.eval_most_s > 0 for e in cells):
        notes.append("eval s: every batch to its step cap, every world stepped: an upper bound.")
    return notes


def format_estimate(est: StudyEstimate) -> str:
    """The estimate as ``sosrl study --estimate`` prints it: a row a cell, under its training
    (a pack's figures on its first cell's row)."""
    n, workers, cal = len(est.trainings), est.workers, est.calibrator
    lines = [
        f"estimate for {est.name}: {est.cells} cells, {n} training{'s' * (n != 1)} to run "
        f"{workers.label}; nothing is written"
    ]
    if est.done:
        lines.append(f"done already (nothing to do): {', '.join(est.done)}")
    if not est.trainings:
        return "\n".join([*lines, "nothing left to train or evaluate"])
    width = max(len("cell"), *(len(e.id) for t in est.trainings for e in t.cells))
    lines += [
        "",
        f"{'#':>3}  {'cell':<{width}}  {'runs':>5}  {'N':>3}  {'env steps/run':>14}  "
        f"{'at most':>9}  {'s/step':>8}  {'train s':>9}  {'eval s':>8}  {'peak MB':>8}  "
        f"{'worker':>6}  {'start s':>8}  calibration episodes ended by",
    ]
    for i, (t, slot) in enumerate(zip(est.trainings, est.slots, strict=True), 1):
        pack = [f"{i:>3}", f"{t.runs:>5}", f"{t.seconds_per_step:>8.4f}", f"{_mb(t.peak_bytes):>8}"]
        pack += [f"{slot.worker + 1:>6}", f"{slot.start:>8,.0f}"]
        for e in t.cells:
            trained = e.basis == "trained"
            steps = "trained" if trained else f"{e.mark}{e.steps:,}"
            ended = ", ".join(f"{v:.0%} {name}" for name, v in e.endings.items() if v > 0)
            num, runs, per_step, peak, worker, start = (
                x if e is t.cells[0] else " " * len(x) for x in pack
            )
            lines.append(
                f"{num}  {e.id:<{width}}  {runs}  {t.agents:>3}  {steps:>14}  "
                f"{'-' if trained else f'{e.steps_most:,}':>9}  {per_step}  {e.train_s:>9,.1f}  "
                f"{e.eval_s:>8,.1f}  {peak}  {worker}  {start}  "
                f"{'' if trained else ended or 'none ended'}".rstrip()
            )
    most = ""
    if est.wall_most_s > est.wall_s * 1.01:
        most = f" (up to {_duration(est.wall_most_s)} with every episode to its time limit)"
    lines += [
        "",
        f"study: about {_duration(est.wall_s)} of wall time{most}, peak memory about "
        f"{_mb(est.peak_bytes)} MB" + (" on a worker" if workers.remote else ""),
        f"calibration: {len(cal.trainings)} training(s), {len(cal.tests)} test batch "
        f"shape(s) and {len(cal.samples)} sample(s) of the tests in {cal.spent:,.1f} s",
        "",
        *(f"- {note}" for note in study_notes(est)),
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
