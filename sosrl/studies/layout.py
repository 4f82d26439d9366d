"""A study directory on disk: its names, a cell's state, and the records its tasks keep.

As :mod:`sosrl.rundir.layout` is for one run, this module is for a study (docs/studies.md)::

    <name>-<scale>/
      study.yaml                  the study, scale and overrides it was started with
      cells/<cell id>/            each cell's run directory (sosrl.rundir), with
        cell.yaml                   its grid values,
        task.yaml                   where its last task worked on it, and its seconds of work
                                    in all sittings,
        sittings.yaml               the work of tasks that stopped before the cell was done
                                    (gone once task.yaml holds it),
        error.txt                   the traceback of its last failed task (gone once done),
        cell.lock                   the lease of the task on it (sosrl.studies.lease)
      packs/pack-<hash>/          the training of cells trained as one: pack.yaml, checkpoint

Everything else in the package finds these places through the functions here, never by
spelling a name.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import yaml

from sosrl.experiment import ExperimentConfig
from sosrl.files import write_json, write_text
from sosrl.rundir.layout import (
    CHECKPOINT,
    CONFIG,
    EVAL,
    EVAL_TABLE,
    NETWORKS,
    PACK_RECORD,
    SUMMARY,
    write_pack_record,
)
from sosrl.rundir.read import read_eval_table, read_summary

STUDY_RECORD = "study.yaml"
"""In a study directory: the study, scale and overrides it was started with."""
CELLS = "cells"
"""The folder of the cells' run directories."""
PACKS = "packs"
"""The folder of the packs' directories (cells trained as one)."""
CELL_VALUES = "cell.yaml"
"""In each cell's run directory: the cell's grid values."""
TASK_RECORD = "task.yaml"
"""In a cell's run directory: where its last task worked on it, and the seconds of work that
the cell took in all, over every sitting."""
SITTINGS_RECORD = "sittings.yaml"
"""In a cell's run directory: the work of each task that stopped before the cell was done
(killed, or failed), for the next task's ``task.yaml``."""
PARTIAL_EVAL = "partial.json"
"""In a cell's ``eval/`` folder while its tests are played: the spec, the seed and the rows
played so far, so that tests stopped mid-way go on where they stopped (gone once done)."""
ERROR_RECORD = "error.txt"
"""In a cell's run directory: the traceback of its last failed task (gone once it is done)."""


def cell_dir(study_dir: Path, cell_id: str) -> Path:
    """The run directory of the cell ``cell_id``."""
    return study_dir / CELLS / cell_id


def cell_dirs(study_dir: Path) -> list[Path]:
    """Every cell directory the study holds now, sorted by name."""
    return sorted(p for p in (study_dir / CELLS).glob("*") if p.is_dir())


def pack_dir(study_dir: Path, name: str) -> Path:
    """The directory of the pack ``name`` (:func:`sosrl.studies.units.pack_id`)."""
    return study_dir / PACKS / name


def pack_dirs(study_dir: Path) -> list[Path]:
    """Every pack directory the study holds now, sorted by name (with a ``pack.yaml`` or
    not: a pack killed before it wrote one is a folder all the same)."""
    return sorted(p for p in (study_dir / PACKS).glob("*") if p.is_dir())


def recorded_packs(study_dir: Path) -> list[Path]:
    """The pack directories that hold a ``pack.yaml``, sorted by name."""
    return [d for d in pack_dirs(study_dir) if (d / PACK_RECORD).is_file()]


def record_pack(study_dir: Path, home: Path, cell_ids: Sequence[str]) -> None:
    """Write ``home``'s ``pack.yaml``: it trains the cells ``cell_ids`` (their run
    directories, relative to ``home``)."""
    write_pack_record(home, [str(Path("..", "..", CELLS, i)) for i in cell_ids])


def trained(run_dir: Path) -> bool:
    """Whether the cell's training is done (its ``summary.json`` is written)."""
    return (run_dir / SUMMARY).is_file()


def evaluated(run_dir: Path) -> bool:
    """Whether the cell's evaluation is done (its ``eval/results.json`` is written)."""
    return (run_dir / EVAL / f"{EVAL_TABLE}.json").is_file()


def cell_state(run_dir: Path) -> str:
    """``done``, ``resumable``, ``started`` (a config but no checkpoint) or ``new`` (nothing
    but the cell's grid values)."""
    if trained(run_dir) and evaluated(run_dir):
        return "done"
    if (run_dir / CHECKPOINT).is_file() and (run_dir / CONFIG).is_file():
        return "resumable"
    if (run_dir / CONFIG).is_file():
        return "started"
    return "new"


