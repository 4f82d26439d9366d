"""Running a study: every cell trained and evaluated, resumably, through a small backend.

The study directory holds ``study.yaml`` (the study, scale and overrides it was started with) and
``cells/<cell id>/``, one run directory per cell. Running a study again skips the cells that are
finished (``summary.json`` and ``eval/results.json`` present), resumes a cell that has a
checkpoint, and starts the others; every result file is written atomically. Cells are executed by
a :class:`Backend`: :class:`LocalBackend` runs them one after the other in this process; a
distributed backend only has to implement ``run``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol

import yaml

from sosrl.config import ConfigError, to_dict
from sosrl.evaluation.report_tables import write_table
from sosrl.evaluation.run_eval import evaluate_run, score_name
from sosrl.experiment import load_config, resolved
from sosrl.studies.config import Cell, StudyConfig, plan
from sosrl.trainers.outputs import atomic_write_text

CellJob = Callable[[Cell], None]


class Backend(Protocol):
    """Runs cell jobs; how and where is the backend's business."""

    def run(self, cells: Sequence[Cell], job: CellJob) -> None: ...


class LocalBackend:
    """One cell after the other, in this process."""

    def run(self, cells: Sequence[Cell], job: CellJob) -> None:
        for cell in cells:
            job(cell)


def cell_state(run_dir: Path) -> str:
    """``done``, ``resumable``, ``started`` (a config but no checkpoint) or ``new`` (nothing
    but the cell's grid values)."""
    if (run_dir / "summary.json").is_file() and (run_dir / "eval" / "results.json").is_file():
        return "done"
    if (run_dir / "checkpoint.pt").is_file() and (run_dir / "config.yaml").is_file():
        return "resumable"
    if (run_dir / "config.yaml").is_file():
        return "started"
    return "new"


def prepare(
    study: StudyConfig, scale: str, overrides: list[str], out: Path
) -> tuple[Path, list[Cell]]:
    """Plan the cells and create (or check) the study directory, before any training."""
    study_dir = out / f"{study.name}-{scale}"
    cells = [_placed(c, study_dir) for c in plan(study, scale, overrides)]
    record = {"study": to_dict(study), "scale": scale, "overrides": list(overrides)}
    marker = study_dir / "study.yaml"
    if marker.is_file():
        if yaml.safe_load(marker.read_text()) != record:
            raise ConfigError(
                "study",
                str(study_dir),
                "holds a different study (or scale, or overrides); choose --out",
            )
    else:
        study_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(marker, yaml.safe_dump(record, sort_keys=False))
    for cell in cells:  # a cell directory must hold this cell's config, or nothing
        cell_dir = study_dir / "cells" / cell.id
        cfg_file = cell_dir / "config.yaml"
        if cfg_file.is_file() and _unplaced(load_config(str(cfg_file))) != _unplaced(cell.config):
            raise ConfigError("study", str(cfg_file), "holds another config than this cell's")
        if not (cell_dir / "cell.yaml").is_file():  # the grid values, for the report
            cell_dir.mkdir(parents=True, exist_ok=True)
            atomic_write_text(cell_dir / "cell.yaml", yaml.safe_dump(cell.values, sort_keys=False))
    return study_dir, cells


def run_study(
    study: StudyConfig,
    scale: str,
    overrides: list[str],
    out: Path,
    backend: Backend | None = None,
    progress: bool = True,
) -> Path:
    """Train and evaluate every cell not yet done; returns the study directory."""
    from torch.utils.tensorboard import SummaryWriter

    from sosrl.trainers.checkpoint import tensorboard_start
    from sosrl.trainers.iql import CHECKPOINT, train
    from sosrl.trainers.outputs import write_config

    study_dir, cells = prepare(study, scale, overrides, out)
    spec = study.at(scale)[2]
    total, started = len(cells), time.perf_counter()
    done_before = sum(cell_state(study_dir / "cells" / c.id) == "done" for c in cells)
    counter = {"n": done_before}

    def job(cell: Cell) -> None:
        run_dir = study_dir / "cells" / cell.id
        state = cell_state(run_dir)
        if state == "done":
            return
        if progress:
            print(
                f"[{counter['n'] + 1}/{total}] {cell.id}: {state} "
                f"({cell.config.train.runs} runs, {cell.config.train.episodes} episodes)"
            )
        if state == "new":  # the folder holds only the cell's grid values so far
            write_config(cell.config, run_dir)
        if not (run_dir / "summary.json").is_file():
            resume = state == "resumable"
            purge = tensorboard_start(run_dir / CHECKPOINT, resume)
            with SummaryWriter(str(run_dir / "tb"), purge_step=purge) as writer:
                train(
                    cell.config,
                    run_dir,
                    resume=resume,
                    progress=progress,
                    logger=writer,
                )
        rows = evaluate_run(run_dir, spec)
        (run_dir / "eval").mkdir(exist_ok=True)
        write_table(rows, run_dir / "eval" / "results")
        counter["n"] += 1
        if progress:
            print(
                f"    greedy {rows[0]['score_mean']:.1f} {score_name(cell.config.task)}  "
                f"({time.perf_counter() - started:,.0f} s so far)"
            )

    (backend or LocalBackend()).run(cells, job)
    return study_dir


def _unplaced(cfg):
    """A cell's config without where it lies (``train.out_dir`` and ``name``): the same study
    reached by another spelling of ``--out`` (relative, absolute, through a link) or moved
    elsewhere holds the same cells."""
    import dataclasses

    return dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, out_dir="", name=""))


def _placed(cell: Cell, study_dir: Path) -> Cell:
    """The cell with its run directory inside the study (``train.out_dir`` and ``name``)."""
    import dataclasses

    train_cfg = dataclasses.replace(
        cell.config.train, out_dir=str(study_dir / "cells"), name=cell.id
    )
    return dataclasses.replace(cell, config=dataclasses.replace(cell.config, train=train_cfg))


def resolved_cells(cells: Sequence[Cell]) -> list[dict]:
    return [{"id": c.id, "values": c.values, "config": resolved(c.config)} for c in cells]
