"""sosrl.allocator: a step's freed blocks serve the next step, even in a process started as
Dask starts its workers (``MALLOC_TRIM_THRESHOLD_`` set, glibc's thresholds fixed low)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from sosrl import allocator

# A child that allocates, writes and frees a 4 MiB tensor, as a step's transients are: 20 times
# to settle the heap, then 100 times counting its page faults; with "keep" it calls
# keep_freed_memory() first.
CHILD = """
import json, resource, sys, torch
from sosrl.allocator import keep_freed_memory
kept = keep_freed_memory() if sys.argv[1] == "keep" else None
def step():
    block = torch.empty(1024 * 1024)
    block.fill_(1.0)
for _ in range(20):
    step()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(100):
    step()
faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before
print(json.dumps({"kept": kept, "faults": faults}))
"""

glibc = pytest.mark.skipif(allocator._libc() is None, reason="glibc's mallopt only")


def _faults(mode: str) -> dict:
    env = {**os.environ, "MALLOC_TRIM_THRESHOLD_": "65536"}  # as Dask's nanny sets it
    out = subprocess.run(
        [sys.executable, "-c", CHILD, mode], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


@glibc
@pytest.mark.slow  # two fresh interpreters, each faulting in a large block many times
def test_keep_freed_memory_stops_a_repeated_blocks_page_faults_under_dasks_environment():
    left, kept = _faults("leave"), _faults("keep")
    # Left alone each 4 MiB block is mapped afresh: its 1,024 pages fault on every write.
    assert left["faults"] > 100 * 1024 * 0.9
    assert kept["kept"] is True
    assert kept["faults"] < left["faults"] / 20  # the heap's block is reused: no new pages


def test_keep_freed_memory_changes_nothing_without_glibc(monkeypatch):
    monkeypatch.setattr(allocator.sys, "platform", "darwin")
    allocator._libc.cache_clear()
    try:
        assert allocator._libc() is None
        assert allocator.keep_freed_memory() is False
    finally:
        allocator._libc.cache_clear()
