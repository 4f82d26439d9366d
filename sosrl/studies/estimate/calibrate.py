"""The calibrations an estimate rests on (timed by :mod:`sosrl.bench.calibration`), each made
once and kept by what decides its cost, two factors measured rather than assumed (compiled
over eager, and a training beside others over one alone), and the episode lengths a smaller
scale's networks give the tests (:mod:`~sosrl.studies.estimate.lengths`)."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sosrl.bench.calibration import (
    TestTiming,
    TrainingTiming,
    beside,
    time_test_batch,
    time_training,
)
from sosrl.experiment import ExperimentConfig
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.rollouts.transfer import TransferBatch
from sosrl.studies.estimate.lengths import sample_lengths, sample_of

WARM_UPDATES = 5
"""Env steps with an update stepped, untimed, before a training's timing starts."""


@dataclass(frozen=True)
class Compiled:
    """Eager over compiled: acting's and the update's seconds, and the compile's seconds."""

    acting: float
    update: float
    compile_s: float


class Calibrator:
    """Every calibration of an estimate, each made once: trainings of ``steps`` timed env
    steps (at most ``seconds``); ``side_by_side`` given fixes that factor, else it is
    measured."""

    def __init__(
        self,
        steps: int = 300,
        seconds: float = 8.0,
        note: Callable[[str], None] | None = None,
        side_by_side: float | None = None,
    ):
        self.steps, self.seconds, self.side = steps, seconds, side_by_side
        self.note: Callable[[str], None] = note or (lambda text: None)
        self.trainings: dict[Any, TrainingTiming] = {}
        self.tests: dict[Any, TestTiming] = {}
        self.samples: dict[Any, np.ndarray] = {}
        """Episode lengths of a smaller scale's networks, a setting's sample each."""
        self.compiled: dict[str, Compiled] = {}
        self.side_alone: tuple[float, float] | None = None
        """Seconds an env step alone, just before and just after the timing beside others
        (None: not measured)."""
        self.spent = 0.0

    def _once(self, store: dict, key: Any, make: Callable[[], Any]) -> Any:
        """``store[key]``, made by ``make()`` (its seconds counted) unless made already."""
        if key not in store:
            started = time.perf_counter()
            store[key] = make()
            self.spent += time.perf_counter() - started
        return store[key]

    def training(self, configs: Sequence[ExperimentConfig]) -> tuple[TrainingTiming, bool]:
        """The eager calibration of a training of ``configs`` (a pack's cells), and whether it
        came from the cache."""
        key = tuple(calibration_config(c, 0) for c in configs)
        cached = key in self.trainings
        if not cached:
            runs = sum(c.train.runs for c in configs)
            self.note(f"calibrating a training of {runs} runs of {configs[0].n_agents} agents")
        return self._once(self.trainings, key, lambda: self._train(configs)), cached

    def speedup(self, configs: Sequence[ExperimentConfig]) -> Compiled:
        """Compiled over eager for ``configs``' task, measured once, on the first training of
        that task asked for: the compiled timing against the mean of the eager calibration
        before it and an eager timing made again just after it, as the machine's speed drifts
        over the compile's tens of seconds (see :meth:`side_by_side`)."""
        eager = self.training(configs)[0]  # its own seconds counted once, by training()

        def measure() -> Compiled:
            self.note(f"calibrating a compiled training ({configs[0].task}): tens of seconds")
            fast = self._train(configs, compile=True)
            again = self._train(configs)
            compile_s = fast.build_s + fast.warm_s - eager.build_s - eager.warm_s
            acting = (eager.acting_s + again.acting_s) / 2 / fast.acting_s
            update = (eager.update_s + again.update_s) / 2 / fast.update_s
            return Compiled(acting, update, max(0.0, compile_s))

        return self._once(self.compiled, configs[0].task, measure)

    def side_by_side(self, configs: Sequence[ExperimentConfig], workers: int, threads: int):
        """How much slower a training of ``configs`` steps while ``workers − 1`` processes of
        ``threads`` threads train it beside it on its own schedule (a local cluster), its env
        step weighed as that schedule mixes acting and updates; measured once, at least 1.

        The timing beside the others is bracketed by two timings alone, just before and just
        after, and set against their mean: this machine's speed drifts by tens of percent
        over minutes, so a timing alone from earlier in the estimate would put that drift into
        the factor (1.00× and 1.38× on one study, docs/studies.md, "Wall time")."""
        if self.side is None and workers > 1:
            self.note(f"timing a training beside {workers - 1} other(s)")
            every = configs[0].train.learn_every
            cells = [calibration_config(c, 10 * (self.steps + 100), every=every) for c in configs]
            started = time.perf_counter()
            before = self._train(configs)
            loaded = beside(lambda: self._train(configs), cells, workers - 1, threads)
            after = self._train(configs)
            self.spent += time.perf_counter() - started
            loaded_s, *alone = (t.acting_s + t.update_s / every for t in (loaded, before, after))
            self.side_alone = (alone[0], alone[1])
            self.side = max(1.0, loaded_s / (sum(alone) / 2))
        return self.side or 1.0

    def test(self, task: str, env_cfg: Any, worlds: int, agents: int, hidden, noise: float, device):
        """The calibration of a test batch (:func:`~sosrl.bench.calibration.time_test_batch`);
        batches alike but for the time limit and the rewards share one."""
        per_world = {f: getattr(type(env_cfg)(), f) for f in type(env_cfg).PER_WORLD}
        key = (task, dataclasses.replace(env_cfg, **per_world), worlds, agents, tuple(hidden))
        args = (task, env_cfg, worlds, agents, hidden, noise, device)
        return self._once(self.tests, (*key, noise > 0, device), lambda: time_test_batch(*args))

    def lengths(
        self, task: str, networks: BatchedDuelingQNet, source: Path, batch: TransferBatch
    ) -> np.ndarray:
        """The episode lengths of ``networks`` (those of the trained cell ``source``) playing
        the sample of ``batch``'s setting (:func:`~sosrl.studies.estimate.lengths.sample_lengths`),
        played once for every batch of that setting."""
        sample = sample_of(batch, networks.n_runs)
        key = (str(source), sample.setting, sample.max_steps, sample.env_config)
        return self._once(self.samples, key, lambda: sample_lengths(task, networks, batch))

    def _train(self, configs: Sequence[ExperimentConfig], compile: bool = False) -> TrainingTiming:
        warm = configs[0].train.batch_size + WARM_UPDATES
        cells = [calibration_config(c, 4 * (warm + self.steps), compile) for c in configs]
        return time_training(cells, warm, self.steps, self.seconds)  # no run ends its episodes


def calibration_config(cfg: ExperimentConfig, episodes: int, compile=False, every: int = 1):
    """The cell ``cfg`` as a calibration trains it: ``episodes`` episodes, an update every
    ``every`` env steps once the memories hold a mini-batch, no hooks, no logs, seed 0. Cells
    that differ only in what this sets calibrate alike."""
    values = {
        **dict(compile=compile, env_steps=0, learning_starts=0, learn_every=every, eval_every=0),
        **dict(greedy_max_steps=0, log_every=500, checkpoint_every=10_000, eval_team_sizes=()),
        **dict(eval_video=False, out_dir="", name="", episodes=episodes, log_per_run=True),
        **dict(drop_finished=0.0),
    }
    names = {f.name for f in dataclasses.fields(cfg.train)}
    train = dataclasses.replace(cfg.train, **{k: v for k, v in values.items() if k in names})
    return dataclasses.replace(cfg, seed=0, train=train)
