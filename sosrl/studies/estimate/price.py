"""A training's prediction, from its calibrations: its cells' env steps, its seconds of training
and of tests, its peak memory (the rules are in :mod:`sosrl.studies.estimate`).

:class:`Pricer` prices one training of the plan (a cell, or a pack of cells) into a
:class:`TrainingEstimate` with a :class:`CellEstimate` for each cell; a study's is a
:class:`StudyEstimate`. The trainer's update schedule (:func:`updates_in`), the compiled
speed-up (:func:`compiled_speedup`) and a run's env steps (:func:`cell_steps`) are pure
functions of the config.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sosrl.envs.registry import make_env
from sosrl.experiment import ExperimentConfig, episode_env, greedy_env
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.rollouts.protocol import transfer_env
from sosrl.rollouts.transfer import sets_per_batch_for
from sosrl.rundir.evaluate import EvalConfig
from sosrl.studies.config import Cell
from sosrl.studies.estimate.calibrate import Calibrator
from sosrl.studies.estimate.schedule import Slot, Workers
from sosrl.studies.layout import cell_dir, evaluated, trained
from sosrl.studies.units import Unit, cell_cost
from sosrl.trainers.memory import bytes_per_run

COMPILED_SPEEDUP: dict[str, tuple[tuple[int, float], ...]] = {
    "box_pushing": ((1, 1.92), (10, 2.08), (100, 1.48), (500, 1.31)),
    "self_assembly": ((10, 1.38), (100, 1.15)),
}
"""Eager over compiled ms per step of the trainer (``train.compile``) at R runs, CPU, one
thread: ``sosrl bench --compile`` of 2026-12-17 11:22 UTC (``docs/bench/2026-12-17-cpu-2.json``:
the ``sosrl`` and ``sosrl, compiled`` rows at N = 5 and 12, and the packed study row at R =
500). Rechecked on 2026-12-21, the trainer's ``iteration`` eager and compiled timed in turns
(``time_side_by_side``): 1.82 (box-pushing, R = 64, N = 5, and R = 16, N = 2) and 1.34
(self-assembly, R = 8, N = 12). Another task, or CUDA (never measured), is given no
speed-up."""
COMPILE_SECONDS = 40.0
"""Seconds of ``torch.compile`` per compiled training: 37–50 s measured for the first steps of
a training (box-pushing, R = 64, N = 2, 5, 8) on this project's 2-core machine, 8–15 s where
TorchInductor's cache on disk held the graphs already, 2026-12-21."""
MOSTLY = 0.8
"""The share of calibration episodes ending one way above which an episode-budget estimate is
called a bound: mostly collisions, a lower one (trained teams avoid them and last longer);
mostly the time limit, an upper one (no episode lasts longer)."""


@dataclass
class CellEstimate:
    """One cell's share of the prediction."""

    id: str
    steps: int
    """Env steps a run, predicted."""
    steps_most: int
    """Env steps a run, at most (the budget, or every episode to its time limit)."""
    basis: str
    """``budget`` (``train.env_steps``), ``episodes`` (× the calibration's episode length),
    ``time limit`` (every calibration episode ran to it) or ``trained`` (nothing to train)."""
    length: float
    """The episode length used (env steps)."""
    endings: dict[str, float] = field(default_factory=dict)
    """How its calibration episodes ended (shares)."""
    train_s: float = 0.0
    """The cell's share of its training's seconds, by :func:`~sosrl.studies.units.cell_cost`
    (as ``task.yaml`` records it)."""
    eval_s: float = 0.0
    """Its greedy test and the study's tests."""
    state: str = "new"

    @property
    def mark(self) -> str:
        """``=`` exact (the budget), ``≥`` a lower bound (the calibration's episodes mostly
        ended in collisions), ``≤`` an upper one (mostly at the time limit), ``~`` neither."""
        if self.basis == "budget":
            return "="
        if self.basis == "time limit" or self.endings.get("time limit", 0.0) >= MOSTLY:
            return "≤"
        if self.basis == "episodes" and self.endings.get("collision", 0.0) >= MOSTLY:
            return "≥"
        return "~" if self.basis == "episodes" else ""


