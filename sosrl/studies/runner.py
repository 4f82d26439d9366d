"""Running a study: every cell trained and evaluated, resumably, by a backend.

The study directory holds ``study.yaml`` (the study, scale and overrides it was started with),
``cells/<cell id>/``, one run directory per cell, and ``packs/<pack id>/`` for the cells that
train together (their checkpoint, ``pack.yaml`` naming them, the training's throughput log).
Running a study again skips the cells that are finished (``summary.json`` and
``eval/results.json`` present), resumes a training that has a checkpoint, and starts the others;
every result file is written atomically.

The driver (:func:`run_study`) plans the trainings (:mod:`sosrl.studies.units`) and hands them,
largest first, to a :class:`Backend`, which runs :func:`~sosrl.studies.task.run_unit` for each
— :class:`LocalBackend` one after the other in this process, the Dask backend
(:mod:`sosrl.studies.cluster`) on a cluster's workers — and reports each result as it comes.
A cell that fails does not stop the others: the study ends with :class:`StudyFailed`, naming
every failed cell and its error.
"""

from __future__ import annotations

import dataclasses
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, Protocol

from sosrl.config import ConfigError, dump_yaml, from_dict, load_yaml, to_dict
from sosrl.experiment import unplaced
from sosrl.files import make_folder, write_text
from sosrl.progress import note, progress_bar
from sosrl.rundir.layout import CHECKPOINT, CONFIG
from sosrl.rundir.read import read_run_config
from sosrl.studies.config import Cell, StudyConfig, plan
from sosrl.studies.layout import (
    CELL_VALUES,
    CELLS,
    ERROR_RECORD,
    STUDY_RECORD,
    cell_dir,
    cell_state,
)
from sosrl.studies.lease import STALE_AFTER
from sosrl.studies.task import Failure, UnitResult, UnitTask, run_unit
from sosrl.studies.units import plan_trainings, unit_cost, unit_dir
from sosrl.trainers.memory import bytes_per_run, check_fits
from sosrl.viewing.video import require_video_writer

Outcome = UnitResult | Failure
"""What a task gave: its result, or how it failed."""


class Backend(Protocol):
    """Runs a study's tasks and yields each with its outcome as it finishes; how and where is
    the backend's business. ``slots``: how many tasks it runs at once."""

    slots: int
    slot_bytes: int | None
    """The memory of one slot (a worker's limit), or None: this machine's, shared by the
    slots."""
    in_process: bool
    """Whether the tasks run in this process: then this machine's memory and packages are
    theirs (checked before anything starts) and a training's own progress bar can show."""

    def probe(self, study_dir: Path) -> None:
        """Check, before any training, that the backend can work in ``study_dir``."""

    def run(
        self, tasks: Sequence[UnitTask], started: Callable[[UnitTask], None]
    ) -> Iterator[tuple[UnitTask, Outcome]]: ...


class LocalBackend:
    """One task after the other, in this process (with the training's own progress bar)."""

    slots = 1
    slot_bytes = None
    in_process = True

    def probe(self, study_dir: Path) -> None:
        pass  # this process made the folder

    def run(
        self, tasks: Sequence[UnitTask], started: Callable[[UnitTask], None]
    ) -> Iterator[tuple[UnitTask, Outcome]]:
        for task in tasks:
            started(task)
            try:
                result: Outcome = run_unit(task)
            except Exception as err:  # the cell's failure, reported; the others go on
                result = Failure(err, traceback.format_exc())
            yield task, result


class StudyFailed(Exception):
    """Some cells of a study failed; the others are done. ``failures``: each failed unit's
    cell ids and its error."""

    def __init__(self, study_dir: Path, failures: list[tuple[str, Failure]], total: int):
        self.study_dir = study_dir
        self.failures = failures
        lines = [f"{len(failures)} of {total} trainings failed in {study_dir}:"]
        lines += [f"  {name}: {_one_line(f.error)}" for name, f in failures]
        lines.append(f"tracebacks: {CELLS}/<cell>/{ERROR_RECORD}")
        lines.append("fix the cause and run the same command again: finished cells are kept")
        super().__init__("\n".join(lines))


def planned(
    study: StudyConfig, scale: str, overrides: list[str], out: Path
) -> tuple[Path, list[Cell]]:
    """The study directory and its cells, placed in it, checked against the study the
    directory was started with (if it was); nothing is written."""
    study_dir = out / f"{study.name}-{scale}"
    cells = [_placed(c, study_dir) for c in plan(study, scale, overrides)]
    spec = study.at(scale)[2]
    for cell in cells:  # the tests after training must be playable too
        spec.check_team_sizes(cell.config, "eval.team_sizes")
    marker = study_dir / STUDY_RECORD
    if marker.is_file() and not _same_record(load_yaml(marker), _record(study, scale, overrides)):
        other = "holds a different study (or scale, or overrides); choose --out"
        raise ConfigError("study", str(study_dir), other)
    for cell in cells:  # a cell directory must hold this cell's config, or nothing
        cfg_file = cell_dir(study_dir, cell.id) / CONFIG
        if cfg_file.is_file() and unplaced(read_run_config(cfg_file)) != unplaced(cell.config):
            raise ConfigError("study", str(cfg_file), "holds another config than this cell's")
    return study_dir, cells


