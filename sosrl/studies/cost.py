"""What each cell of a study cost: its seconds of work over every sitting, split by phase, and
its runs' env steps (the report's ``cost.csv`` and its section "Cost").

The seconds are the cells' records (``task.yaml``, :func:`~sosrl.studies.layout.write_task_record`):
each sitting's work on the cell, in the training (the greedy test that ends it included) and
the study's tests where the sitting said. What no phase holds is the rest: leases and records,
and sittings that ended without saying (killed, their lease taken over; or recorded before
records split phases). A cell recorded before records counted every sitting holds its last
sitting's seconds only, and says so (``all_sittings`` false).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import yaml

from sosrl.studies.cells import CellData
from sosrl.studies.layout import PHASES, TASK_RECORD

COLUMNS = ("training", "tests", "other", "seconds")


def cost_rows(cells: Sequence[CellData]) -> list[dict[str, Any]]:
    """One row a cell: seconds of ``training``, ``tests``, ``other`` and in all (``seconds``),
    the ``sittings`` counted, whether they are ``all_sittings``, and its runs' env steps to
    their last episode (``run_steps_median``, ``run_steps_slowest``). None where the records
    do not tell: phases no sitting split, sittings not all counted."""
    return [_row(cell) for cell in cells]


def _row(cell: CellData) -> dict[str, Any]:
    record = _record(cell)
    earlier = [s for s in record.get("earlier_sittings", []) if isinstance(s, dict)]
    sittings = [record, *earlier]
    said = any(p in s for s in sittings for p in PHASES)  # None: no sitting split its seconds
    phases = {p: sum(_seconds(s, p) for s in sittings) for p in PHASES}
    total = _seconds(record, "seconds")
    steps = np.nansum(cell.lengths, axis=1) if cell.lengths is not None else np.zeros(0)
    return {
        "cell": cell.id,
        **{p: round(v, 1) if said else None for p, v in phases.items()},
        "other": round(max(0.0, total - sum(phases.values())), 1),
        "seconds": round(total, 1),
        "sittings": len(sittings) if "this_sitting" in record else None,
        "all_sittings": "this_sitting" in record,
        "run_steps_median": int(np.median(steps)) if steps.size else 0,
        "run_steps_slowest": int(steps.max()) if steps.size else 0,
    }


def _record(cell: CellData) -> dict[str, Any]:
    """The cell's ``task.yaml`` ({} when it has none or it cannot be read: a cost counted
    short, never a report refused)."""
    try:
        record = yaml.safe_load((cell.run_dir / TASK_RECORD).read_text())
    except (OSError, yaml.YAMLError):
        return {}
    return record if isinstance(record, dict) else {}


def _seconds(entry: dict[str, Any], key: str) -> float:
    value = entry.get(key, 0.0)
    return float(value) if isinstance(value, int | float) else 0.0


def _sum(values: list[float | None]) -> float | None:
    """The sum of what is known; None when nothing is."""
    known = [v for v in values if v is not None]
    return sum(known) if known else None


def _number(value: float | None) -> str:
    return "–" if value is None else f"{value:,.0f}"


def markdown(rows: Sequence[dict[str, Any]]) -> list[str]:
    """report.md's section "Cost": the rows as a table, with a total."""
    if not rows:
        return []
    lines = [
        "## Cost",
        "",
        "Seconds of work a cell took over all its sittings (`task.yaml`): its training (the",
        "greedy test that ends it included), the study's tests, and the rest (leases and",
        "records, and sittings that ended without saying which phase they were in). Env steps:",
        "each run's, to its last episode.",
        "",
        "| cell | training s | tests s | other s | total s | sittings | run env steps: median "
        "| slowest |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        mark = "" if r["all_sittings"] else " *"
        seconds = " | ".join(_number(r[c]) for c in COLUMNS)
        steps = f"{r['run_steps_median']:,} | {r['run_steps_slowest']:,}"
        lines.append(f"| {r['cell']}{mark} | {seconds} | {_number(r['sittings'])} | {steps} |")
    totals = " | ".join(f"**{_number(_sum([r[c] for r in rows]))}**" for c in COLUMNS)
    lines.append(f"| all | {totals} | | | |")
    if not all(r["all_sittings"] for r in rows):
        lines += [
            "",
            "\\* Recorded before a cell's record counted every sitting: its last sitting only.",
        ]
    return [*lines, ""]
