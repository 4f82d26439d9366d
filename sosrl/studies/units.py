"""A study's trainings: which cells train together (packs), in which order, and how far each
cell has come.

A *unit* is what one task trains: one cell, or the cells of a pack (cells that differ only in
values that may differ between worlds: :mod:`sosrl.trainers.pack`). The study runner and its
backends hand units around; a cluster's scheduler gets them largest first, so that the longest
trainings do not start last.
"""

from __future__ import annotations

import hashlib
import itertools
from collections.abc import Sequence
from pathlib import Path

from sosrl.experiment import episode_env
from sosrl.rundir.layout import (
    CHECKPOINT,
    read_pack_record,
)
from sosrl.studies.config import Cell
from sosrl.studies.layout import cell_dir, pack_dir, recorded_packs, trained
from sosrl.trainers.memory import bytes_per_run, runs_that_fit
from sosrl.trainers.pack import group_into_packs

Unit = list[Cell]
"""What one task trains: one cell, or the cells of a pack."""


def cell_cost(cell: Cell) -> int:
    """A cell's work, in proportion to its training time: runs × env steps a run (episodes ×
    steps an episode, at most ``train.env_steps``) × agents × the weights of a network's
    hidden layers."""
    cfg = cell.config
    hidden = cfg.train.hidden
    weights = sum(hidden) + sum(a * b for a, b in itertools.pairwise(hidden))
    steps = cfg.train.episodes * episode_env(cfg).max_steps
    if cfg.train.env_steps:
        steps = min(steps, cfg.train.env_steps)
    return cfg.train.runs * steps * cfg.n_agents * weights


def unit_cost(unit: Sequence[Cell]) -> int:
    """A unit's work (see :func:`cell_cost`)."""
    return sum(cell_cost(c) for c in unit)


def unit_dir(study_dir: Path, unit: Sequence[Cell]) -> Path:
    """Where a unit's checkpoint lies: the cell's run directory, or the pack's directory."""
    if len(unit) == 1:
        return cell_dir(study_dir, unit[0].id)
    return pack_dir(study_dir, pack_id(unit))


def plan_trainings(
    study_dir: Path,
    cells: list[Cell],
    pack: bool,
    pack_max: int | None,
    slots: int = 1,
    slot_bytes: int | None = None,
) -> tuple[list[Unit], str | None]:
    """The trainings of a study: each cell alone, or the cells that can share a training
    packed, at most ``pack_max`` runs each (default: what fits in half the memory); and a
    message when memory split cells that could have shared one training. With ``slots``
    trainings at once (a cluster's workers), the memory is shared by that many trainings, and
    packs are kept small enough that every slot gets one (and fit in half of ``slot_bytes``
    each where a cluster's workers have that memory limit); the trainings come largest first
    (:func:`unit_cost`).

    A study run again keeps the packs it started (``packs/*/pack.yaml``), whatever memory
    says now, so that an interrupted pack resumes from its checkpoint; a cell whose training is
    done (``summary.json``) joins no pack: only its evaluation is left to do.
    """
    by_id = {c.id: c for c in cells}
    units: list[list[Cell]] = []
    left = []
    started = _started_packs(study_dir, by_id) if pack else {}
    for cell in cells:
        if trained(cell_dir(study_dir, cell.id)):
            units.append([cell])
        elif cell.id in started:
            unit = started[cell.id]
            if unit[0].id == cell.id:  # the pack once, at its first cell
                units.append(unit)
        else:
            left.append(cell)
    fresh, message = _fresh_packs(left, pack, pack_max, slots, slot_bytes)
    return sorted(units + fresh, key=unit_cost, reverse=True), message


def _started_packs(study_dir: Path, by_id: dict[str, Cell]) -> dict[str, list[Cell]]:
    """The packs a study has started (each with its checkpoint), by each member cell's id,
    where all their cells are still to train."""
    started: dict[str, list[Cell]] = {}
    for home in recorded_packs(study_dir):
        if not (home / CHECKPOINT).is_file():
            continue
        ids = [d.name for d in read_pack_record(home)]
        if not all(i in by_id for i in ids):
            continue  # a pack of another grid: not this study's to resume
        if any(trained(cell_dir(study_dir, i)) for i in ids):
            continue
        if any(i in started for i in ids):
            continue  # overlaps a pack taken already (two drivers packed otherwise): train anew
        unit = [by_id[i] for i in ids]
        for i in ids:
            started[i] = unit
    return started


def _fresh_packs(
    cells: list[Cell], pack: bool, pack_max: int | None, slots: int, slot_bytes: int | None
) -> tuple[list[Unit], str | None]:
    """``cells`` grouped into trainings anew (see :func:`plan_trainings`)."""
    if not cells:
        return [], None
    if not pack:
        return [[c] for c in cells], None
    configs = [c.config for c in cells]
    by_memory = pack_max is None
    if by_memory:
        if slot_bytes:  # a worker's memory limit
            pack_max = min(max(1, slot_bytes // 2 // bytes_per_run(cfg)) for cfg in configs)
        else:
            pack_max = min(runs_that_fit(cfg, share=0.5 / slots) for cfg in configs)
        if slots > 1:  # no slot idle while one trains a pack of everything
            pack_max = min(pack_max, -(-sum(cfg.train.runs for cfg in configs) // slots))
    groups = group_into_packs(configs, pack_max)
    whole = group_into_packs(configs, sum(cfg.train.runs for cfg in configs))
    message = None
    if by_memory and len(groups) > len(whole):
        per_slot = f" shared by {slots} trainings at once" if slots > 1 else ""
        gib = bytes_per_run(configs[0]) * max(sum(configs[i].train.runs for i in g) for g in whole)
        message = (
            f"packing: split into {len(groups)} trainings of at most {pack_max} runs, to fit "
            f"in half the memory available{per_slot} (together they would need about "
            f"{gib / 2**30:.1f} GiB)"
        )
    return [[cells[i] for i in group] for group in groups], message


def pack_id(unit: Sequence[Cell]) -> str:
    """A pack directory's name: a short hash of its cells' ids (the same cells, the same
    name, whatever the order of training)."""
    digest = hashlib.sha1("\n".join(c.id for c in unit).encode("utf-8")).hexdigest()
    return f"pack-{digest[:12]}"