def cell_summary(run_dir: Path, cfg: ExperimentConfig | None = None) -> dict[str, Any]:
    """A trained cell's ``summary.json``, checked (:func:`sosrl.rundir.read.read_summary`)."""
    return read_summary(run_dir / SUMMARY, cfg)


def greedy_score(run_dir: Path) -> float:
    """A finished cell's greedy score, from its evaluation table's first row."""
    return float(read_eval_table(run_dir)[0]["score_mean"])


PHASES = ("training", "tests")
"""The phases of a task's work a cell's records split its seconds into: the unit's training
(the greedy test that ends it included) and the study's tests of the cell."""


def write_task_record(
    run_dir: Path,
    host: str,
    pid: int,
    seconds: float,
    resumed: bool,
    phases: dict[str, float] | None = None,
) -> None:
    """Record the task that finished the cell: its host and process, the seconds of work the
    cell took (this task's and every earlier sitting's, :func:`add_sitting`), whether it
    resumed from a checkpoint, this task's seconds in each of :data:`PHASES`, and the earlier
    sittings themselves."""
    earlier = sittings(run_dir)
    total = seconds + sum(s["seconds"] for s in earlier)
    record: dict[str, Any] = {"host": host, "pid": pid, "seconds": round(total, 3)}
    record |= {"resumed": resumed, "this_sitting": round(seconds, 3), **_rounded(phases)}
    if earlier:
        record["earlier_sittings"] = earlier
    write_text(run_dir / TASK_RECORD, yaml.safe_dump(record, sort_keys=False))
    (run_dir / SITTINGS_RECORD).unlink(missing_ok=True)


def add_sitting(
    run_dir: Path,
    host: str,
    pid: int,
    seconds: float,
    ended: str,
    phases: dict[str, float] | None = None,
) -> None:
    """Record the work of a task that stopped before the cell was done: its host, process,
    seconds of work on the cell, how it ended (``"abandoned"``: its lease went stale and was
    taken over, its phases unknown; ``"failed"``: it raised) and, where known, its seconds in
    each of :data:`PHASES`."""
    entry = {"host": host, "pid": pid, "seconds": round(seconds, 3), "ended": ended}
    write_text(
        run_dir / SITTINGS_RECORD, yaml.safe_dump([*sittings(run_dir), entry | _rounded(phases)])
    )


def _rounded(phases: dict[str, float] | None) -> dict[str, float]:
    return {k: round(float(phases[k]), 3) for k in PHASES if k in phases} if phases else {}


def sittings(run_dir: Path) -> list[dict[str, Any]]:
    """The earlier sittings recorded by :func:`add_sitting` (none when there is no record or
    it cannot be read: a cell's cost is then counted short, never refused)."""
    try:
        entries = yaml.safe_load((run_dir / SITTINGS_RECORD).read_text())
    except (OSError, yaml.YAMLError):
        return []
    if not isinstance(entries, list):
        return []
    return [e for e in entries if isinstance(e, dict) and isinstance(e.get("seconds"), int | float)]


def save_partial_eval(run_dir: Path, spec: Any, seed: int, rows: Sequence[dict[str, Any]]) -> None:
    """Record the test rows of ``run_dir`` played so far (``eval/``:data:`PARTIAL_EVAL`) under
    ``spec``, ``seed`` and the cell's networks (their file's digest)."""
    record = {"spec": asdict(spec), "seed": seed, "networks": _digest(run_dir / NETWORKS)}
    write_json(run_dir / EVAL / PARTIAL_EVAL, {**record, "rows": list(rows)})


def partial_eval(run_dir: Path, spec: Any, seed: int) -> list[dict[str, Any]]:
    """The rows an interrupted evaluation of ``run_dir`` recorded under the same ``spec``,
    ``seed`` and networks; none when there is no record, it cannot be read, or it was made
    under others (they would be other rows)."""
    try:
        record = json.loads((run_dir / EVAL / PARTIAL_EVAL).read_text())
        same = record["spec"] == json.loads(json.dumps(asdict(spec))) and record["seed"] == seed
        same = same and record["networks"] == _digest(run_dir / NETWORKS)
        rows = record["rows"] if same else []
    except (OSError, ValueError, KeyError, TypeError):
        return []
    if not isinstance(rows, list):
        return []
    return [r for r in rows if isinstance(r, dict) and {"test", "noise", "tested"} <= r.keys()]


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def task_seconds(run_dir: Path) -> float:
    """The seconds of work a finished cell took, over all its sittings (``task.yaml``; 0
    without)."""
    try:
        return float(yaml.safe_load((run_dir / TASK_RECORD).read_text())["seconds"])
    except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError):
        return 0.0
