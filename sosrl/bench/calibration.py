"""Short timings that predict long runs on this machine (what ``sosrl study --estimate``
rests on): a training of given cells stepped by the trainer's own instrumented loop
(:func:`~sosrl.bench.breakdown.breakdown_loop`), the same while other processes train beside
it, and a test batch played by :func:`~sosrl.rollouts.episode.play`.

Each returns what a prediction needs: seconds an env step outside and inside the update, the
build and warm-up (compiled: the compilation), how the timed episodes went; seconds a test
step, its env's build and reset, and one episode's box trace.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import torch

from sosrl.bench.breakdown import breakdown_loop
from sosrl.envs.registry import make_env
from sosrl.envs.step import Outcome
from sosrl.experiment import ExperimentConfig
from sosrl.modules.policy import q_net_for_env
from sosrl.rollouts.episode import play
from sosrl.trainers.learner import Learner, build_learner
from sosrl.trainers.loop import step_learner
from sosrl.trainers.pack import Pack

ENDINGS = {
    "success": Outcome.SUCCESS,
    "collision": Outcome.COLLISION,
    "time limit": Outcome.TIME_LIMIT,
}


@dataclass(frozen=True)
class TrainingTiming:
    """A training of a few hundred env steps, each followed by an update."""

    acting_s: float
    """Seconds an env step outside the update (collector, policy, env, replay write, log)."""
    update_s: float
    """Seconds an update (the draw of mini-batch indices and the gradient step)."""
    build_s: float
    warm_s: float
    """Seconds of the untimed warm-up steps (compiled: the compilation)."""
    lengths: tuple[float | None, ...]
    """Per cell: run-steps over episodes ended (None: none ended)."""
    endings: tuple[dict[str, float], ...]
    """Per cell: the share of its episodes that ended each way (:data:`ENDINGS`)."""

    @property
    def step_s(self) -> float:
        return self.acting_s + self.update_s


def time_training(
    cells: Sequence[ExperimentConfig], warm: int, steps: int, seconds: float, least: int = 30
) -> TrainingTiming:
    """Build the training of ``cells`` (a pack's), step it ``warm`` times untimed, then time
    up to ``steps`` env steps (stopping after ``seconds`` once ``least`` are timed)."""
    started = time.perf_counter()
    timed = breakdown_loop(Pack(tuple(cells)), warmup=0)
    built = time.perf_counter()
    loop, clock = timed.loop, timed.clock
    try:
        for _ in range(warm):
            loop.step()
        clock.reset()
        warmed = time.perf_counter()
        while clock.steps < steps:
            if clock.steps >= least and time.perf_counter() - warmed > seconds:
                break
            loop.step()
    finally:
        loop.close()
    update = (clock.totals["draw"] + clock.totals["update"]) / clock.steps
    acting = sum(clock.totals.values()) / clock.steps - update
    lengths, endings = _episodes(timed.learner)
    return TrainingTiming(acting, update, built - started, warmed - built, lengths, endings)


def _episodes(learner: Learner) -> tuple[tuple[float | None, ...], tuple[dict[str, float], ...]]:
    """Per cell of ``learner``: its mean episode length so far and how its episodes ended."""
    counts, steps = learner.log.count, learner.env_steps
    recorded = torch.arange(learner.log.budget) < counts[:, None]
    lengths, endings = [], []
    for sl in learner.pack.slices():
        ended = int(counts[sl].sum())
        codes = learner.log.outcomes[sl][recorded[sl]].long()
        lengths.append(steps * (sl.stop - sl.start) / ended if ended else None)
        share = {name: float((codes == c).sum()) / max(ended, 1) for name, c in ENDINGS.items()}
        endings.append(share if ended else {})
    return tuple(lengths), tuple(endings)


def beside(timing: Callable[[], Any], cells: Sequence[ExperimentConfig], others: int, threads: int):
    """``timing()`` while ``others`` processes (``threads`` torch threads each) train ``cells``
    beside it, as a local cluster's workers share this machine."""
    spawn = multiprocessing.get_context("spawn")
    ready, stop = spawn.Queue(), spawn.Event()
    args = (tuple(cells), threads, ready, stop)
    procs = [spawn.Process(target=_keep_training, args=args, daemon=True) for _ in range(others)]
    for p in procs:
        p.start()
    try:
        for _ in procs:
            ready.get(timeout=300)
        return timing()
    finally:
        stop.set()
        for p in procs:
            p.join(timeout=60)
            if p.is_alive():
                p.kill()


def _keep_training(cells, threads: int, ready, stop) -> None:
    """A process beside a timing: the training of ``cells`` stepped until ``stop`` (at most
    its episode budget's steps, as every episode lasts a step at least)."""
    torch.set_num_threads(threads)
    learner = build_learner(Pack(cells))
    step_learner(learner)
    ready.put(os.getpid())
    for _ in range(cells[0].train.episodes - 2):
        if stop.is_set():
            break
        step_learner(learner)
    learner.collector.shutdown()


@dataclass(frozen=True)
class TestTiming:
    """A test env of W worlds × n agents, played for a few steps."""

    __test__ = False  # not a pytest class

    step_s: float
    reset_s: float
    make_s: float
    """Seconds to build the env and the deployed networks."""
    poses: torch.Tensor
    """A box trace ``[T + 1, 3]`` of one of its episodes."""
    compacts: bool = True
    """Whether a test steps only the open worlds of such an env once half have ended
    (:func:`~sosrl.rollouts.episode.play`; not pymunk's, whose worlds cannot be copied)."""


def time_test_batch(
    task: str, env_cfg: Any, worlds: int, agents: int, hidden, noise: float, device: str,
    steps: int = 24, seconds: float = 1.5,
) -> TestTiming:  # fmt: skip
    """A test env of ``worlds`` worlds of ``agents`` agents with networks of ``hidden``
    widths (as many as a deployed team's), played for ``steps`` steps at least (stopping after
    ``seconds`` once one play is done), every world stepped to the end: the most a batch's
    step costs (a test's batch stops stepping its finished worlds)."""
    started = time.perf_counter()
    env = make_env(task, worlds, agents, env_cfg, device=device, seed=0)
    net = q_net_for_env(env, hidden)
    made = time.perf_counter()
    env.reset()
    reset_s = time.perf_counter() - made
    gen = torch.Generator().manual_seed(0)
    played, plays, spent, poses = 0, 0, 0.0, torch.zeros(1, 3)
    while played < steps and (plays == 0 or spent < seconds):
        t = time.perf_counter()
        result = play(env, net, steps, noise, gen, compact=False)
        spent, plays = spent + time.perf_counter() - t, plays + 1
        length = int(result.length.max())
        played, poses = played + length, result.poses[0, : length + 1]
    step_s = max(spent - plays * reset_s, 0.0) / max(played, 1)
    compacts = getattr(env, "selectable", False)
    return TestTiming(step_s, reset_s, made - started, poses, compacts)
