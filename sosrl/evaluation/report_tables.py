"""Evaluation tables: CSV and JSON with mean, SEM and counts, written atomically; the SEM."""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np


def standard_error(x: Any) -> float:
    """Standard error of the mean of the values ``x`` (1-D; a tensor, array or list): sample
    standard deviation (ddof = 1) over √n. NaN for fewer than two values, which hold no spread
    to estimate it from (reporting 0 would claim a certainty they do not give)."""
    values = np.asarray(x, dtype=np.float64).reshape(-1)
    if values.size < 2:
        return float("nan")
    return float(values.std(ddof=1) / np.sqrt(values.size))


def write_table(rows: Sequence[dict[str, Any]], path_stem: Path) -> tuple[Path, Path]:
    """Write ``rows`` to ``<stem>.csv`` and ``<stem>.json``; returns both paths."""
    if not rows:
        raise ValueError("no rows to write")
    columns = list(dict.fromkeys(k for row in rows for k in row))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns)
    writer.writeheader()
    writer.writerows(rows)
    csv_path, json_path = path_stem.with_suffix(".csv"), path_stem.with_suffix(".json")
    _atomic(csv_path, buf.getvalue())
    _atomic(json_path, json.dumps(list(rows), indent=2) + "\n")
    return csv_path, json_path


def _atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
