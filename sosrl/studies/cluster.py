"""Studies on a Dask cluster: each training a task on a worker, results as they come.

``sosrl study STUDY --cluster local[:K]`` starts a :class:`distributed.LocalCluster` of ``K``
single-threaded worker processes bound to 127.0.0.1 (no dashboard unless asked for);
``--cluster tcp://HOST:PORT`` submits to a running scheduler (``dask scheduler`` and
``dask worker``, or ``dask-jobqueue`` on SLURM/PBS: ``docs/cluster.md``). The study directory
must lie on a file system that every worker sees: :meth:`DaskBackend.probe` checks it before
any training.

Faults are the scheduler's and the leases' business: a worker that dies (killed, out of
memory, a preempted node) has its task rescheduled on another worker, where the cell's lease is
found stale and the training resumes from the cell's last checkpoint
(:func:`~sosrl.studies.task.run_unit`); after ``distributed.scheduler.allowed-failures`` deaths
(3 by default) the task fails and the study reports it with the others that failed.

Dask is an optional extra (``pip install -e ".[cluster]"``), imported only here and only when
a cluster is asked for.

:class:`Workers` describes the workers a study would have (``sosrl study --estimate`` plans
for them without starting any), and :func:`schedule` hands trainings to them as the scheduler
does, by priority, each to the first free worker.
"""

from __future__ import annotations

import hashlib
import heapq
import os
import socket
import traceback
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import CancelledError
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sosrl.config import ConfigError
from sosrl.errors import InputError
from sosrl.files import write_text
from sosrl.studies.task import Failure, UnitTask, run_unit

PROBE = ".probe-"
"""The start of a file's name that a driver writes into the study directory for the workers to
read back (its token follows, so that two drivers do not meet)."""


@dataclass(frozen=True)
class Workers:
    """Where a study's trainings run: ``slots`` at once, each with ``slot_bytes`` of memory
    (None: this machine's, shared), ``local`` in this process (no cluster), and the machine's
    ``cores`` that the slots share (None: not this machine's, a remote cluster)."""

    slots: int = 1
    slot_bytes: int | None = None
    local: bool = True
    cores: int | None = None
    label: str = "locally, one training after another"

    @property
    def remote(self) -> bool:
        """Whether these are a running scheduler's workers (``tcp://``), not this machine's."""
        return not self.local and self.cores is None


def local_cluster(workers: int, threads: int = 1) -> Workers:
    """The workers of ``--cluster local:K`` on this machine: K slots, each with the memory
    limit Dask's ``LocalCluster`` gives a worker (the machine's memory limit / K)."""
    try:
        from distributed.system import MEMORY_LIMIT
    except ImportError:  # Dask's own figure is the physical memory, or a cgroup's limit
        MEMORY_LIMIT = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    cores = os.cpu_count() or 1
    label = f"on {workers} local Dask workers ({threads} thread(s) each, {cores} cores)"
    return Workers(workers, int(MEMORY_LIMIT * min(1, 1 / workers)), False, cores, label)


@dataclass(frozen=True)
class Slot:
    """Where and when one job of a schedule runs."""

    worker: int
    start: float
    end: float