def _record(study: StudyConfig, scale: str, overrides: list[str]) -> dict:
    return {"study": to_dict(study), "scale": scale, "overrides": list(overrides)}


def _same_record(held: Any, record: dict) -> bool:
    """Whether ``held`` (a ``study.yaml``) records the study of ``record``. A record written
    before a field was added to the schema (``eval.max_steps``, ``eval.select``) lacks it: it
    is compared with that field at its default, the value it ran with."""
    if held == record:
        return True
    try:
        study = from_dict(StudyConfig, held["study"], prefix="study")
    except (KeyError, TypeError, ConfigError):
        return False
    return {**held, "study": to_dict(study)} == record


def check_local(cells: list[Cell]) -> None:
    """Refuse, before anything, a study to train in this process with a cell too large for
    this machine's memory or one filming its tests without a video writer."""
    for cell in cells:
        check_fits([cell.config])
        if cell.config.train.eval_video:
            require_video_writer("train.eval_video")


def planned_here(
    study: StudyConfig, scale: str, overrides: list[str], out: Path, local: bool
) -> tuple[Path, list[Cell]]:
    """:func:`planned`, and for a study trained in this process (``local``) its cells checked
    to fit (:func:`check_local`): the refusals a run and its estimate both make first."""
    study_dir, cells = planned(study, scale, overrides, out)
    if local:
        check_local(cells)
    return study_dir, cells


def trainings_to_do(
    study_dir: Path,
    cells: list[Cell],
    pack: bool,
    pack_max: int | None,
    slots: int,
    slot_bytes: int | None,
) -> tuple[list[list[Cell]], list[list[Cell]], str | None]:
    """The trainings :func:`plan_trainings` makes of ``cells``; those of them that hold a cell
    not yet done, in its order (what a run trains and its estimate prices); and its note on
    how they were split."""
    units, split = plan_trainings(study_dir, cells, pack, pack_max, slots, slot_bytes)
    todo = [u for u in units if any(cell_state(cell_dir(study_dir, c.id)) != "done" for c in u)]
    return units, todo, split


def prepare(
    study: StudyConfig, scale: str, overrides: list[str], study_dir: Path, cells: list[Cell]
) -> None:
    """Create (or complete) the planned study directory and its cells' grid values, before
    any training."""
    marker = study_dir / STUDY_RECORD
    if not marker.is_file():
        make_folder(study_dir)
        write_text(marker, dump_yaml(_record(study, scale, overrides)))
    for cell in cells:
        home = cell_dir(study_dir, cell.id)
        if not (home / CELL_VALUES).is_file():  # the grid values, for the report
            make_folder(home)
            write_text(home / CELL_VALUES, dump_yaml(cell.values))


def run_study(
    study: StudyConfig,
    scale: str,
    overrides: list[str],
    out: Path,
    backend: Backend | None = None,
    progress: bool = True,
    pack: bool = True,
    pack_max: int | None = None,
    threads: int = 1,
    stale_after: float = STALE_AFTER,
) -> Path:
    """Train and evaluate every cell not yet done; returns the study directory, or raises
    :class:`StudyFailed` when some cells failed (after all the others are done).

    With ``pack`` (the default), cells that differ only in values that may differ between
    worlds (reward parameters, time limit, seed) train together, up to ``pack_max`` runs a
    training (default: what fits in half the memory available, shared by the backend's
    slots); each cell's run directory is written as if it had trained alone, with
    bit-identical results (CPU). ``threads``: torch threads of each training;
    ``stale_after``: seconds without a heartbeat after which a cell's lease is taken over.
    """
    backend = backend or LocalBackend()
    local = backend.in_process  # a cluster's workers are sized by their limits
    study_dir, cells = planned_here(study, scale, overrides, out, local)
    prepare(study, scale, overrides, study_dir, cells)
    spec = study.at(scale)[2]
    backend.probe(study_dir)
    slots, slot_bytes = backend.slots, backend.slot_bytes
    units, todo, split = trainings_to_do(study_dir, cells, pack, pack_max, slots, slot_bytes)
    shown = progress and local
    tasks = [UnitTask(str(study_dir), tuple(u), spec, threads, stale_after, shown) for u in todo]
    done_before = len(cells) - sum(len(t.cells) for t in tasks)
    bar = progress_bar(len(cells), "cells", "cell", enabled=progress, initial=done_before)
    _announce(bar, backend, cells, units, split, tasks, progress)
    clock = _Clock(sum(unit_cost(t.cells) for t in tasks))
    finished = [done_before]

    def started(task: UnitTask) -> None:
        if progress:
            tc, at = task.cells[0].config.train, f"[{finished[0] + 1}/{len(cells)}]"
            resume = (unit_dir(study_dir, task.cells) / CHECKPOINT).is_file()
            state = "resumable" if resume else cell_state(cell_dir(study_dir, task.cells[0].id))
            runs = sum(c.config.train.runs for c in task.cells)
            budget = f"{tc.episodes} episodes"
            if tc.env_steps:
                budget += f" or {tc.env_steps:,} env steps"
            note(bar, f"{at} {task.name}: {state} ({runs} runs, {budget})")

    failures: list[tuple[str, Failure]] = []
    with bar:
        for task, outcome in backend.run(tasks, started):
            clock.add(unit_cost(task.cells))
            if isinstance(outcome, Failure):
                failures.append((task.name, outcome))
                _record_failure(bar, study_dir, task, outcome, progress)
                continue
            finished[0] += len(outcome.cells)
            _report_outcome(bar, outcome, clock, progress, local)
    if failures:
        raise StudyFailed(study_dir, failures, len(tasks))
    undone = [c.id for c in cells if cell_state(cell_dir(study_dir, c.id)) != "done"]
    if undone:  # never so by design; said rather than reported as a finished study
        raise StudyFailed(study_dir, [(", ".join(undone), _NOT_DONE)], len(tasks))
    return study_dir


