"""An ablation study's table: each named variant's greedy score, and its change from the first.

A study whose grid has the key ``variant`` (:data:`~sosrl.studies.config.VARIANT`) picks one of
its named ``variants`` (sets of overrides) in each cell. Its report gets ``ablation.csv`` (and
``.json``) and a table in ``report.md``: one row per variant, in the grid's order; one column
group per combination of the other grid keys' values (e.g. ``n_agents=3``), each with

* ``score``, ``sem``, ``runs``: the greedy score's mean and SEM over runs, and the runs (as in
  ``cells.csv``: :func:`sosrl.statistics.standard_error`);
* ``change``, ``change_sem``: the mean minus the reference's (the first variant listed), and the
  SEM of that difference, ``sqrt(sem² + sem_ref²)`` — the two cells' runs taken as independent
  (they share seeds, so this is conservative; see :mod:`sosrl.statistics`).

A cell not yet finished leaves its entries empty (None); the reference row's change is 0.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

from sosrl.config import from_dict
from sosrl.studies.cells import CellData
from sosrl.studies.config import VARIANT, StudyConfig, cell_id

COLUMNS = ("score", "sem", "runs", "change", "change_sem")
"""The columns of each group in ``ablation.csv``, named ``<group>:<column>``."""


def ablation_grid(record: dict) -> dict[str, tuple[Any, ...]] | None:
    """The grid a study directory's record (``study.yaml``) ran with, at its scale, where it
    has the key ``variant``; None otherwise (not an ablation)."""
    study = record.get("study")
    if not isinstance(study, dict) or VARIANT not in (study.get("grid") or {}):
        return None
    return from_dict(StudyConfig, study, prefix="study").at(record["scale"])[0]


def in_variant_order(cells: Sequence[CellData], variants: Sequence[str]) -> list[CellData]:
    """``cells`` ordered by their variant's place in the grid (stable: within a variant the
    cells keep their order), so that tables and legends list the variants as the study does."""
    place = {name: i for i, name in enumerate(variants)}
    return sorted(cells, key=lambda c: place.get(c.values.get(VARIANT), len(place)))


def groups(grid: dict[str, tuple[Any, ...]]) -> list[dict[str, Any]]:
    """Every combination of the other grid keys' values (``[{}]`` when ``variant`` is the only
    grid key), in grid order."""
    others = [k for k in grid if k != VARIANT]
    return [
        dict(zip(others, combo, strict=True)) for combo in itertools.product(*map(grid.get, others))
    ]


def group_name(values: dict[str, Any]) -> str:
    """A column group's name, the other grid values as in a cell id (``n_agents=3``); ``""``
    when there are none."""
    return cell_id(values) if values else ""


def column(group: str, name: str) -> str:
    """The ``ablation.csv`` column ``name`` of ``group`` (plain ``name`` without other keys)."""
    return f"{group}:{name}" if group else name


def ablation_rows(
    grid: dict[str, tuple[Any, ...]], rows: Sequence[dict[str, Any]]
) -> tuple[list[dict[str, Any]], list[str]]:
    """``ablation.csv``'s rows, one per variant in the grid's order, from the cells' rows
    (``cells.csv``: ``cell``, ``runs``, ``greedy_score``, ``greedy_sem``); and the names of the
    column groups shown (those with a finished cell)."""
    by_cell = {r["cell"]: r for r in rows}
    keys = list(grid)

    def cell_of(variant: str, group: dict[str, Any]) -> dict[str, Any] | None:
        values = {k: variant if k == VARIANT else group[k] for k in keys}
        return by_cell.get(cell_id(values))

    variants = list(grid[VARIANT])
    shown = [g for g in groups(grid) if any(cell_of(v, g) for v in variants)]
    table = []
    for variant in variants:
        row: dict[str, Any] = {VARIANT: variant}
        for group in shown:
            name = group_name(group)
            entry = _entry(cell_of(variant, group), cell_of(variants[0], group))
            row.update({column(name, k): entry[k] for k in COLUMNS})
        table.append(row)
    return table, [group_name(g) for g in shown]


def _entry(cell: dict[str, Any] | None, reference: dict[str, Any] | None) -> dict[str, Any]:
    """One variant's entries in one group: score, SEM and runs of its ``cell`` (a ``cells.csv``
    row, or None when not finished), and the change from the ``reference`` cell's score."""
    if cell is None:
        return dict.fromkeys(COLUMNS)
    score, sem = cell["greedy_score"], cell["greedy_sem"]
    change = change_sem = None
    if reference is cell:
        change, change_sem = 0.0, 0.0  # a score less itself: exactly 0
    elif reference is not None:
        change = score - reference["greedy_score"]
        change_sem = math.hypot(sem, reference["greedy_sem"])  # independent runs
    return {"score": score, "sem": sem, "runs": cell["runs"], "change": change,
            "change_sem": change_sem}  # fmt: skip


def markdown(table: Sequence[dict[str, Any]], shown: Sequence[str]) -> list[str]:
    """``report.md``'s ablation section: the table of :func:`ablation_rows`."""
    if not table:
        return []
    reference = table[0][VARIANT]
    heads = [f"{g}: " if g else "" for g in shown]
    lines = [
        "## Ablation",
        "",
        f"Greedy score (0–100), mean ± SEM over runs (n runs), and its change from the first "
        f"variant, `{reference}`: mean − `{reference}`'s mean ± the SEM of the difference, "
        "sqrt(SEM² + SEM_ref²) (runs taken as independent).",
        "",
        "| variant | " + " | ".join(f"{h}score (n) | {h}change" for h in heads) + " |",
        "|---|" + "---:|---:|" * len(shown),
    ]
    for i, row in enumerate(table):
        entries = []
        for g in shown:
            get = row.get
            score, sem, runs = (get(column(g, k)) for k in ("score", "sem", "runs"))
            change, change_sem = get(column(g, "change")), get(column(g, "change_sem"))
            entries.append("—" if score is None else f"{score:.1f} ± {sem:.1f} ({runs})")
            if i == 0 and score is not None:
                entries.append("reference")
            else:
                entries.append("—" if change is None else f"{change:+.1f} ± {change_sem:.1f}")
        lines.append(f"| {row[VARIANT]} | " + " | ".join(entries) + " |")
    return lines
