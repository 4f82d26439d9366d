"""Where and when a study's trainings would run: the workers (this process, a local Dask
cluster sharing this machine's cores, or a running scheduler's), list scheduling in the runner's
order, and the most memory that a schedule holds at once.

The scheduling functions are pure: they take the durations and peaks that
:mod:`~sosrl.studies.estimate.price` predicts.
"""

from __future__ import annotations

import heapq
import os
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class Workers:
    """Where a study's trainings would run: ``slots`` at once, each with ``slot_bytes`` of
    memory (None: this machine's, shared), ``local`` in this process (no cluster), and the
    machine's ``cores`` that the slots share (None: not this machine's, a remote cluster)."""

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
    free = [(0.0, w) for w in range(workers)]
    slots = []
    for duration in durations:
        if duration < 0:
            raise ValueError(f"durations must be >= 0, got {duration}")
        start, worker = heapq.heappop(free)
        slots.append(Slot(worker, start, start + duration))
        heapq.heappush(free, (start + duration, worker))
    return slots


def makespan(durations: Sequence[float], workers: int, largest_first: bool = True) -> float:
    """When the last job of :func:`schedule` ends: the jobs sorted largest first (the longest
    processing time rule), or in the order given with ``largest_first=False``."""
    order = sorted(durations, reverse=True) if largest_first else list(durations)
    return end_of(schedule(order, workers))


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
