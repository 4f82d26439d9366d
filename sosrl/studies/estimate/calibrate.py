"""The calibrations that an estimate's figures rest on, each made once on this machine.

* **A training**: the pack's learner built (:func:`~sosrl.trainers.learner.build_learner`,
  eager, with :func:`calibration_config`) and stepped with :func:`~sosrl.trainers.loop.step_learner`
  until its memories hold a mini-batch and a few updates of warm-up, then timed for
  :data:`CALIBRATION_STEPS` env steps (at most :data:`CALIBRATION_SECONDS`), every one with an
  update, each phase timed by :class:`~sosrl.bench.breakdown.PhaseClock`: the acting part and
  the update apart; also how its episodes ended and how far its RSS grew.
* **A test batch**: an env of the batch's worlds and agents with as many networks as a deployed
  team's, played by :func:`~sosrl.rollouts.episode.play` for :data:`TEST_STEPS` steps.
* **A trajectory picture**: a box trace of a test calibration drawn.

:class:`Calibrator` keeps each by what decides its cost, so that packs and batches alike are
calibrated once.
"""

from __future__ import annotations

import ctypes
import dataclasses
import gc
import os
import resource
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from sosrl.bench.breakdown import PhaseClock
from sosrl.envs.registry import get_task, make_env
from sosrl.envs.step import Outcome
from sosrl.experiment import ExperimentConfig
from sosrl.modules.policy import q_net_for_env
from sosrl.rollouts.episode import play
from sosrl.trainers.learner import build_learner
from sosrl.trainers.loop import step_learner
from sosrl.trainers.memory import REPLAY_COPIES, memory_parts
from sosrl.trainers.pack import Pack

CALIBRATION_STEPS = 300
"""Env steps timed per training calibration, each with an update (after the memories hold a
mini-batch and a few updates of warm-up)."""
CALIBRATION_SECONDS = 8.0
"""A training calibration stops timing after this long (with at least :data:`MIN_STEPS`)."""
MIN_STEPS = 30
"""Env steps timed per training calibration, at least."""
WARM_UPDATES = 5
"""Env steps with an update stepped, untimed, before the timing starts."""
TEST_STEPS = 24
"""Play steps timed per test calibration, at least (several plays where episodes end early)."""
TEST_SECONDS = 1.5
"""A test calibration stops after this long (with at least one play)."""


@dataclass(frozen=True)
class TrainingCalibration:
    """A pack's learner, timed for a few hundred env steps (eager)."""

    acting_s: float
    """Seconds per env step outside the update: collector, policy, env, replay write, episode
    log, target copy."""
    update_s: float
    """Seconds per update: the draw of mini-batch indices and the gradient step."""
    build_s: float
    """Seconds to build the learner."""
    growth_bytes: int
    """RSS growth beyond :func:`~sosrl.trainers.memory.memory_parts` of the calibration's own
    learner (at least 0)."""
    lengths: tuple[float | None, ...]
    """Per cell: the mean episode length seen (run-steps over episodes ended; None: none
    ended)."""
    endings: tuple[dict[str, float], ...]
    """Per cell: the share of its calibration episodes that ended in each way (``success``,
    ``collision``, ``time limit``; empty: none ended)."""
    steps: int
    """Env steps taken (warm-up included)."""
    timed: int
    """Env steps timed."""
    seconds: float
    """Wall time of the calibration."""


@dataclass(frozen=True)
class TestCalibration:
    """A test env of W worlds × n agents, played for a few steps."""

    step_s: float
    reset_s: float
    make_s: float
    """Seconds to build the env and the deployed networks."""
    growth_bytes: int
    poses: torch.Tensor
    """A box trace ``[T + 1, 3]`` of one of its episodes (to time a trajectory picture)."""


