"""A study beside another of the same cells (``sosrl report --beside OTHER``).

The same study at two scales (medium and paper), or two studies of one grid: each cell's greedy
score beside the other study's same cell (same folder name, i.e. the same grid values), the
difference with its SEM (the runs of the two studies are independent, so the SEMs add in
quadrature), the noise tests at the trained team size (SPEC §4: the transfer table's diagonal,
at every noise level either study tested) and the magic team size of each. One figure draws
both studies' quality of knowledge against team size.

The rows are pure functions of :func:`sosrl.studies.report.cell_rows`' and ``transfer_rows``'
rows; :func:`read_other` reads the other study, refused in one line naming ``--beside`` when it
is no study directory or shares no cell.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sosrl.config import ConfigError
from sosrl.statistics import best_sizes
from sosrl.studies import figures
from sosrl.studies.cells import CellData, read_study

FIGURE = "quality_beside.png"


def read_other(other_dir: Path, cells: Sequence[CellData]) -> tuple[dict, list[CellData]]:
    """The other study's record and its finished cells that ``cells`` also has, in their
    order there; a :class:`ConfigError` naming ``--beside`` when ``other_dir`` is not a study
    directory with a finished cell or shares no cell with ``cells``."""
    try:
        record, others = read_study(other_dir)
    except ConfigError as e:
        raise ConfigError("--beside", str(other_dir), e.reason) from None
    ids = {c.id for c in cells}
    shared = [c for c in others if c.id in ids]
    if not shared:
        raise ConfigError(
            "--beside",
            str(other_dir),
            f"shares no finished cell with this study (its cells: {[c.id for c in others]})",
        )
    return record, shared


def name_of(record: dict) -> str:
    """A study's name and scale as the tables head their columns, e.g. ``paper``."""
    return str(record.get("scale") or record["study"]["name"])


def score_rows(rows: Sequence[dict], other: Sequence[dict]) -> list[dict[str, Any]]:
    """``beside.csv``: for each of this study's cells (``cells.csv`` rows), its greedy score ±
    SEM and runs, the other study's (NaN where it lacks the cell), the difference ± SEM and
    the difference in SEMs."""
    theirs = {r["cell"]: r for r in other}
    out = []
    for r in rows:
        o = theirs.get(r["cell"], {})
        score, sem = o.get("greedy_score", math.nan), o.get("greedy_sem", math.nan)
        diff = r["greedy_score"] - score
        diff_sem = math.hypot(r["greedy_sem"], sem)  # independent runs
        out.append(
            {
                "cell": r["cell"],
                "runs": r["runs"],
                "greedy_score": r["greedy_score"],
                "greedy_sem": r["greedy_sem"],
                "other_runs": o.get("runs", 0),
                "other_greedy_score": score,
                "other_greedy_sem": sem,
                "difference": diff,
                "difference_sem": diff_sem,
                "difference_in_sems": abs(diff) / diff_sem if diff_sem > 0 else math.nan,
            }
        )
    return out


def noise_rows(transfer: Sequence[dict], other: Sequence[dict]) -> list[dict[str, Any]]:
    """``beside_noise.csv``: the noise tests at the trained team size (#Ts = #Tr) of each cell
    at each noise level either study tested, this study's score ± SEM beside the other's (NaN
    where one did not test it), in this study's cell order, the levels ascending."""

    def own_size(rows: Sequence[dict]) -> dict[tuple[str, float], dict]:
        return {(r["cell"], float(r["noise"])): r for r in rows if r["trained"] == r["tested"]}

    mine, theirs = own_size(transfer), own_size(other)
    cells = list(dict.fromkeys(r["cell"] for r in transfer))
    levels = sorted({p for _, p in mine} | {p for _, p in theirs})
    out = []
    for cell in cells:
        for p in levels:
            a, b = mine.get((cell, p)), theirs.get((cell, p))
            if a is None and b is None:
                continue
            out.append(
                {
                    "cell": cell,
                    "noise": p,
                    "score_mean": a["score_mean"] if a else math.nan,
                    "score_sem": a["score_sem"] if a else math.nan,
                    "sets": a["sets"] if a else 0,
                    "other_score_mean": b["score_mean"] if b else math.nan,
                    "other_score_sem": b["score_sem"] if b else math.nan,
                    "other_sets": b["sets"] if b else 0,
                }
            )
    return out


