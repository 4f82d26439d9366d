"""One task of a study: train a unit (a cell, or a pack of cells) and evaluate its cells.

:func:`run_unit` is what a backend executes, in the driver's process or on a cluster's worker;
it takes and returns plain data (:class:`UnitTask`, :class:`UnitResult`), so that it can be
sent to another process. It holds every cell's lease (:mod:`sosrl.studies.lease`) while it
works: of two tasks for the same cell — a task re-queued while a slow worker still trains it,
two drivers on one study — the second waits, and then finds the cell done. A task whose cell
has a checkpoint resumes from it (a worker killed mid-cell loses only what came after its last
checkpoint), and every result file is written atomically.
"""

from __future__ import annotations

import os
import socket
import time
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from pathlib import Path

import torch

from sosrl.allocator import keep_freed_memory
from sosrl.envs.registry import get_task
from sosrl.errors import InputError
from sosrl.files import make_folder, write_table
from sosrl.rundir.evaluate import EvalConfig, evaluate_run
from sosrl.rundir.layout import (
    CHECKPOINT,
    CONFIG,
    EVAL,
    EVAL_TABLE,
    write_config,
)
from sosrl.rundir.training import train_runs
from sosrl.studies.config import Cell
from sosrl.studies.layout import (
    ERROR_RECORD,
    PARTIAL_EVAL,
    PHASES,
    STUDY_RECORD,
    add_sitting,
    cell_dir,
    cell_state,
    evaluated,
    greedy_score,
    partial_eval,
    record_pack,
    save_partial_eval,
    trained,
    write_task_record,
)
from sosrl.studies.lease import STALE_AFTER, Lease
from sosrl.studies.units import cell_cost, unit_dir


@dataclass(frozen=True)
class UnitTask:
    """Everything a worker needs to train and evaluate one unit."""

    study_dir: str
    cells: tuple[Cell, ...]
    eval: EvalConfig
    threads: int = 1
    """Torch threads of the training (``--threads``)."""
    stale_after: float = STALE_AFTER
    """Seconds without a heartbeat after which another task's lease is taken over."""
    progress: bool = False
    """Training progress bars (only where the task runs in the driver, at a terminal)."""

    @property
    def name(self) -> str:
        return ", ".join(c.id for c in self.cells)


@dataclass(frozen=True)
class CellResult:
    """A cell as its task left it: its greedy score, and whether this task did any of it."""

    id: str
    score: float
    unit: str
    """The score's unit (``%`` of successes, or ``R_goal``)."""
    worked: bool
    """False when another task had finished the cell already."""


@dataclass(frozen=True)
class UnitResult:
    cells: tuple[CellResult, ...]
    host: str
    pid: int
    seconds: float
    resumed: bool
    """Whether the training went on from a checkpoint."""
    lost: tuple[str, ...] = ()
    """Cells whose lease another task took over meanwhile (this host stalled for longer than
    the lease timeout): their work was done twice, with the same results."""


@dataclass(frozen=True)
class Failure:
    """A task that raised: its exception and the traceback where it was raised (on a worker,
    perhaps)."""

    error: BaseException
    traceback: str


def run_unit(task: UnitTask) -> UnitResult:
    """Train ``task``'s unit (resuming from its checkpoint when there is one) and evaluate its
    cells, skipping what is done already; every cell's lease is held meanwhile.

    Each cell's ``task.yaml`` counts the seconds of every sitting that worked on it: a task
    that raises records its own work first (``sittings.yaml``), and one that finds a lease
    abandoned by a killed task records the killed task's (to its last heartbeat). A pack's
    seconds are shared by its cells in proportion to their work."""
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # a worker has no display
    torch.set_num_threads(task.threads)
    keep_freed_memory()  # Dask's workers start with glibc's thresholds fixed low (allocator)
    study_dir = Path(task.study_dir)
    if not (study_dir / STUDY_RECORD).is_file():  # a worker that joined after the probe
        raise InputError(
            f"{socket.gethostname()} does not see the study directory {study_dir}: it must lie "
            "on a file system that the driver and every worker share"
        )
    dirs = [cell_dir(study_dir, c.id) for c in task.cells]
    host, pid = socket.gethostname(), os.getpid()
    with ExitStack() as held:
        # Leases in the order of the cells' ids, by every task alike: no two tasks can each
        # hold a lease the other waits for.
        leases = {}
        for run_dir in sorted(dirs):
            make_folder(run_dir)
            leases[run_dir] = held.enter_context(Lease(run_dir, stale_after=task.stale_after))
        started = time.perf_counter()  # the work, not the wait for a lease
        worked = [cell_state(d) != "done" for d in dirs]
        shares = _shares(task.cells, worked)
        for run_dir, share in zip(dirs, shares, strict=True):
            if share and leases[run_dir].abandoned is not None:
                before, seconds = leases[run_dir].abandoned
                add_sitting(run_dir, before.host, before.pid, seconds * share, "abandoned")
        phases = Phases()
        try:
            resumed = _work(study_dir, task, dirs, phases)
        except BaseException:
            seconds = time.perf_counter() - started
            for run_dir, share in zip(dirs, shares, strict=True):
                if share:
                    add_sitting(run_dir, host, pid, seconds * share, "failed", phases.share(share))
            raise
        lost = [lease.path.parent.name for lease in leases.values() if lease.lost]
    cells = tuple(
        CellResult(c.id, greedy_score(d), get_task(c.config.task).score_name, w)
        for c, d, w in zip(task.cells, dirs, worked, strict=True)
    )
    for run_dir in dirs:
        (run_dir / ERROR_RECORD).unlink(missing_ok=True)
    seconds = time.perf_counter() - started
    result = UnitResult(cells, host, pid, seconds, resumed, tuple(lost))
    for run_dir, share in zip(dirs, shares, strict=True):
        if share:
            write_task_record(run_dir, host, pid, seconds * share, resumed, phases.share(share))
    return result