class Calibrator:
    """Calibrations of trainings, test batches and trajectory pictures, each made once (a
    cache by what decides its cost)."""

    def __init__(
        self,
        steps: int = CALIBRATION_STEPS,
        seconds: float = CALIBRATION_SECONDS,
        note: Callable[[str], None] | None = None,
    ):
        self.steps, self.seconds = steps, seconds
        self.note = note
        self.trainings: dict[Any, TrainingCalibration] = {}
        self.tests: dict[Any, TestCalibration] = {}
        self.pictures: dict[Any, float] = {}
        self.hits = 0
        self.spent = 0.0
        """Wall seconds of all calibrations so far."""

    def training(self, configs: Sequence[ExperimentConfig]) -> tuple[TrainingCalibration, bool]:
        """The calibration of the training of ``configs`` (a cell, or a pack's cells), and
        whether it came from the cache."""
        key = tuple(calibration_config(c, 0) for c in configs)
        if key in self.trainings:
            self.hits += 1
            return self.trainings[key], True
        if self.note is not None:
            runs = sum(c.train.runs for c in configs)
            self.note(f"calibrating a training of {runs} runs of {configs[0].n_agents} agents")
        started = time.perf_counter()
        cal = self._train(configs)
        self.spent += time.perf_counter() - started
        self.trainings[key] = cal
        return cal, False

    def _train(self, configs: Sequence[ExperimentConfig]) -> TrainingCalibration:
        batch = configs[0].train.batch_size
        episodes = batch + WARM_UPDATES + self.steps + 1
        cells = tuple(calibration_config(c, episodes) for c in configs)
        _settle()
        before = rss_bytes()
        started = time.perf_counter()
        learner = build_learner(Pack(cells))
        built = time.perf_counter()
        try:
            while learner.buffer.filled < batch + WARM_UPDATES:
                step_learner(learner)
            clock = PhaseClock(cells[0].train.device)
            clock.reset()
            timed_from = time.perf_counter()
            while clock.steps < self.steps:
                if clock.steps >= MIN_STEPS and time.perf_counter() - timed_from > self.seconds:
                    break
                clock.start()
                step_learner(learner, clock)
            grown = rss_bytes() - before
            counts, steps = learner.log.count, learner.env_steps
            lengths, endings = [], []
            recorded = torch.arange(learner.log.budget) < counts[:, None]
            for sl, cfg in zip(learner.pack.slices(), cells, strict=True):
                ended = int(counts[sl].sum())
                lengths.append(steps * cfg.train.runs / ended if ended else None)
                codes = learner.log.outcomes[sl][recorded[sl]].long()
                endings.append(
                    {name: float((codes == code).sum()) / ended for name, code in _ENDINGS.items()}
                    if ended
                    else {}
                )
        finally:
            learner.collector.shutdown()
        del learner
        totals, n = clock.totals, max(clock.steps, 1)
        update = totals["draw"] + totals["update"]
        return TrainingCalibration(
            acting_s=(sum(totals.values()) - update) / n,
            update_s=update / n,
            build_s=built - started,
            growth_bytes=max(0, grown - sum(_own_bytes(cfg) for cfg in cells)),
            lengths=tuple(lengths),
            endings=tuple(endings),
            steps=steps,
            timed=clock.steps,
            seconds=time.perf_counter() - started,
        )

    def test(
        self,
        task: str,
        env_cfg: Any,
        worlds: int,
        agents: int,
        hidden: Sequence[int],
        noise: float,
        device: str,
    ) -> TestCalibration:
        """The calibration of a test batch: ``worlds`` worlds of ``agents`` agents of networks
        of ``hidden`` widths, acting with noise or without."""
        defaults = type(env_cfg)()
        per_world = {f: getattr(defaults, f) for f in type(env_cfg).PER_WORLD}
        shape = dataclasses.replace(env_cfg, **per_world)  # the time limit and rewards aside
        key = (task, shape, worlds, agents, tuple(hidden), noise > 0, device)
        if key in self.tests:
            self.hits += 1
            return self.tests[key]
        calibrating = time.perf_counter()
        _settle()
        before = rss_bytes()
        started = time.perf_counter()
        env = make_env(task, worlds, agents, env_cfg, device=device, seed=0)
        net = q_net_for_env(env, hidden)  # as many networks as a deployed team's
        made = time.perf_counter()
        env.reset()
        reset_s = time.perf_counter() - made
        gen = torch.Generator().manual_seed(0)
        steps, plays, spent = 0, 0, 0.0
        poses = torch.zeros(1, 3)
        while steps < TEST_STEPS and (plays == 0 or spent < TEST_SECONDS):
            t = time.perf_counter()
            # Every world stepped to the end: the price of a step of the whole batch, which a
            # test's batch pays at most (it stops stepping its finished worlds).
            result = play(env, net, TEST_STEPS, noise, gen, compact=False)
            spent += time.perf_counter() - t
            plays += 1
            played = int(result.length.max())
            steps += played
            poses = result.poses[0, : played + 1]
        growth = max(0, rss_bytes() - before)
        del env, net
        self.tests[key] = TestCalibration(
            step_s=max(spent - plays * reset_s, 0.0) / max(steps, 1),
            reset_s=reset_s,
            make_s=made - started,
            growth_bytes=growth,
            poses=poses,
        )
        self.spent += time.perf_counter() - calibrating
        return self.tests[key]

    def picture(self, cfg: ExperimentConfig, poses: torch.Tensor) -> float:
        """Seconds to draw a cell's trajectory picture (its second drawing: the first pays for
        pygame's start)."""
        key = (cfg.task, cfg.env)
        if key not in self.pictures:
            os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
            started = time.perf_counter()
            draw = get_task(cfg.task).render_trace
            draw(cfg.env, poses, caption="estimate")
            t = time.perf_counter()
            draw(cfg.env, poses, caption="estimate")
            self.pictures[key] = time.perf_counter() - t
            self.spent += time.perf_counter() - started
        return self.pictures[key]


