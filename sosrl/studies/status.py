"""``sosrl study STUDY --status``: where a study stands, read from its directory alone.

Every cell's state — ``done``, ``running on host:pid`` (a fresh lease), ``resumable`` (a
checkpoint, nobody on it), ``started`` or ``new`` — its episodes done out of its budget (the
slowest run's, from the checkpoint of the training it belongs to; with ``train.env_steps``,
its env steps out of that budget too), and its greedy score when done; then the study's
training time so far and an estimate of the time left, from the time its finished cells took
per unit of work (:func:`~sosrl.studies.units.cell_cost`). Nothing is
written and nothing is trained.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from sosrl.errors import ArtifactError
from sosrl.rundir.layout import CHECKPOINT, CONFIG, read_pack_record
from sosrl.rundir.read import read_run_config
from sosrl.studies.config import Cell
from sosrl.studies.layout import (
    cell_dir,
    cell_state,
    cell_summary,
    greedy_score,
    recorded_packs,
    task_seconds,
)
from sosrl.studies.lease import STALE_AFTER, fresh_holder
from sosrl.studies.units import cell_cost
from sosrl.trainers.checkpoint import read_checkpoint


def study_status(
    study_dir: Path, cells: list[Cell], stale_after: float = STALE_AFTER
) -> list[dict[str, Any]]:
    """One row per cell: ``cell``, ``state``, ``episodes`` (done), ``budget``, ``env_steps``
    (done), ``step_budget`` (``train.env_steps``, 0: none), ``score`` (None until done),
    ``seconds`` (its tasks' training time so far; 0 before any task recorded one) and
    ``cost``."""
    homes = _training_homes(study_dir)
    rows = []
    for cell in cells:
        run_dir = cell_dir(study_dir, cell.id)
        state = cell_state(run_dir)
        budget = cell.config.train.episodes
        holder = fresh_holder(run_dir, stale_after) if state != "done" else None
        if holder is not None:
            state = f"running on {holder.host}:{holder.pid}"
        if state == "done":
            (episodes, steps), score = _done_in_summary(cell, run_dir), greedy_score(run_dir)
        else:
            (episodes, steps), score = _progress(cell, run_dir, homes), None
        rows.append(
            {
                "cell": cell.id,
                "state": state,
                "episodes": episodes,
                "budget": budget,
                "env_steps": steps,
                "step_budget": cell.config.train.env_steps,
                "score": score,
                "seconds": task_seconds(run_dir),
                "cost": cell_cost(cell),
            }
        )
    return rows


def format_status(
    rows: list[dict[str, Any]], units: dict[str, str], started: float | None = None
) -> str:
    """The rows as a table, a line of counts and a line of times (``units``: score unit by
    cell; ``started``: when the study was started, a ``time.time()``)."""
    width = max(len("cell"), *(len(r["cell"]) for r in rows))
    state_width = max(len("state"), *(len(r["state"]) for r in rows))
    stepped = any(r["step_budget"] for r in rows)
    steps_head = f"  {'env steps':>19}" if stepped else ""
    lines = [f"{'cell':<{width}}  {'state':<{state_width}}  {'episodes':>13}{steps_head}  greedy"]
    for r in rows:
        score = "" if r["score"] is None else f"{r['score']:.1f} {units[r['cell']]}"
        done = f"{r['episodes']}/{r['budget']}"
        steps = f"  {_steps(r):>19}" if stepped else ""
        lines.append(
            f"{r['cell']:<{width}}  {r['state']:<{state_width}}  {done:>13}{steps}  {score}"
        )
    counts: dict[str, int] = {}
    for r in rows:
        key = "running" if r["state"].startswith("running") else r["state"]
        counts[key] = counts.get(key, 0) + 1
    order = ("done", "running", "resumable", "started", "new")
    summary = ", ".join(f"{counts[k]} {k}" for k in order if k in counts)
    lines.append(f"{len(rows)} cells: {summary}")
    lines.append(_times(rows))
    if started is not None:
        stamp = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(started))
        lines.append(f"started {stamp}, {time.time() - started:,.0f} s ago")
    return "\n".join(lines)


def _times(rows: list[dict[str, Any]]) -> str:
    spent = sum(r["seconds"] or 0.0 for r in rows)
    done = [r for r in rows if r["state"] == "done" and r["seconds"]]
    left_cost = sum(r["cost"] * (1 - done_share(r)) for r in rows)
    text = f"training so far: {spent:,.0f} s"
    if left_cost == 0:
        return text + "; nothing left to train"
    if not done:
        return text + "; time left: unknown until a cell is done"
    per_cost = sum(r["seconds"] for r in done) / sum(r["cost"] for r in done)
    left = per_cost * left_cost
    return text + f"; about {left:,.0f} s of training left (divide by the trainings at once)"


def done_share(row: dict[str, Any]) -> float:
    """How much of a cell's training is done, 0–1: its episodes out of its budget or, with an
    env-step budget, its steps out of that, whichever is further on (1 when done)."""
    if row["state"] == "done":
        return 1.0
    share = row["episodes"] / row["budget"]
    if row["step_budget"]:
        share = max(share, row["env_steps"] / row["step_budget"])
    return min(1.0, share)


def _steps(row: dict[str, Any]) -> str:
    budget = row["step_budget"]
    return f"{row['env_steps']:,}/{budget:,}" if budget else f"{row['env_steps']:,}"


def _training_homes(study_dir: Path) -> dict[str, Path]:
    """The pack directory of each cell that trains in a pack, by cell id."""
    homes: dict[str, Path] = {}
    for home in recorded_packs(study_dir):
        try:
            members = read_pack_record(home)
        except ArtifactError:
            continue
        for run_dir in members:
            homes[run_dir.name] = home
    return homes


def _done_in_summary(cell: Cell, run_dir: Path) -> tuple[int, int]:
    """A finished cell's episodes (the slowest run's) and env steps, from its summary (its
    budget and 0 where the summary is unreadable: ``sosrl doctor`` says why)."""
    budget = cell.config.train.episodes
    try:
        summary = cell_summary(run_dir, cell.config)
    except ArtifactError:
        return budget, 0
    return int(min(summary.get("episodes_done", [budget]))), int(summary["env_steps"])


def _progress(cell: Cell, run_dir: Path, homes: dict[str, Path]) -> tuple[int, int]:
    """The slowest run's episodes and the env steps in the checkpoint of the cell's training
    (0, 0 without one)."""
    home = homes.get(cell.id, run_dir)
    if not (home / CHECKPOINT).is_file():
        return 0, 0
    try:
        state = read_checkpoint(home / CHECKPOINT, mmap=True)
        counts, steps = state["log"]["count"], int(state["env_steps"])
    except (ArtifactError, KeyError, TypeError, ValueError):
        return 0, 0
    start = 0
    if home != run_dir:  # the cell's runs in the pack: after those of the cells before it
        for member in read_pack_record(home):
            if member.name == cell.id:
                break
            start += _runs_of(member)
    runs = cell.config.train.runs
    return (int(counts[start : start + runs].min()) if runs else 0), steps


def _runs_of(run_dir: Path) -> int:
    return read_run_config(run_dir / CONFIG).train.runs