def schedule(durations: Sequence[float], workers: int) -> list[Slot]:
    """List scheduling in the order given: each job goes to the worker that is free first (the
    lowest-numbered among ties), as a Dask scheduler hands out a study's tasks by priority (the
    runner's order, largest first). One :class:`Slot` per job, in the order of ``durations``."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    free, slots = [(0.0, w) for w in range(workers)], []
    for duration in durations:
        if duration < 0:
            raise ValueError(f"durations must be >= 0, got {duration}")
        start, worker = heapq.heappop(free)
        slots.append(Slot(worker, start, start + duration))
        heapq.heappush(free, (start + duration, worker))
    return slots


def end_of(slots: Sequence[Slot]) -> float:
    """When the last job of a schedule ends (0 for none)."""
    return max((slot.end for slot in slots), default=0.0)


def peak_at_once(slots: Sequence[Slot], peaks: Sequence[int], idle: int, workers: int) -> int:
    """The most memory held at once: at every job's start, the peaks of the jobs running then
    and ``idle`` bytes for each other worker (a worker process's base)."""
    best = idle * workers
    for slot in slots:
        running = [
            p
            for s, p in zip(slots, peaks, strict=True)
            if s.start <= slot.start < s.end or s is slot
        ]
        best = max(best, sum(running) + idle * max(0, workers - len(running)))
    return best


def parse_cluster(value: str) -> tuple[str, Any]:
    """``--cluster``'s value as ``("local", K or None)`` or ``("tcp", address)``."""
    if value == "local" or value.startswith("local:"):
        count = value.partition(":")[2]
        if not count:
            return "local", None
        if not count.isdigit() or int(count) < 1:
            raise ConfigError("--cluster", value, "local:K needs a number of workers K >= 1")
        return "local", int(count)
    if value.startswith("tcp://") and value.removeprefix("tcp://").rpartition(":")[2].isdigit():
        return "tcp", value
    raise ConfigError("--cluster", value, "expected local, local:K or tcp://HOST:PORT")


def _distributed():
    try:
        import distributed
    except ImportError:
        raise InputError(
            "--cluster needs Dask distributed, an optional extra: "
            'pip install "sosrl[cluster]" (or pip install -e ".[cluster]" in a clone)'
        ) from None
    return distributed


@contextmanager
def connect(value: str, *, threads: int = 1, dashboard: bool = False) -> Iterator[Any]:
    """A Dask client for ``--cluster value``, closed (with a local cluster) on exit.

    ``local`` starts ``K`` workers (default: the machine's cores // ``threads``), one thread
    each, on 127.0.0.1, with a dashboard on 127.0.0.1:8787 only if ``dashboard``.
    """
    kind, where = parse_cluster(value)
    distributed = _distributed()
    import dask  # installed with distributed

    if kind == "tcp":
        try:
            client = distributed.Client(where, timeout="30s")
        except OSError as err:
            raise ConfigError(
                "--cluster", value, f"no Dask scheduler answers there ({err})"
            ) from None
        with client:
            yield client
        return
    workers = where or max(1, (os.cpu_count() or 1) // threads)
    # Dask samples every worker thread's stack for the dashboard's profile, 100 times a
    # second; without a dashboard that only slows the trainings (several percent measured).
    profile = {"distributed.worker.profile.enabled": dashboard}
    with (
        dask.config.set(profile),
        distributed.LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            # The scheduler serves HTTP (its health routes) even without a dashboard, on
            # every interface at port 8787 unless told otherwise: keep it on loopback, on a
            # free port, so that a second study (or a test) never collides with the first.
            dashboard_address="127.0.0.1:8787" if dashboard else "127.0.0.1:0",
            scheduler_kwargs={"dashboard": dashboard},
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        yield client


class DaskBackend:
    """Runs a study's tasks on a Dask cluster's workers, largest first, and yields each as
    it finishes (see the module docstring)."""

    in_process = False
    """The tasks run on the workers: each checks its own memory and packages."""

    def __init__(self, client: Any, wait_for_workers: float = 60.0, min_workers: int = 1):
        """``min_workers``: how many workers to wait for (at most ``wait_for_workers``
        seconds) before the study is planned: the packs are sized for the workers there are
        then (a jobqueue cluster's jobs may still be queued)."""
        self.client = client
        try:
            client.wait_for_workers(min_workers, timeout=wait_for_workers)
        except TimeoutError:
            raise InputError(
                f"--cluster: fewer than {min_workers} workers joined the scheduler at "
                f"{client.scheduler.address} within {wait_for_workers:.0f} s"
            ) from None
        workers = list(client.scheduler_info(n_workers=-1)["workers"].values())
        self.slots = sum(int(w["nthreads"]) for w in workers)
        """Tasks at once: the workers' threads (one training each)."""
        limits = [int(w.get("memory_limit") or 0) // int(w["nthreads"]) for w in workers]
        self.slot_bytes = min(limits) if all(limits) else None
        """A thread's share of the smallest worker memory limit (None: some have none)."""

    def probe(self, study_dir: Path) -> None:
        """Check that every worker sees ``study_dir`` (the same folder: a token the driver
        writes must read back); an :class:`InputError` naming the path and the hosts if not."""
        token = uuid.uuid4().hex
        probe = study_dir / f"{PROBE}{token}"
        write_text(probe, token)
        try:
            seen = self.client.run(sees_study, str(study_dir), token)
        finally:
            probe.unlink(missing_ok=True)
        blind = sorted({host for host, ok in seen.values() if not ok})
        if blind:
            raise InputError(
                f"--cluster: the workers on {', '.join(blind)} do not see the study directory "
                f"{study_dir}; put --out on a file system that the driver and every worker "
                "share (the same path on each)"
            )

    def run(
        self, tasks: Sequence[UnitTask], started: Callable[[UnitTask], None]
    ) -> Iterator[tuple[UnitTask, Any]]:
        distributed = _distributed()
        futures = {}
        for rank, task in enumerate(tasks):  # planned largest first: first served
            future = self.client.submit(
                run_unit, task, key=task_key(task), pure=False, priority=len(tasks) - rank
            )
            futures[future] = task
        for future in distributed.as_completed(futures):
            task = futures.pop(future)
            if future.status == "cancelled":  # the scheduler was lost or restarted
                error = CancelledError(f"task {future.key} was cancelled by the cluster")
                yield task, Failure(error, str(error))
                continue
            error = future.exception()
            if error is None:
                yield task, future.result()
            else:
                where = "".join(traceback.format_exception(type(error), error, future.traceback()))
                yield task, Failure(error, where)
            future.release()


def task_key(task: UnitTask) -> str:
    """The Dask key of a task: its study directory and cells (a client queues a cell once)."""
    ids = "\n".join([task.study_dir, *(c.id for c in task.cells)])
    return f"sosrl-train-{hashlib.sha1(ids.encode('utf-8')).hexdigest()[:16]}"


def sees_study(study_dir: str, token: str) -> tuple[str, bool]:
    """On a worker: its host, and whether it sees the driver's study directory (its record
    and the probe file with the driver's token)."""
    folder = Path(study_dir)
    try:
        ok = (folder / f"{PROBE}{token}").read_text() == token
    except OSError:
        ok = False
    return socket.gethostname(), ok