@dataclass
class TrainingEstimate:
    """One training (a cell or a pack) of the plan, in the order the runner hands them out."""

    cells: list[CellEstimate]
    task: str
    runs: int
    agents: int
    compiled: bool
    steps: int
    steps_most: int
    seconds_per_step: float
    """Seconds per env step of the whole training (acting, and updates per env step)."""
    train_s: float
    train_most_s: float
    eval_s: float
    peak_bytes: int
    cached: bool
    resumes_at: int = 0
    """Env steps done already (a checkpoint to resume from)."""
    checkpoints: int = 0
    """Checkpoint writes of the training (every ``train.checkpoint_every`` env steps)."""
    slot: Slot | None = None
    slot_most: Slot | None = None

    @property
    def name(self) -> str:
        first = self.cells[0].id
        return first if len(self.cells) == 1 else f"{first} + {len(self.cells) - 1} more"

    @property
    def seconds(self) -> float:
        return self.train_s + self.eval_s

    @property
    def most_seconds(self) -> float:
        return self.train_most_s + self.eval_s


@dataclass
class StudyEstimate:
    """A study's prediction (see :mod:`sosrl.studies.estimate`)."""

    name: str
    study_dir: Path
    cells: int
    trainings: list[TrainingEstimate]
    workers: Workers
    threads: int
    device: str
    slowdown: float
    wall_s: float
    wall_most_s: float
    peak_bytes: int
    base_bytes: int
    calibration_s: float
    """Wall seconds of the calibrations."""
    trainings_calibrated: int
    tests_calibrated: int
    """Distinct test batch shapes calibrated."""
    cache_hits: int
    done: list[str] = field(default_factory=list)
    """Cells with nothing left to do."""
    notes: list[str] = field(default_factory=list)


