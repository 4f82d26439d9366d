"""The schema of a study: a grid of configs, R seeds per cell, and how each cell is evaluated.

A study YAML names a ``base`` config (preset or file), a ``grid`` of dotted keys and their values
(the cells are the grid's cartesian product), ``overrides`` for every cell, named ``variants``
(sets of overrides that the grid key ``variant`` picks among: an ablation), one override set per
``scale`` (``quick``: a few cells and runs that finish on 2 cores; ``medium``, where a study
defines one: the full grid with fewer runs and a budget at which the learning curves have
flattened; ``paper``: the paper's runs and episodes), and the ``eval`` to run after each cell's
training (SPEC §4–5).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sosrl.config import (
    ConfigError,
    apply_overrides,
    check,
    dump_yaml,
    from_dict,
    load_yaml,
    parse_override,
)
from sosrl.experiment import ExperimentConfig, build, preset_dir, read_source, values_name
from sosrl.rundir.evaluate import EvalConfig

SCALES = ("quick", "medium", "paper")
"""A study's scales; ``quick`` and ``paper`` always exist (the study's own values where it gives
none), ``medium`` only where the study defines it."""
VARIANT = "variant"
"""The grid key that picks one of a study's named ``variants`` (not a config key)."""


@dataclass(frozen=True)
class Scale:
    """How a scale changes the study: grid values, config overrides, evaluation."""

    grid: dict[str, tuple[Any, ...]] = field(default_factory=dict)
    """Replaces the values of these grid keys (e.g. fewer team sizes for ``quick``)."""
    overrides: dict[str, Any] = field(default_factory=dict)
    eval: EvalConfig | None = None