class Phases:
    """A task's seconds in each phase of its work (``layout.PHASES``), each counted when the
    phase ends or breaks off."""

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(PHASES, 0.0)

    @contextmanager
    def timing(self, phase: str) -> Iterator[None]:
        started = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[phase] += time.perf_counter() - started

    def share(self, share: float) -> dict[str, float]:
        """A cell's part of them: ``share`` of each, as of the task's seconds in all
        (:func:`_shares`)."""
        return {phase: seconds * share for phase, seconds in self.seconds.items()}


def _shares(cells: tuple[Cell, ...], worked: list[bool]) -> list[float]:
    """Each cell's share of a task's seconds: in proportion to its work among the cells the
    task works on (0 for a cell done already)."""
    total = sum(cell_cost(c) for c, w in zip(cells, worked, strict=True) if w)
    return [cell_cost(c) / max(total, 1) if w else 0.0 for c, w in zip(cells, worked, strict=True)]


def _work(study_dir: Path, task: UnitTask, dirs: list[Path], phases: Phases) -> bool:
    """Train what is untrained of the unit and evaluate what is unevaluated, each timed into
    ``phases``; True when the training resumed from a checkpoint."""
    todo = [c for c, d in zip(task.cells, dirs, strict=True) if not trained(d)]
    resumed = False
    if todo:
        with phases.timing("training"):
            resumed = _train(study_dir, todo, task.progress)
    for run_dir in dirs:
        if not evaluated(run_dir):
            with phases.timing("tests"):
                _evaluate(run_dir, task.eval)
    return resumed


def _evaluate(run_dir: Path, spec: EvalConfig, seed: int = 0) -> None:
    """The study's tests of a trained cell, each setting's rows recorded as it is played
    (``PARTIAL_EVAL``): tests stopped mid-way go on from the last setting played."""
    make_folder(run_dir / EVAL)
    played = partial_eval(run_dir, spec, seed)

    def record(row: dict) -> None:
        played.append(row)
        save_partial_eval(run_dir, spec, seed, played)

    rows = evaluate_run(run_dir, spec, seed, progress=record, known=list(played))
    write_table(rows, run_dir / EVAL / EVAL_TABLE)
    (run_dir / EVAL / PARTIAL_EVAL).unlink(missing_ok=True)


def _train(study_dir: Path, cells: list[Cell], progress: bool) -> bool:
    """Train ``cells`` as one unit into their run directories; True when it resumed.

    The cells are those of the task still without a result: all of them, unless another task
    grouped the study otherwise and trained some of them meanwhile (then the rest train as a
    pack of their own, with the same results: packing changes no cell's numbers).
    """
    dirs = [cell_dir(study_dir, c.id) for c in cells]
    home = unit_dir(study_dir, cells)
    resume = (home / CHECKPOINT).is_file() and all((d / CONFIG).is_file() for d in dirs)
    for cell, run_dir in zip(cells, dirs, strict=True):
        if not (run_dir / CONFIG).is_file():  # the folder holds only the cell's grid values
            write_config(cell.config, run_dir)
    if len(cells) > 1:
        make_folder(home)
        record_pack(study_dir, home, [c.id for c in cells])
    members = [(c.config, d) for c, d in zip(cells, dirs, strict=True)]
    train_runs(members, home, resume=resume, progress=progress)
    return resume