class Pricer:
    """Seconds and bytes of a study's trainings and their tests, from ``calibrator``'s
    calibrations, every time × ``slowdown`` (workers sharing cores), every peak from the
    process's ``base`` RSS."""

    def __init__(self, calibrator: Calibrator, spec: EvalConfig, slowdown: float, base: int):
        self.cal, self.spec, self.slowdown, self.base = calibrator, spec, slowdown, base
        self._widths: dict[Any, int] = {}

    def training(
        self, unit: Unit, study_dir: Path, states: dict[str, str], done_steps: dict[str, int]
    ) -> TrainingEstimate:
        """The prediction of the training of ``unit``: its cells' steps, its seconds of
        training and tests, its peak memory; ``states`` and ``done_steps`` (a checkpoint's env
        steps) by cell id."""
        cfg, slowdown, base = unit[0].config, self.slowdown, self.base
        tc = cfg.train
        runs = sum(c.config.train.runs for c in unit)
        training = [c for c in unit if not trained(cell_dir(study_dir, c.id))]
        cal, cached = self.cal.training([c.config for c in training]) if training else (None, False)
        seen = {}  # each cell still to train: its calibration episodes' length and endings
        if cal is not None:
            rows = zip(training, cal.lengths, cal.endings, strict=True)
            seen = {c.id: (length, endings) for c, length, endings in rows}
        cells = [_cell_estimate(c, states[c.id], seen.get(c.id)) for c in unit]
        steps = max(e.steps for e in cells)
        steps_most = max(e.steps_most for e in cells)
        resumes_at = min((done_steps.get(c.id, 0) for c in training), default=0)
        peak = base
        train_s = train_most = per_step = 0.0
        if cal is not None:
            speedup = compiled_speedup(cfg.task, runs, tc.device) if tc.compile else 1.0
            acting = cal.acting_s * slowdown / speedup
            update = cal.update_s * slowdown / speedup

            def stepping(total: int) -> float:
                left = max(0, total - resumes_at)
                return left * acting + updates_in(resumes_at, total, cfg) * update

            fixed = slowdown * (cal.build_s + (COMPILE_SECONDS if tc.compile else 0.0))
            per_step = stepping(steps) / max(steps - resumes_at, 1)
            train_s, train_most = fixed + stepping(steps), fixed + stepping(steps_most)
            parts = sum(bytes_per_run(c.config) * c.config.train.runs for c in training)
            peak = base + parts + cal.growth_bytes
        eval_s = 0.0
        for c, e in zip(unit, cells, strict=True):
            if c.id in seen:  # the end of its training: hooks, greedy test, picture
                ct = c.config.train
                episodes = min(ct.episodes, e.steps / max(e.length, 1.0))
                calls = int(episodes // ct.eval_every) if ct.eval_every else 0
                extra = self.hooks(c.config, calls) + slowdown * self.picture(c.config)
                train_s, train_most = train_s + extra, train_most + extra
                greedy_s, grown = self.greedy(c.config, ct.device)
                e.eval_s += greedy_s
                peak = max(peak, base + grown)
            if not evaluated(cell_dir(study_dir, c.id)):
                seconds, grown = self.evaluation(c.config)
                e.eval_s += seconds
                peak = max(peak, base + grown)
            eval_s += e.eval_s
        costs = [cell_cost(c) if c.id in seen else 0 for c in unit]
        for e, cost in zip(cells, costs, strict=True):
            e.train_s = train_s * cost / max(sum(costs), 1)
        checkpoints = 0
        if cal is not None and tc.checkpoint_every:
            checkpoints = (steps - resumes_at) // tc.checkpoint_every
        return TrainingEstimate(
            cells=cells,
            task=cfg.task,
            runs=runs,
            agents=cfg.n_agents,
            compiled=tc.compile and cal is not None,
            steps=steps,
            steps_most=steps_most,
            seconds_per_step=per_step,
            train_s=train_s,
            train_most_s=train_most,
            eval_s=eval_s,
            peak_bytes=peak,
            cached=cached,
            resumes_at=resumes_at,
            checkpoints=checkpoints,
        )

    def picture(self, cfg: ExperimentConfig) -> float:
        """Seconds to draw a cell's trajectory picture, on a box trace of a test calibration."""
        env_cfg, tc = greedy_env(cfg), cfg.train
        t = self.cal.test(cfg.task, env_cfg, tc.runs, cfg.n_agents, tc.hidden, 0.0, tc.device)
        return self.cal.picture(cfg, t.poses)

    def greedy(self, cfg: ExperimentConfig, device: str) -> tuple[float, int]:
        """The greedy test of every run of ``cfg`` (one world each)."""
        env_cfg = greedy_env(cfg)
        return self.batch(
            cfg, env_cfg, cfg.train.runs, cfg.n_agents, env_cfg.max_steps, 0.0, device
        )

    def hooks(self, cfg: ExperimentConfig, calls: int) -> float:
        """``calls`` calls of the stock evaluation hooks (``train.eval_*``) of ``cfg``."""
        tc = cfg.train
        if not tc.eval_every or calls <= 0:
            return 0.0
        once = self.greedy(cfg, "cpu")[0]
        if tc.eval_team_sizes:
            once *= 2  # the transfer hook plays its own greedy test first
            sets = min(tc.eval_sets, tc.runs)
            for n in tc.eval_team_sizes:
                env_cfg = episode_env(cfg, n)
                once += self.transfer(cfg, sets, n, tc.eval_episodes, tc.eval_noise, env_cfg)[0]
        return calls * once

    def evaluation(self, cfg: ExperimentConfig) -> tuple[float, int]:
        """The study's ``eval`` section for the cell ``cfg`` (evaluate_run, on the CPU)."""
        spec = self.spec
        sizes = spec.team_sizes or (cfg.n_agents,)
        sets = cfg.train.runs if spec.select == "best" else min(spec.sets, cfg.train.runs)
        seconds, grown = 0.0, 0
        for noise in spec.noise:
            for n_test in sizes:
                env_cfg = transfer_env(cfg, n_test, spec.max_steps)
                s, g = self.transfer(cfg, sets, n_test, spec.episodes, noise, env_cfg)
                seconds, grown = seconds + s, max(grown, g)
        return seconds, grown

    def transfer(
        self, cfg: ExperimentConfig, sets: int, n_test: int, episodes: int, noise: float, env_cfg
    ) -> tuple[float, int]:
        """A transfer test of ``sets`` network sets, in the batches ``transfer_test`` plays."""
        one = BatchedDuelingQNet(1, cfg.n_agents, self._features(cfg), cfg.train.hidden)
        per_batch = sets_per_batch_for(one, n_test, episodes)
        seconds, grown = 0.0, 0
        for start in range(0, sets, per_batch):
            worlds = min(per_batch, sets - start) * episodes
            s, g = self.batch(cfg, env_cfg, worlds, n_test, env_cfg.max_steps, noise)
            seconds, grown = seconds + s, max(grown, g)
        return seconds, grown

    def _features(self, cfg: ExperimentConfig) -> int:
        """The observation width of ``cfg``'s agents (read off a one-world env's spec)."""
        key = (cfg.task, cfg.n_agents, cfg.env)
        if key not in self._widths:
            env = make_env(cfg.task, 1, cfg.n_agents, cfg.env)
            self._widths[key] = int(env.observation_spec["agents", "observation"].shape[-1])
        return self._widths[key]

    def batch(
        self,
        cfg: ExperimentConfig,
        env_cfg: Any,
        worlds: int,
        agents: int,
        cap: int,
        noise: float,
        device: str = "cpu",
    ) -> tuple[float, int]:
        """Seconds and RSS growth of one test batch played to its step cap."""
        t = self.cal.test(cfg.task, env_cfg, worlds, agents, cfg.train.hidden, noise, device)
        return self.slowdown * (t.make_s + t.reset_s + cap * t.step_s), t.growth_bytes


def _cell_estimate(
    cell: Cell, state: str, seen: tuple[float | None, dict[str, float]] | None
) -> CellEstimate:
    """A cell's steps from the mean episode length and the endings its training's calibration
    ``seen`` (None: trained already, only its tests are left)."""
    if seen is None:
        return CellEstimate(cell.id, 0, 0, "trained", 0.0, state=state)
    length, endings = seen
    limit = episode_env(cell.config).max_steps
    length = limit if length is None else min(length, limit)
    steps, most, basis = cell_steps(cell.config, length)
    return CellEstimate(cell.id, steps, most, basis, length, endings, state=state)


def updates_in(first: int, last: int, cfg: ExperimentConfig) -> int:
    """Updates after the env steps ``first + 1 … last`` of a training of ``cfg`` (the schedule
    of :func:`~sosrl.trainers.loop.iteration`: step ``t`` updates iff ``t >
    train.learning_starts``, ``t % train.learn_every == 0`` and the memories hold a
    mini-batch, one transition per env step)."""
    tc = cfg.train
    every = getattr(tc, "learn_every", 1)
    start = max(first + 1, getattr(tc, "learning_starts", 0) + 1, tc.batch_size)
    if last < start:
        return 0
    return last // every - (start - 1) // every


def compiled_speedup(task: str, runs: int, device: str) -> float:
    """Eager over compiled seconds per step at ``runs`` runs (:data:`COMPILED_SPEEDUP`,
    linear in log R between its points, held beyond them); 1 off the CPU or for another
    task."""
    points = COMPILED_SPEEDUP.get(task)
    if not points or not device.startswith("cpu"):
        return 1.0
    x = math.log(max(runs, 1))
    if x <= math.log(points[0][0]):
        return points[0][1]
    for (r0, f0), (r1, f1) in itertools.pairwise(points):
        x0, x1 = math.log(r0), math.log(r1)
        if x <= x1:
            return f0 + (f1 - f0) * (x - x0) / (x1 - x0)
    return points[-1][1]


def cell_steps(cfg: ExperimentConfig, length: float) -> tuple[int, int, str]:
    """A run's env steps (predicted, at most) and on what the prediction rests, for episodes of
    ``length`` env steps (see :mod:`sosrl.studies.estimate`)."""
    tc = cfg.train
    limit = episode_env(cfg).max_steps
    most = tc.episodes * limit
    by_episodes = tc.episodes * min(length, limit)
    if tc.env_steps:
        most = min(most, tc.env_steps)
        if by_episodes >= tc.env_steps:
            return tc.env_steps, most, "budget"
        return math.ceil(by_episodes), most, "episodes"
    if length >= limit:
        return most, most, "time limit"
    return math.ceil(by_episodes), most, "episodes"