def quality_figure(
    cells: Sequence[CellData],
    rows: Sequence[dict],
    others: Sequence[CellData],
    other_rows: Sequence[dict],
    names: tuple[str, str],
):
    """Both studies' greedy score against team size (± SEM over runs), a line per study and
    per value of the other grid keys; None when team size is no grid key."""
    if "n_agents" not in cells[0].values:
        return None
    tagged, by_cell = [], {}
    for name, group, table in ((names[0], cells, rows), (names[1], others, other_rows)):
        score = {r["cell"]: r for r in table}
        for c in group:
            key = f"{name}/{c.id}"
            tagged.append(dataclasses.replace(c, id=key, values={"study": name, **c.values}))
            by_cell[key] = score[c.id]
    title = f"Quality of knowledge: {names[0]} beside {names[1]}"
    return figures.score_against(tagged, by_cell, "n_agents", "team size N", title)


def _num(x: float, digits: int = 1) -> str:
    return "—" if math.isnan(x) else f"{x:.{digits}f}"


def _pm(x: float, sem: float, sign: str = "") -> str:
    return "—" if math.isnan(x) else f"{x:{sign}.1f} ± {_num(sem)}"


def markdown(
    names: tuple[str, str],
    other_dir: Path,
    scores: Sequence[dict],
    noise: Sequence[dict],
    magic: tuple[dict[str, dict], dict[str, dict]],
) -> list[str]:
    """``report.md``'s section "Beside …": the score table, the noise table and both magic
    team sizes."""
    me, other = names
    lines = [
        f"## Beside {other} (`{other_dir}`)",
        "",
        f"Greedy score ± SEM over runs; the difference is {me} − {other}, its SEM the two "
        "SEMs in quadrature (independent runs).",
        "",
        f"| cell | {me}: runs | {me} | {other}: runs | {other} | difference | in SEMs |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in scores:
        lines.append(
            f"| {r['cell']} | {r['runs']} | {_pm(r['greedy_score'], r['greedy_sem'])} | "
            f"{r['other_runs'] or '—'} | {_pm(r['other_greedy_score'], r['other_greedy_sem'])} | "
            f"{_pm(r['difference'], r['difference_sem'], '+')} | {_num(r['difference_in_sems'])} |"
        )
    if noise:
        lines += [
            "",
            "Noise tests at the trained team size (#Ts = #Tr): score ± SEM over network sets.",
            "",
            f"| cell | p | {me} | sets | {other} | sets |",
            "|---|---:|---:|---:|---:|---:|",
        ]
        for r in noise:
            lines.append(
                f"| {r['cell']} | {r['noise']} | {_pm(r['score_mean'], r['score_sem'])} | "
                f"{r['sets'] or '—'} | {_pm(r['other_score_mean'], r['other_score_sem'])} | "
                f"{r['other_sets'] or '—'} |"
            )
    if magic[0] or magic[1]:
        lines += ["", "| magic team size | " + " | ".join(names) + " |", "|---|---|---|"]
        for group in dict.fromkeys([*magic[0], *magic[1]]):
            shown = [_magic(m.get(group)) for m in magic]
            lines.append(f"| {group} | {shown[0]} | {shown[1]} |")
    return lines


def _magic(m: dict | None) -> str:
    """A magic team size with its score and 95 % bootstrap interval, as one table cell."""
    if m is None:
        return "—"
    lo, hi = m["size_interval_95"]
    return f"{best_sizes(m)} ({m['score']:.1f} %; 95 % interval N = {lo}–{hi})"
