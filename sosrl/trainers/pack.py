"""Several cells trained as one: their runs side by side in one training.

The cells of a W_f study differ only in a reward weight — the same shapes, the same networks —
so they can share one env, one Q-module, one replay buffer and one collector: ``R = Σ R_c``
runs, the worlds of cell ``c`` taking that cell's reward parameters (the env's ``per_world``
configs) and its runs' seeds. Every random draw of a run comes from its own seed
(:mod:`sosrl.streams`) and no operation rounds differently with the tensors' sizes, so a cell
trained in a pack gives bit-identical results (CPU) to the cell trained alone.

Cells can share a training when their configs agree in everything but the env fields that may
differ between worlds (``PER_WORLD``: reward parameters and the time limit), the seed, the
greedy test's step cap (``train.greedy_max_steps``, applied by each cell's own test) and where
they are written (``train.out_dir``, ``train.name``) — and are not on self-assembly's
pymunk back-end (see :func:`can_pack`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from sosrl.experiment import ExperimentConfig, episode_env, unplaced
from sosrl.streams import run_seeds


def can_pack(cfg: ExperimentConfig) -> bool:
    """Whether ``cfg`` may share a training with other cells: not on the pymunk back-end, whose
    worlds compute in absolute float64 coordinates that depend on their index in the env."""
    return getattr(cfg.env, "backend", "torch") != "pymunk"


def pack_key(cfg: ExperimentConfig) -> ExperimentConfig:
    """``cfg`` with what may differ within a pack set to defaults: cells whose keys are equal
    can train as one."""
    env = cfg.env
    defaults = type(env)()
    same_env = dataclasses.replace(env, **{f: getattr(defaults, f) for f in type(env).PER_WORLD})
    # The greedy test's cap changes no step of the training: each cell's own test applies it.
    train = dataclasses.replace(unplaced(cfg).train, greedy_max_steps=0)
    return dataclasses.replace(cfg, seed=0, env=same_env, train=train)


def difference(a: ExperimentConfig, b: ExperimentConfig) -> str | None:
    """The first dotted key that keeps ``a`` and ``b`` from sharing a training, or None."""
    ka, kb = pack_key(a), pack_key(b)
    for section in ("task", "n_agents", "train", "env"):
        x, y = getattr(ka, section), getattr(kb, section)
        if x == y:
            continue
        if not dataclasses.is_dataclass(x):
            return section
        for f in dataclasses.fields(x):
            if getattr(x, f.name) != getattr(y, f.name):
                return f"{section}.{f.name}"
    return None


@dataclass(frozen=True)
class Pack:
    """Cells trained as one training of ``R = Σ R_c`` runs, cell after cell.

    Run ``r`` of cell ``c`` is run ``offset(c) + r`` of the training: its world, its networks
    (rows ``(offset(c) + r)·N …``), its memories; its seed is run ``r``'s of the cell's own
    ``seed`` (:func:`~sosrl.streams.run_seeds`), as when the cell trains alone.
    """

    cells: tuple[ExperimentConfig, ...]

    def __post_init__(self) -> None:
        if not self.cells:
            raise ValueError("a pack needs at least one cell")
        if len(self.cells) > 1 and not can_pack(self.cells[0]):
            raise ValueError("cells on the pymunk back-end cannot share a training")
        for i, cell in enumerate(self.cells[1:], 1):
            key = difference(self.cells[0], cell)
            if key is not None:
                raise ValueError(
                    f"cell {i} differs from cell 0 in {key}: they cannot share a training"
                )

    @property
    def base(self) -> ExperimentConfig:
        """The first cell's config: what all cells share."""
        return self.cells[0]

    @property
    def runs(self) -> int:
        return sum(c.train.runs for c in self.cells)

    def slices(self) -> list[slice]:
        """Each cell's runs in the training."""
        out, start = [], 0
        for c in self.cells:
            out.append(slice(start, start + c.train.runs))
            start += c.train.runs
        return out

    def seeds(self) -> list[int]:
        """Every run's seed, cell after cell."""
        return [s for c in self.cells for s in run_seeds(c.seed, c.train.runs)]

    def world_configs(self) -> list[Any]:
        """Every world's env config, cell after cell (the env's ``per_world``; the time limit
        in env steps, :func:`~sosrl.experiment.episode_env`)."""
        return [episode_env(c) for c in self.cells for _ in range(c.train.runs)]


def group_into_packs(cells: Sequence[ExperimentConfig], max_runs: int) -> list[list[int]]:
    """Indices of ``cells`` grouped into packs: cells that can share a training, in their
    order, at most ``max_runs`` runs a pack (a cell larger than that trains alone)."""
    groups: list[list[int]] = []
    open_packs: dict[ExperimentConfig, list[int]] = {}
    for i, cell in enumerate(cells):
        if not can_pack(cell):
            groups.append([i])
            continue
        key = pack_key(cell)
        current = open_packs.get(key)
        if current is not None:
            runs = sum(cells[j].train.runs for j in current) + cell.train.runs
            if runs <= max_runs:
                current.append(i)
                continue
        current = [i]
        groups.append(current)
        open_packs[key] = current
    return groups
