"""A study's cells trained packed against the same cells trained one after another.

The row ``sosrl bench`` reports for packing (:mod:`sosrl.trainers.pack`): five box-pushing
cells that differ only in W_f (SPEC §4's sensitivity study: 0, 0.1, 1, 10, 100), R runs each,
trained as one training of 5·R runs, or as five trainings of R runs stepped in turn. Both do
the same run-steps per step, and the two are timed in turns (:func:`time_side_by_side`), so
``packed_speedup`` — the one-by-one time over the packed time — is free of the machine's drift.
"""

from __future__ import annotations

from collections.abc import Sequence

from sosrl.bench.training import Loop, TrainBenchResult, bench_config, row, time_side_by_side
from sosrl.trainers.learner import build_learner
from sosrl.trainers.loop import step_learner
from sosrl.trainers.pack import Pack

W_F = (0.0, 0.1, 1.0, 10.0, 100.0)
"""The W_f cells of the study row."""


def _cells(runs: int, agents: int, device: str, compile: bool, w_f: Sequence[float]):
    return [
        bench_config("box_pushing", runs, agents, device, compile, [f"env.w_f={w}"]) for w in w_f
    ]


def packed_loop(
    runs: int, agents: int = 5, device: str = "cpu", compile: bool = False, w_f=W_F
) -> Loop:
    """The cells as one training: one iteration steps all ``len(w_f)·R`` runs."""
    cells = _cells(runs, agents, device, compile, w_f)
    learner = build_learner(Pack(tuple(cells)))

    def step() -> None:
        step_learner(learner)

    name = "study_packed_compiled" if compile else "study_packed"
    return Loop(name, learner.pack.runs, step, warmup=100, close=learner.collector.shutdown)


def one_by_one_loop(
    runs: int, agents: int = 5, device: str = "cpu", compile: bool = False, w_f=W_F
) -> Loop:
    """The cells as trainings of their own, stepped in turn: one step of each per step."""
    cells = _cells(runs, agents, device, compile, w_f)
    learners = [build_learner(cfg) for cfg in cells]

    def step() -> None:
        for learner in learners:
            step_learner(learner)

    def close() -> None:
        for learner in learners:
            learner.collector.shutdown()

    name = "study_one_by_one_compiled" if compile else "study_one_by_one"
    return Loop(name, runs * len(cells), step, warmup=100, close=close)


def bench_packing(
    runs: int = 100,
    agents: int = 5,
    device: str = "cpu",
    min_time: float = 2.0,
    compile: bool = False,
) -> tuple[dict[str, TrainBenchResult], float]:
    """The packed and one-by-one rows, timed in turns, and ``packed_speedup``: run-steps/s
    packed over run-steps/s one by one."""
    loops = [
        packed_loop(runs, agents, device, compile),
        one_by_one_loop(runs, agents, device, compile),
    ]
    try:
        seconds = time_side_by_side(loops, min_time, device)
    finally:
        for loop in loops:
            loop.close()
    rows = {
        loop.name: row(loop.name, loop.runs, agents, device, seconds[loop.name]) for loop in loops
    }
    packed, one_by_one = (seconds[loop.name] for loop in loops)
    return rows, one_by_one / packed