_CALIBRATION_TRAIN = {
    "compile": False,
    "env_steps": 0,
    "learning_starts": 0,
    "learn_every": 1,
    "greedy_max_steps": 0,
    "log_every": 500,
    "log_per_run": True,
    "checkpoint_every": 10_000,
    "eval_every": 0,
    "eval_team_sizes": (),
    "eval_video": False,
    "out_dir": "",
    "name": "",
}
"""What a calibration sets in every cell's ``train`` (and ``train.episodes``: the steps it
takes and one more, so that no run ends its budget): eager, every env step an update once the
memories hold a mini-batch, no hooks. Cells that differ only there, and in ``seed``, calibrate
alike."""


def calibration_config(cfg: ExperimentConfig, episodes: int) -> ExperimentConfig:
    """The config a training calibration builds for the cell ``cfg``."""
    names = {f.name for f in dataclasses.fields(cfg.train)}
    values = {k: v for k, v in {"episodes": episodes, **_CALIBRATION_TRAIN}.items() if k in names}
    return dataclasses.replace(cfg, seed=0, train=dataclasses.replace(cfg.train, **values))


_ENDINGS = {
    "success": Outcome.SUCCESS,
    "collision": Outcome.COLLISION,
    "time limit": Outcome.TIME_LIMIT,
}
"""How an episode ends, by its outcome code."""


def _own_bytes(cfg: ExperimentConfig) -> int:
    """What :func:`~sosrl.trainers.memory.memory_parts` counts of a calibration's learner of
    ``cfg``: its replay memories once (no checkpoint is written), networks and episode log."""
    parts = memory_parts(cfg)
    one_copy = parts["train.buffer_size"] // REPLAY_COPIES
    return (one_copy + parts["train.hidden"] + parts["train.episodes"]) * cfg.train.runs


def rss_bytes() -> int:
    """This process's resident memory now (``/proc/self/statm``; its peak where that is not
    readable)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def _settle() -> None:
    """Free what earlier calibrations left, and hand it back to the system where glibc allows,
    so that the next RSS growth is the next calibration's own."""
    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass
