"""The C allocator told to keep the memory a step frees for the next step (glibc's ``mallopt``).

A training or a test allocates and frees the same tensors every step. glibc's ``malloc`` serves
a block over its *mmap threshold* with a fresh mapping and unmaps it when the block is freed,
so each page of the next step's block faults again when it is first written; it also hands a
heap's free top above its *trim threshold* back to the kernel. Left alone glibc raises the mmap
threshold to the largest block freed so far (at most 32 MiB), and a process soon maps nothing
per step.

Dask's nanny starts every worker with ``MALLOC_TRIM_THRESHOLD_=65536``
(``distributed.nanny.pre-spawn-environ``), and setting any of these fixes both thresholds for
the process's life: the mmap threshold stays at its 128 KiB floor, and every tensor over 128 KiB
is mapped afresh each step. On this project's 2-core machine a study's test of 40 network sets
(20,000 worlds of 2 agents, p = 0.5, in a worker thread as Dask runs tasks) took 34.9 s so,
13.2 s of it in the kernel and 4.8 M page faults, against 11.6 s (0.2 s, 60 k faults) with the
thresholds below; a training's step of 100 runs of 5 agents faulted 270 times and took 1.1×
as long (docs/performance.md, "Page faults in Dask workers").

:func:`keep_freed_memory` fixes the mmap threshold at glibc's own ceiling and the trim threshold
well above a step's transients, in the calling process: each study task calls it on its worker,
the command line in its own process. It changes where blocks come from, never what is computed:
torch aligns every CPU tensor to 64 bytes wherever its memory lies.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import sys

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
"""``mallopt`` parameters (glibc's ``malloc.h``)."""

MMAP_THRESHOLD = 32 * 1024 * 1024
"""Blocks up to this come from the heap, reused once freed: glibc's ceiling for the threshold
(``DEFAULT_MMAP_THRESHOLD_MAX`` on 64-bit), the largest ``mallopt`` accepts."""
TRIM_THRESHOLD = 256 * 1024 * 1024
"""Free memory at a heap's top kept up to this before it is handed back to the kernel: well
above what a step of a test batch frees (a 50,000-world batch faulted 1.7× as often at 64 MiB
as at 2 GiB, 0.5 s of its 30 s)."""


@functools.cache
def _libc() -> ctypes.CDLL | None:
    """glibc, or None where the C library is another (macOS, musl) or lacks ``mallopt``."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        libc.gnu_get_libc_version  # noqa: B018 -- glibc's own symbol: musl has mallopt too
        return libc if hasattr(libc, "mallopt") else None
    except (OSError, AttributeError):
        return None


def keep_freed_memory() -> bool:
    """Fix this process's mmap and trim thresholds (:data:`MMAP_THRESHOLD`,
    :data:`TRIM_THRESHOLD`) so that a step's freed blocks serve the next step; True when glibc
    took both, False where there is no glibc (nothing changes there)."""
    libc = _libc()
    if libc is None:
        return False
    mmap = libc.mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD)
    trim = libc.mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD)
    return bool(mmap and trim)