@dataclass(frozen=True)
class StudyConfig:
    """A grid over configs with R seeds per cell (``train.runs``)."""

    name: str
    base: str = "box_pushing"
    grid: dict[str, tuple[Any, ...]] = field(default_factory=dict)
    overrides: dict[str, Any] = field(default_factory=dict)
    variants: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Named sets of dotted overrides (an ablation's variants), picked by the grid key
    ``variant``; each cell applies its variant's after the study's (and its scale's)
    overrides and before its other grid values and the command line's."""
    scales: dict[str, Scale] = field(default_factory=dict)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def validate(self, prefix: str = "") -> None:
        check(
            bool(self.name) and "/" not in self.name,
            "name",
            self.name,
            "must be a plain, non-empty folder name",
        )
        check(bool(self.grid), "grid", self.grid, "needs at least one key with values")
        for key, values in self.grid.items():
            check(len(values) >= 1, f"grid.{key}", values, "needs at least one value")
            check(
                len(set(map(repr, values))) == len(values),
                f"grid.{key}",
                values,
                "values must differ",
            )
        for name, scale in self.scales.items():
            check(name in SCALES, f"scales.{name}", name, f"scales are {list(SCALES)}")
            for key in scale.grid:
                check(
                    key in self.grid,
                    f"scales.{name}.grid.{key}",
                    key,
                    f"is not a key of grid ({sorted(self.grid)})",
                )
        self._validate_variants()

    def _validate_variants(self) -> None:
        """The ``variant`` grid key and the ``variants`` section come together; every variant
        the grid (or a scale's grid) lists is defined; no variant sets a grid key."""
        if self.variants and VARIANT not in self.grid:
            reason = f"defines variants but the grid has no key {VARIANT} to pick them"
            raise ConfigError("variants", sorted(self.variants), reason)
        if VARIANT not in self.grid:
            return
        defined = list(self.variants)
        check(
            bool(defined),
            f"grid.{VARIANT}",
            list(self.grid[VARIANT]),
            "names variants, but the study defines none (a variants: section)",
        )
        listed = {f"grid.{VARIANT}": self.grid[VARIANT]}
        for name, scale in self.scales.items():  # a scale may pick fewer (or other) variants
            if VARIANT in scale.grid:
                listed[f"scales.{name}.grid.{VARIANT}"] = scale.grid[VARIANT]
        for field_name, values in listed.items():
            for value in values:
                check(
                    isinstance(value, str) and value in self.variants,
                    field_name,
                    value,
                    f"is not a variant of this study (variants: {defined})",
                )
        for name, overrides in self.variants.items():
            for key in overrides:
                g = grid_key_set_by(str(key), self.grid)
                check(
                    g is None,
                    f"variants.{name}.{key}",
                    overrides[key],
                    f"sets grid key {g}, whose cells set it; make it a grid value instead",
                )

    def at(self, scale: str) -> tuple[dict[str, tuple[Any, ...]], dict[str, Any], EvalConfig]:
        """Grid, overrides and evaluation of this study at ``scale``."""
        s = self.scales.get(scale, Scale())
        grid = {**self.grid, **s.grid}
        return grid, {**self.overrides, **s.overrides}, s.eval or self.eval


@dataclass(frozen=True)
class Cell:
    """One point of the grid: its id, its grid values and its full config."""

    id: str
    values: dict[str, Any]
    config: ExperimentConfig


def load_study(path: str) -> StudyConfig:
    """Read and check a study YAML (a path, or a name under ``configs/studies``)."""
    p = Path(path)
    if not p.suffix:
        p = preset_dir() / "studies" / f"{path}.yaml"
    if not p.is_file():
        raise ConfigError("study", path, "no such study file or preset")
    return from_dict(StudyConfig, load_yaml(p, empty_ok=False))


def _dotted(values: dict[str, Any]) -> list[str]:
    return [f"{k}={dump_yaml(v, flow=True)}" for k, v in values.items()]


def cell_id(values: dict[str, Any]) -> str:
    """A folder name for a cell, e.g. ``n_agents=3,env.w_f=10`` (only a name: the values
    themselves are stored in the cell's ``cell.yaml``)."""
    return values_name(values)


def grid_key_set_by(key: str, grid: dict[str, Any]) -> str | None:
    """The grid key that the dotted override key ``key`` would set, or None: the key itself,
    a section holding it (``env`` for ``env.w_f``), or a part of it."""
    for g in grid:
        if key == g or g.startswith(key + ".") or key.startswith(g + "."):
            return g
    return None


def cell_overrides(
    study: StudyConfig, common: dict[str, Any], values: dict[str, Any], overrides: list[str]
) -> list[str]:
    """A cell's overrides of the study's base, in the order they apply: the study's common
    ones (its ``overrides``, then its scale's), the cell's variant's (when the grid has the key
    ``variant``), the cell's other grid values, and the command line's ``overrides``."""
    variant = study.variants.get(values[VARIANT], {}) if VARIANT in values else {}
    grid_values = {k: v for k, v in values.items() if k != VARIANT}
    return [*_dotted(common), *_dotted(variant), *_dotted(grid_values), *overrides]


def plan(study: StudyConfig, scale: str, overrides: list[str]) -> list[Cell]:
    """Every cell's resolved config; any invalid value fails here, naming the cell (see
    :func:`cell_overrides` for the order in which overrides apply)."""
    if scale not in SCALES:
        raise ConfigError("--scale", scale, f"must be one of {list(SCALES)}")
    if scale == "medium" and scale not in study.scales:
        scales = sorted(study.scales)
        reason = f"study {study.name!r} defines no medium scale (its scales: {scales})"
        raise ConfigError("--scale", scale, reason)
    grid, common, _ = study.at(scale)
    for text in overrides:  # applied after the grid's values, they would replace them unseen
        key = ".".join(parse_override(text)[0])
        g = grid_key_set_by(key, grid)  # e.g. env={w_f: 5} sets env.w_f
        if g is not None:
            raise ConfigError(
                key,
                text,
                f"sets grid key {g} of study {study.name!r}, whose cells set it "
                f"({list(grid[g])}); run another study to change it",
            )
    base = read_source(study.base)
    cells = []
    keys = list(grid)
    for combo in itertools.product(*(grid[k] for k in keys)):
        values = dict(zip(keys, combo, strict=True))
        try:
            cfg = build(apply_overrides(base, cell_overrides(study, common, values, overrides)))
        except ConfigError as err:
            raise ConfigError(
                f"cell {cell_id(values)}: {err.field}", err.value, err.reason
            ) from None
        cells.append(Cell(cell_id(values), values, cfg))
    ids = [c.id for c in cells]
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise ConfigError("grid", dup, "two cells would share this folder name")
    return cells
