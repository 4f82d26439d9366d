"""A training's prediction from its calibrations: its cells' env steps, its seconds of training
and of tests, its peak memory (docs/studies.md, "Estimating a study"). Updates are counted by
the trainer's own rule (:func:`~sosrl.trainers.loop.updates_between`), test batches are the ones
the tests play (:func:`~sosrl.rollouts.protocol.transfer_batches`), memory is
:mod:`sosrl.trainers.memory`'s."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from sosrl.envs.registry import make_env
from sosrl.experiment import ExperimentConfig, episode_env
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.rollouts.protocol import greedy_batch, transfer_batches
from sosrl.rollouts.transfer import TransferBatch
from sosrl.rundir.evaluate import EvalConfig, sets_to_test
from sosrl.studies.estimate.calibrate import Calibrator, Compiled
from sosrl.studies.estimate.lengths import (
    smaller_scale_networks,
    stepped_worlds,
    stepping_seconds,
)
from sosrl.studies.estimate.spread import (
    at_runs,
    per_step_at,
    smaller_scale_log,
    steps_to_budget,
    stretches,
)
from sosrl.studies.layout import cell_dir, evaluated, trained
from sosrl.studies.units import Unit, cell_cost
from sosrl.trainers.hooks import stock_hooks
from sosrl.trainers.loop import updates_between
from sosrl.trainers.memory import bytes_per_run, deployed_bytes


@dataclass
class CellEstimate:
    """One cell's share of the prediction: a run's env steps (predicted, at most), on what
    they rest (``budget``, ``episodes``, ``time limit`` or ``trained``), the episode length
    used, how its calibration episodes ended, its seconds."""

    id: str
    steps: int
    steps_most: int
    basis: str
    length: float
    endings: dict[str, float] = field(default_factory=dict)
    train_s: float = 0.0
    eval_s: float = 0.0
    spread: Path | None = None
    """The episode log of a smaller scale that priced the cell run by run (its slowest run's
    steps in :attr:`steps`), or None (its mean run's)."""
    eval_from: Path | None = None
    """The smaller scale's cell whose networks' episode lengths priced the study's tests of
    this cell (:mod:`~sosrl.studies.estimate.lengths`), or None (every world to the step cap)."""
    eval_most_s: float = 0.0
    """Its tests' seconds with every world stepped to the step cap (the bound)."""

    @property
    def mark(self) -> str:
        """``=`` exact (the budget), ``≤`` an upper bound (every episode to its time limit),
        ``~`` from the calibration's episodes or a smaller scale's runs, either way."""
        return {"budget": "=", "time limit": "≤", "episodes": "~"}.get(self.basis, "")


@dataclass
class TrainingEstimate:
    """One training (a cell or a pack) of the plan, in the order the runner hands them out."""

    cells: list[CellEstimate]
    runs: int
    agents: int
    steps: int
    seconds_per_step: float
    train_s: float
    train_most_s: float
    eval_s: float
    peak_bytes: int

    @property
    def seconds(self) -> float:
        return self.train_s + self.eval_s

    @property
    def most_seconds(self) -> float:
        """Every episode to its time limit: training's and the tests' bounds."""
        return self.train_most_s + sum(e.eval_most_s for e in self.cells)


class Pricer:
    """Seconds and bytes of a study's trainings and their tests, every time × ``slowdown``
    (trainings side by side), every peak from the process's ``base`` RSS."""

    def __init__(self, calibrator: Calibrator, spec: EvalConfig, slowdown: float, base: int):
        self.cal, self.spec, self.slowdown, self.base = calibrator, spec, slowdown, base

    def training(self, unit: Unit, study_dir, resumes: dict[str, int]) -> TrainingEstimate:
        """The prediction of the training of ``unit``, its cells' checkpoints at ``resumes``
        env steps (by cell id)."""
        cfg, tc = unit[0].config, unit[0].config.train
        todo = [c for c in unit if not trained(cell_dir(study_dir, c.id))]
        cal = self.cal.training([c.config for c in todo])[0] if todo else None
        seen = {c.id: (cal.lengths[i], cal.endings[i]) for i, c in enumerate(todo)}
        cells = [_cell_estimate(c.id, c.config, seen.get(c.id)) for c in unit]
        steps, most = max(e.steps for e in cells), max(e.steps_most for e in cells)
        start = min((resumes.get(c.id, 0) for c in todo), default=0)
        train_s = train_most = per_step = 0.0
        peak = self.base + sum(bytes_per_run(c.config) * c.config.train.runs for c in todo)
        if cal is not None:
            fast = self.cal.speedup([c.config for c in todo]) if tc.compile else Compiled(1, 1, 0)
            acting, update = cal.acting_s / fast.acting, cal.update_s / fast.update
            fixed = self.slowdown * (cal.build_s + fast.compile_s)
            runs_steps = self._runs_steps(unit, study_dir, cells[0]) if len(unit) == 1 else None
            if runs_steps is None:  # every run as the mean run
                stretch = [(steps, tc.runs)]
            else:  # run by run, the finished dropped (spread.stretches)
                stretch, steps = stretches(runs_steps, tc.drop_finished), int(runs_steps.max())
                one = self.cal.training([replace(cfg, train=replace(tc, runs=1))])[0]
            train_s, at = fixed, 0
            for length, stepped in stretch:
                a, u = acting, update
                if stepped < tc.runs:  # seconds between the full training's and one run's
                    a = per_step_at(stepped, tc.runs, acting, one.acting_s / fast.acting)
                    u = per_step_at(stepped, tc.runs, update, one.update_s / fast.update)
                train_s += self._stepping(tc, max(at, start), at + int(length), a, u)
                at += int(length)
            per_step = (train_s - fixed) / max(steps - start, 1)
            train_most = fixed + self._stepping(tc, start, most, acting, update)
        for c, e in zip(unit, cells, strict=True):
            if c.id in seen:  # its training's hooks, and the greedy test that ends it
                hooks = self.hooks(c.config, e)
                train_s, train_most = train_s + hooks, train_most + hooks
                greedy = self.tests(c.config, [greedy_batch(c.config)], c.config.train.device)[0]
                e.eval_s, e.eval_most_s = e.eval_s + greedy, e.eval_most_s + greedy
            if not evaluated(cell_dir(study_dir, c.id)):
                played = smaller_scale_networks(study_dir, c.id, self._one_run(c.config))
                e.eval_from = played[1] if played else None
                seconds, bound, grown = self.tests(
                    c.config, self.evaluation(c.config), played=played
                )
                e.eval_s, e.eval_most_s = e.eval_s + seconds, e.eval_most_s + bound
                peak = max(peak, self.base + grown)
        costs = [cell_cost(c) if c.id in seen else 0 for c in unit]
        for e, cost in zip(cells, costs, strict=True):
            e.train_s = train_s * cost / max(sum(costs), 1)
        eval_s, runs = sum(e.eval_s for e in cells), sum(c.config.train.runs for c in unit)
        return TrainingEstimate(
            cells, runs, cfg.n_agents, steps, per_step, train_s, train_most, eval_s, peak
        )  # fmt: skip

    def _stepping(self, tc, first: int, last: int, acting: float, update: float) -> float:
        """Seconds of env steps ``first + 1 … last`` at ``acting`` seconds each and ``update``
        seconds an update (:func:`~sosrl.trainers.loop.updates_between` of them)."""
        updates = updates_between(first, last, tc)
        return self.slowdown * (max(0, last - first) * acting + updates * update)

    def _runs_steps(self, unit: Unit, study_dir: Path, cell: CellEstimate):
        """Each run's env steps ``[R]`` from the same cell at a smaller scale of the study
        (:func:`~sosrl.studies.estimate.spread.smaller_scale_log`), when its budget is
        episodes; ``cell`` then rests on it (its slowest run's steps). None otherwise."""
        cfg = unit[0].config
        if cell.basis not in ("episodes", "time limit"):
            return None
        path = smaller_scale_log(study_dir, unit[0].id)
        if path is None:
            return None
        steps = at_runs(steps_to_budget(path, cfg.train.episodes), cfg.train.runs)
        steps = np.minimum(steps, cell.steps_most).round()
        cell.steps, cell.basis, cell.spread = int(steps.max()), "episodes", path
        return steps

    def hooks(self, cfg: ExperimentConfig, cell: CellEstimate) -> float:
        """Every call of the stock evaluation hooks (``train.eval_*``) in ``cell``'s training,
        each hook's batches (``hook.batches``) played: every ``train.eval_every`` episodes and
        once at the end."""
        tc, net = cfg.train, self._one_run(cfg)
        calls = int(min(tc.episodes, cell.steps / max(cell.length, 1.0)) // (tc.eval_every or 1))
        played = [b for hook in stock_hooks(cfg) for b in hook.batches(cfg, net)]
        return (calls + 1) * self.tests(cfg, played)[0] if played else 0.0

    def evaluation(self, cfg: ExperimentConfig) -> Iterable[TransferBatch]:
        """The batches of the study's ``eval`` section for the cell ``cfg``, with as many sets
        as it may test."""
        spec, net = self.spec, self._one_run(cfg)
        sizes, sets = spec.team_sizes or (cfg.n_agents,), sets_to_test(spec, cfg.train.runs)
        return transfer_batches(cfg, net, sets, sizes, spec.noise, spec.episodes, spec.max_steps)

    def tests(
        self,
        cfg: ExperimentConfig,
        batches: Iterable[TransferBatch],
        device: str = "cpu",
        played: tuple[BatchedDuelingQNet, Path] | None = None,
    ) -> tuple[float, float, int]:
        """Seconds of ``batches`` of tests of ``cfg``'s networks, the same with each batch
        played to its step cap (the bound), and the most memory one of them deploys.

        With ``played`` (a smaller scale's trained networks of the same cell, and that cell's
        directory), each batch is priced by the episode lengths they give its setting
        (:mod:`~sosrl.studies.estimate.lengths`); else by the bound."""
        seconds = most = 0.0
        grown, hidden = 0, cfg.train.hidden
        per_network = sum(p[0].numel() for p in self._one_run(cfg).parameters())
        for b in batches:
            t = self.cal.test(cfg.task, b.env_config, b.worlds, b.n_test, hidden, b.noise, device)
            fixed, bound = t.make_s + t.reset_s, b.max_steps * t.step_s
            stepping = bound
            if played is not None:
                one = self.cal.test(cfg.task, b.env_config, 1, b.n_test, hidden, b.noise, device)
                lengths = self.cal.lengths(cfg.task, *played, b)
                stretches = stepped_worlds(lengths, b.worlds, t.compacts)
                stepping = stepping_seconds(stretches, t.step_s, one.step_s)
            seconds += self.slowdown * (fixed + stepping)
            most += self.slowdown * (fixed + bound)
            grown = max(grown, deployed_bytes(per_network, b.worlds, b.n_test))
        return seconds, most, grown

    def _one_run(self, cfg: ExperimentConfig) -> BatchedDuelingQNet:
        """One run's networks of ``cfg`` (what sizes a test's batches)."""
        env = make_env(cfg.task, 1, cfg.n_agents, cfg.env)
        features = int(env.observation_spec["agents", "observation"].shape[-1])
        return BatchedDuelingQNet(1, cfg.n_agents, features, cfg.train.hidden)


def _cell_estimate(cell_id: str, cfg: ExperimentConfig, seen) -> CellEstimate:
    """A cell's steps from the mean episode length and the endings its training's calibration
    ``seen`` (None: trained already, only its tests are left)."""
    if seen is None:
        return CellEstimate(cell_id, 0, 0, "trained", 0.0)
    steps, most, basis, length = cell_steps(cfg, seen[0])
    return CellEstimate(cell_id, steps, most, basis, length, seen[1])


def cell_steps(cfg: ExperimentConfig, length: float | None) -> tuple[int, int, str, float]:
    """A run's env steps (predicted, at most), their basis and the episode length used, for
    episodes of ``length`` (None: none ended, the time limit)."""
    tc, limit = cfg.train, episode_env(cfg).max_steps
    length = limit if length is None else min(length, limit)
    most = tc.episodes * limit
    by_episodes = tc.episodes * min(length, limit)
    if tc.env_steps:
        most = min(most, tc.env_steps)
        if by_episodes >= tc.env_steps:
            return tc.env_steps, most, "budget", length
        return math.ceil(by_episodes), most, "episodes", length
    if length >= limit:
        return most, most, "time limit", length
    return math.ceil(by_episodes), most, "episodes", length