def _announce(bar, backend: Backend, cells, units, split, tasks, progress: bool) -> None:
    """Say how the cells will train (packed trainings, workers) and warn of a training near
    or over a worker's memory (shown without progress too)."""
    if progress and len(units) < len(cells):
        sizes = ", ".join(str(sum(c.config.train.runs for c in u)) for u in units)
        trainings = "1 training" if len(units) == 1 else f"{len(units)} trainings"
        note(bar, f"{len(cells)} cells in {trainings} of {sizes} runs (packed)")
    if progress and split:
        note(bar, split)
    if progress and not backend.in_process and tasks:
        note(bar, f"{len(tasks)} trainings on {backend.slots} workers, largest first")
    for task in tasks if backend.slot_bytes else ():
        need = sum(bytes_per_run(c.config) * c.config.train.runs for c in task.cells)
        if need > 0.9 * backend.slot_bytes:
            note(
                bar,
                f"warning: {task.name} needs about {need / 2**30:.1f} GiB, near or over a "
                f"worker's {backend.slot_bytes / 2**30:.1f} GiB: Dask may stop it (give the "
                "workers more memory, or fewer runs a cell)",
            )


def _record_failure(bar, study_dir: Path, task: UnitTask, outcome: Failure, progress: bool):
    """Keep a failed training's traceback in each of its cells until the cell is done."""
    for cell in task.cells:
        write_text(cell_dir(study_dir, cell.id) / ERROR_RECORD, outcome.traceback)
    if progress:
        note(bar, f"    {task.name}: FAILED, {_one_line(outcome.error)}")


def _report_outcome(bar, outcome, clock: _Clock, progress: bool, local: bool) -> None:
    """A finished training's cells: one line each (greedy score, where it ran, time left),
    and a warning where its lease was taken over while it trained."""
    for name in outcome.lost:
        note(
            bar,
            f"warning: {name}'s lease was taken over while it trained (a stall "
            "longer than --lease-timeout): its work was done twice, same results",
        )
    for cell in outcome.cells:
        bar.update(1)
        if progress:
            where = "" if local else f" on {outcome.host}:{outcome.pid}"
            score = f"greedy {cell.score:.1f} {cell.unit}"
            if not cell.worked:  # a second driver, or a task re-queued meanwhile
                score = f"done by another task, {score}"
            note(bar, f"    {cell.id}: {score}{where}  ({clock})")


_NOT_DONE = Failure(RuntimeError("left unfinished by every task; run the study again"), "")


def _one_line(error: BaseException) -> str:
    text = str(error).strip().splitlines()
    return f"{type(error).__name__}: {text[0] if text else ''}"


class _Clock:
    """The study's elapsed time, and the time left estimated from the work done so far."""

    def __init__(self, total_cost: int):
        self.start = time.perf_counter()
        self.total, self.done = max(total_cost, 1), 0

    def add(self, cost: int) -> None:
        self.done += cost

    def __str__(self) -> str:
        elapsed = time.perf_counter() - self.start
        if self.done >= self.total:
            return f"{elapsed:,.0f} s in all"
        left = elapsed * (self.total - self.done) / max(self.done, 1)
        return f"{elapsed:,.0f} s so far, about {left:,.0f} s left"


def _placed(cell: Cell, study_dir: Path) -> Cell:
    """The cell with its run directory inside the study (``train.out_dir`` and ``name``)."""
    train_cfg = dataclasses.replace(cell.config.train, out_dir=str(study_dir / CELLS), name=cell.id)
    return dataclasses.replace(cell, config=dataclasses.replace(cell.config, train=train_cfg))
