"""``sosrl study STUDY --estimate``: the wall time and peak memory of a study on this machine,
predicted from a short calibration, with nothing written.

The study is planned as a run would plan it — :func:`~sosrl.studies.runner.planned` (the cells,
checked against a study directory that exists), :func:`~sosrl.studies.units.plan_trainings`
(the packs, sized for the workers, largest first) and the runner's filter of the trainings that
have work left — and then each training is priced:

* **Training.** The pack's learner is built (:func:`~sosrl.trainers.learner.build_learner`,
  eager) and stepped with :func:`~sosrl.trainers.iql.iteration` until its memories hold a
  mini-batch, then for :data:`CALIBRATION_STEPS` env steps (at most
  :data:`CALIBRATION_SECONDS`), every one with an update, each phase timed by
  :class:`~sosrl.bench.breakdown.PhaseClock`: the acting part (collector, policy, env, replay
  write, episode log, target copy) and the update (draw and gradient step). A training of ``S``
  env steps costs its build, ``S`` × acting and one update for every env step ``t`` with ``t >
  train.learning_starts``, ``t % train.learn_every == 0`` and a mini-batch in the memories — the
  trainer's own schedule. Packs of identical calibrations (the same cells, runs, task and
  training settings, up to the budget and schedule fields that the calibration sets itself)
  are calibrated once.
* **Env steps a run.** With ``train.env_steps``, that budget (exact) unless the episode budget
  ends the run first; without it, ``train.episodes`` × the mean episode length of the
  calibration's episodes (run-steps over episodes ended: ε at its start, nearly random
  actions), and at most ``train.episodes`` × the time limit (the upper figure printed). How
  those episodes ended says which way it errs (:attr:`CellEstimate.mark`): mostly in
  collisions, low (trained teams avoid them and last longer); mostly at the time limit, high;
  both ways, either. A pack trains until its slowest cell is done.
* **Compiled trainings** (``train.compile``) are calibrated eagerly: compiling takes tens of
  seconds a shape here, longer than the rest of the calibration. Their step time is divided by
  the compiled-over-eager speed-up that ``sosrl bench`` measured (:data:`COMPILED_SPEEDUP`,
  interpolated in log R), and :data:`COMPILE_SECONDS` are added to every training.
* **Tests.** Every test episode batch — the greedy test that ends a training, the evaluation
  hooks (``train.eval_every``), and the study's ``eval`` section (noise levels × team sizes,
  the network sets split into batches as :func:`~sosrl.evaluation.transfer.transfer_test`
  splits them) — is priced at its step cap (a batch plays until its slowest episode ends) with
  a per-step time measured by :func:`~sosrl.evaluation.play.play` on an env of the same worlds
  and agents, plus the env's build and reset: an upper bound. So is the number of network
  sets, ``min(eval.sets, runs)`` (box-pushing tests only the runs that passed their greedy
  test).
* **Memory.** A training's peak RSS is the process's RSS before any calibration, plus
  :func:`~sosrl.trainers.memory.memory_parts` for its runs (the estimate that sizes packs), plus
  what the calibration's RSS grew by beyond that estimate of its own learner (the env, the
  collector, TorchRL's buffers); a test's is the RSS growth of its calibration (deployed
  weights, the env). A study's peak: the largest training's alone (or on a remote cluster's
  worker), or with K local workers the most that the simulated schedule holds at once, plus
  every idle worker's base.
* **Wall time.** One training after another in this process; with K workers
  (``--cluster``), list scheduling in the runner's order (:func:`schedule`), each training's
  times multiplied by ``K × threads / cores`` where that exceeds 1 (a local cluster's workers
  share this machine's cores).

Left out: the driver's start-up, a Dask cluster's start, TensorBoard writes, checkpoint writes
and the episode videos (``train.eval_video``, TensorBoard's video with moviepy).
"""

from __future__ import annotations

import ctypes
import dataclasses
import gc
import heapq
import itertools
import math
import os
import resource
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from sosrl.bench.breakdown import PhaseClock
from sosrl.envs.registry import get_task, make_env
from sosrl.envs.step import Outcome
from sosrl.evaluation.play import play
from sosrl.evaluation.recording import require_video_writer
from sosrl.evaluation.transfer import sets_per_batch_for
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.modules.policy import q_net_for_env
from sosrl.rundir.evaluate import EvalConfig, transfer_env
from sosrl.rundir.layout import EVAL, EVAL_TABLE, SUMMARY
from sosrl.studies.config import Cell, StudyConfig
from sosrl.studies.runner import planned
from sosrl.studies.status import study_status
from sosrl.studies.units import Unit, cell_cost, cell_state, plan_trainings
from sosrl.trainers.config import ExperimentConfig, episode_env, greedy_env
from sosrl.trainers.iql import iteration
from sosrl.trainers.learner import build_learner
from sosrl.trainers.memory import REPLAY_COPIES, check_fits, memory_parts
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
SIDE_BY_SIDE = (1.1, 1.4)
"""How much slower two trainings ran side by side than alone on this project's 2-core VM
(docs/cluster.md): quoted in the output of a local cluster's estimate, not applied."""
COMPILE_SECONDS = 40.0
"""Seconds of ``torch.compile`` per compiled training: 37–50 s measured for the first steps of
a training (box-pushing, R = 64, N = 2, 5, 8) on this project's 2-core machine, 8–15 s where
TorchInductor's cache on disk held the graphs already, 2026-12-21."""


# --------------------------------------------------------------------------------------------
# The schedule
# --------------------------------------------------------------------------------------------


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
    return max((slot.end for slot in schedule(order, workers)), default=0.0)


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


# --------------------------------------------------------------------------------------------
# Calibrations
# --------------------------------------------------------------------------------------------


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


def _set_present(obj: Any, **values: Any) -> Any:
    """``dataclasses.replace`` of the fields of ``values`` that ``obj`` has."""
    names = {f.name for f in dataclasses.fields(obj)}
    return dataclasses.replace(obj, **{k: v for k, v in values.items() if k in names})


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
    train = _set_present(cfg.train, episodes=episodes, **_CALIBRATION_TRAIN)
    return dataclasses.replace(cfg, seed=0, train=train)


_ENDINGS = {
    "success": Outcome.SUCCESS,
    "collision": Outcome.COLLISION,
    "time limit": Outcome.TIME_LIMIT,
}
"""How an episode ends, by its outcome code."""
MOSTLY = 0.8
"""The share of calibration episodes ending one way above which an episode-budget estimate is
called a bound: mostly collisions, a lower one (trained teams avoid them and last longer);
mostly the time limit, an upper one (no episode lasts longer)."""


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
        device = cells[0].train.device
        _settle()
        before = rss_bytes()
        started = time.perf_counter()
        learner = build_learner(Pack(cells))
        built = time.perf_counter()
        batches = iter(learner.collector)
        try:
            while learner.buffer.filled < batch + WARM_UPDATES:
                iteration(learner, next(batches), batch)
            clock = PhaseClock(device)
            clock.reset()
            timed_from = time.perf_counter()
            while clock.steps < self.steps:
                if clock.steps >= MIN_STEPS and time.perf_counter() - timed_from > self.seconds:
                    break
                clock.start()
                step = next(batches)
                clock("collector")
                iteration(learner, step, batch, clock)
            grown = rss_bytes() - before
            counts = learner.log.count
            steps = learner.env_steps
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
        del learner, batches
        own = 0
        for cfg in cells:
            parts = memory_parts(cfg)
            one_copy = parts["train.buffer_size"] // REPLAY_COPIES
            own += (one_copy + parts["train.hidden"] + parts["train.episodes"]) * cfg.train.runs
        totals, n = clock.totals, max(clock.steps, 1)
        update = totals["draw"] + totals["update"]
        return TrainingCalibration(
            acting_s=(sum(totals.values()) - update) / n,
            update_s=update / n,
            build_s=built - started,
            growth_bytes=max(0, grown - own),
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
        started = time.perf_counter()
        cal = self._test(task, env_cfg, worlds, agents, hidden, noise, device)
        self.spent += time.perf_counter() - started
        self.tests[key] = cal
        return cal

    def _test(
        self,
        task: str,
        env_cfg: Any,
        worlds: int,
        agents: int,
        hidden: Sequence[int],
        noise: float,
        device: str,
    ) -> TestCalibration:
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
            result = play(env, net, TEST_STEPS, noise, gen)
            spent += time.perf_counter() - t
            plays += 1
            played = int(result.length.max())
            steps += played
            poses = result.poses[0, : played + 1]
        growth = max(0, rss_bytes() - before)
        del env, net
        return TestCalibration(
            step_s=max(spent - plays * reset_s, 0.0) / max(steps, 1),
            reset_s=reset_s,
            make_s=made - started,
            growth_bytes=growth,
            poses=poses,
        )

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


# --------------------------------------------------------------------------------------------
# Pricing a study
# --------------------------------------------------------------------------------------------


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


def _remote(workers: Workers) -> bool:
    """Whether ``workers`` are a running scheduler's (``tcp://``), not this machine's."""
    return not workers.local and workers.cores is None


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
    """A study's prediction (see the module docstring)."""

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


def updates_in(first: int, last: int, cfg: ExperimentConfig) -> int:
    """Updates after the env steps ``first + 1 … last`` of a training of ``cfg`` (the schedule
    of :func:`~sosrl.trainers.iql.iteration`: step ``t`` updates iff ``t >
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
    ``length`` env steps (see the module docstring)."""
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


class _Pricer:
    """Seconds and bytes of the tests of a study's cells (see the module docstring)."""

    def __init__(self, calibrator: Calibrator, spec: EvalConfig, slowdown: float):
        self.cal, self.spec, self.slowdown = calibrator, spec, slowdown
        self._widths: dict[Any, int] = {}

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


def estimate_study(
    study: StudyConfig,
    scale: str,
    overrides: list[str],
    out: Path,
    *,
    workers: Workers | None = None,
    pack: bool = True,
    pack_max: int | None = None,
    threads: int = 1,
    calibrator: Calibrator | None = None,
) -> StudyEstimate:
    """Plan ``study`` as :func:`~sosrl.studies.runner.run_study` would (the same refusals of
    bad input, the same cells, packs and order) and predict every training's and the study's
    wall time and peak memory from calibrations on this machine (see the module docstring).
    Nothing is written."""
    workers = workers or Workers()
    calibrator = calibrator or Calibrator()
    base = rss_bytes()
    if workers.local:  # as run_study refuses them, before anything
        for cell in planned(study, scale, overrides, out)[1]:
            check_fits([cell.config])
            if cell.config.train.eval_video:
                require_video_writer("train.eval_video")
    study_dir, cells = planned(study, scale, overrides, out)
    spec = study.at(scale)[2]
    units, _ = plan_trainings(study_dir, cells, pack, pack_max, workers.slots, workers.slot_bytes)
    states = {c.id: cell_state(study_dir / "cells" / c.id) for c in cells}
    todo = [u for u in units if any(states[c.id] != "done" for c in u)]
    done_steps = _steps_done(study_dir, cells)
    slowdown = 1.0
    if workers.cores:
        slowdown = max(1.0, workers.slots * threads / workers.cores)
    pricer = _Pricer(calibrator, spec, slowdown)
    trainings = [
        _price(unit, study_dir, states, done_steps, calibrator, pricer, slowdown, base)
        for unit in todo
    ]
    durations = [t.seconds for t in trainings]
    slots = schedule(durations, workers.slots)
    slots_most = schedule([t.most_seconds for t in trainings], workers.slots)
    for t, s, m in zip(trainings, slots, slots_most, strict=True):
        t.slot, t.slot_most = s, m
    peaks = [t.peak_bytes for t in trainings]
    if workers.local:
        peak = max(peaks, default=base)
    elif _remote(workers):  # a remote cluster's workers: the largest training's
        peak = max(peaks, default=base)
    else:  # the driver, and every worker with its base or its training
        peak = base + peak_at_once(slots, peaks, base, workers.slots)
    device = cells[0].config.train.device
    est = StudyEstimate(
        name=study_dir.name,
        study_dir=study_dir,
        cells=len(cells),
        trainings=trainings,
        workers=workers,
        threads=threads,
        device=device,
        slowdown=slowdown,
        wall_s=max((s.end for s in slots), default=0.0),
        wall_most_s=max((s.end for s in slots_most), default=0.0),
        peak_bytes=peak,
        base_bytes=base,
        calibration_s=calibrator.spent,
        trainings_calibrated=len(calibrator.trainings),
        tests_calibrated=len(calibrator.tests),
        cache_hits=calibrator.hits,
        done=[c.id for c in cells if states[c.id] == "done"],
    )
    est.notes = _notes(est)
    return est


def _steps_done(study_dir: Path, cells: list[Cell]) -> dict[str, int]:
    """Env steps each unfinished cell's training has done (its checkpoint's), by cell id."""
    if not study_dir.is_dir():
        return {}
    rows = study_status(study_dir, cells)
    return {r["cell"]: int(r["env_steps"]) for r in rows if r["state"] != "done"}


def _price(
    unit: Unit,
    study_dir: Path,
    states: dict[str, str],
    done_steps: dict[str, int],
    calibrator: Calibrator,
    pricer: _Pricer,
    slowdown: float,
    base: int,
) -> TrainingEstimate:
    """One training's prediction: its cells' steps, its seconds of training and tests, its
    peak memory."""
    cfg = unit[0].config
    tc = cfg.train
    runs = sum(c.config.train.runs for c in unit)
    home = study_dir / "cells"
    training = [c for c in unit if not (home / c.id / SUMMARY).is_file()]
    cal, cached = calibrator.training([c.config for c in training]) if training else (None, False)
    lengths = dict(zip([c.id for c in training], cal.lengths if cal else (), strict=True))
    endings_of = dict(zip([c.id for c in training], cal.endings if cal else (), strict=True))
    cells = []
    for c in unit:
        if c.id not in lengths:  # trained already: only its tests are left
            cells.append(CellEstimate(c.id, 0, 0, "trained", 0.0, state=states[c.id]))
            continue
        limit = episode_env(c.config).max_steps
        seen = lengths[c.id]
        length = limit if seen is None else min(seen, limit)
        steps, most, basis = cell_steps(c.config, length)
        endings = endings_of[c.id]
        cells.append(CellEstimate(c.id, steps, most, basis, length, endings, state=states[c.id]))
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
        parts = sum(sum(memory_parts(c.config).values()) * c.config.train.runs for c in training)
        peak = base + parts + cal.growth_bytes
    eval_s = 0.0
    for c, e in zip(unit, cells, strict=True):
        if c.id in lengths:  # the end of its training: hooks, greedy test, picture
            ct = c.config.train
            episodes = min(ct.episodes, e.steps / max(e.length, 1.0))
            calls = int(episodes // ct.eval_every) if ct.eval_every else 0
            extra = pricer.hooks(c.config, calls) + slowdown * _picture(calibrator, c.config)
            train_s, train_most = train_s + extra, train_most + extra
            greedy_s, grown = pricer.greedy(c.config, ct.device)
            e.eval_s += greedy_s
            peak = max(peak, base + grown)
        if not (home / c.id / EVAL / f"{EVAL_TABLE}.json").is_file():
            seconds, grown = pricer.evaluation(c.config)
            e.eval_s += seconds
            peak = max(peak, base + grown)
        eval_s += e.eval_s
    costs = [cell_cost(c) if c.id in lengths else 0 for c in unit]
    for e, cost in zip(cells, costs, strict=True):
        e.train_s = train_s * cost / max(sum(costs), 1)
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
        checkpoints=(steps - resumes_at) // tc.checkpoint_every
        if cal and tc.checkpoint_every
        else 0,
    )


def _picture(calibrator: Calibrator, cfg: ExperimentConfig) -> float:
    """Seconds to draw a cell's trajectory picture, on a box trace of a test calibration."""
    env_cfg, tc = greedy_env(cfg), cfg.train
    t = calibrator.test(cfg.task, env_cfg, tc.runs, cfg.n_agents, tc.hidden, 0.0, tc.device)
    return calibrator.picture(cfg, t.poses)


# --------------------------------------------------------------------------------------------
# The table
# --------------------------------------------------------------------------------------------


def _mb(n: float) -> str:
    return f"{n / 2**20:,.0f}"


def _duration(seconds: float) -> str:
    """``7.4 s``, ``74 s``, ``12.3 min`` or ``2.4 h``."""
    if seconds < 10:
        return f"{seconds:.1f} s"
    if seconds < 600:
        return f"{seconds:,.0f} s"
    if seconds < 3 * 3600:
        return f"{seconds / 60:,.1f} min"
    return f"{seconds / 3600:,.1f} h"


def _ended(endings: dict[str, float]) -> str:
    """``70% collision, 30% time limit``: how a cell's calibration episodes ended."""
    if not endings:
        return "none ended"
    parts = [f"{share:.0%} {name}" for name, share in endings.items() if share > 0]
    return ", ".join(parts)


def _slowest(t: TrainingEstimate) -> CellEstimate:
    """The cell that sets a training's steps (the most)."""
    return max(t.cells, key=lambda e: e.steps)


def _notes(est: StudyEstimate) -> list[str]:
    """What the figures rest on, for the study at hand."""
    notes = []
    marks = {e.mark for t in est.trainings for e in t.cells}
    steps = []
    if "=" in marks:
        steps.append("'=' the env-step budget (train.env_steps), exact")
    if marks & {"~", "≥", "≤"}:
        steps.append(
            ("otherwise " if steps else "")
            + "train.episodes × the mean episode length of the calibration's first, "
            "nearly random episodes (ε at its start), at most × the time limit ('at most'): "
            f"'≥' a lower bound where over {MOSTLY:.0%} of them ended in collisions (trained "
            "teams avoid them), '≤' an upper one where they ran to the time limit, '~' a rough "
            "figure either way where they ended both ways (trained teams also finish sooner)"
        )
    if steps:
        notes.append(
            "env steps/run: "
            + "; ".join(steps)
            + ". A pack trains until its slowest cell ends; a cell's mean run is counted, not "
            "its slowest."
        )
    notes.append(
        f"s/step: acting + update ÷ train.learn_every after train.learning_starts (the "
        f"trainer's schedule), from up to {CALIBRATION_STEPS} timed env steps with an update "
        f"each (at most {CALIBRATION_SECONDS:g} s) after the memories held a mini-batch, "
        f"eager, {est.threads} torch thread(s), {est.device}."
    )
    compiled = [t for t in est.trainings if t.compiled]
    if compiled:
        factors = sorted({f"{compiled_speedup(t.task, t.runs, est.device):.2f}" for t in compiled})
        notes.append(
            "compiled trainings (train.compile) were calibrated eagerly (a compile takes tens of "
            f"seconds a shape): step time ÷ {', '.join(factors)}, sosrl bench's compiled "
            f"speed-up at their runs (docs/performance.md), + {COMPILE_SECONDS:g} s of "
            "compilation each."
        )
    workers = est.workers
    if workers.slots > 1 or not workers.local:
        text = (
            "wall time: the trainings handed out in the runner's order (largest first by "
            f"cost) to the first free of {workers.slots} workers (simulated)"
        )
        if est.slowdown > 1:
            text += (
                f"; {workers.slots} workers × {est.threads} thread(s) share {workers.cores} "
                f"cores: every time × {est.slowdown:.2f}"
            )
        if _remote(workers):
            text += "; timed on this machine: the cluster's workers may be faster or slower"
        else:
            low, high = (_duration(est.wall_s * f) for f in SIDE_BY_SIDE)
            text += (
                "; trainings side by side also share caches and memory bandwidth, not counted "
                f"here: {SIDE_BY_SIDE[0]}–{SIDE_BY_SIDE[1]}× slower, as measured on a 2-core VM "
                f"(docs/cluster.md), would make it {low}–{high}"
            )
        notes.append(text + ".")
    notes.append(
        "eval s: the greedy test ending the training and the study's tests (noise levels × "
        "team sizes × network sets × episodes, in transfer_test's batches), each batch counted "
        "at its step cap with min(eval.sets, runs) sets: an upper bound (a batch ends with its "
        "slowest episode; box-pushing tests only the runs that passed their greedy test)."
    )
    notes.append(
        f"peak MB: this process's RSS before the calibration ({_mb(est.base_bytes)} MB) + the "
        "memory estimate that sizes packs (replay memories twice, for checkpoints; networks, "
        "gradients and Adam; episode log) + the calibration's RSS growth beyond it; the tests' "
        "from their calibration"
        + (
            "; every worker process counted at that base too."
            if not workers.local and not _remote(workers)
            else "."
        )
    )
    if workers.slot_bytes:
        over = [str(i) for i, t in enumerate(est.trainings, 1) if t.peak_bytes > workers.slot_bytes]
        if over:
            notes.append(
                f"warning: training {', '.join(over)} would exceed a worker's memory limit "
                f"({_mb(workers.slot_bytes)} MB): Dask may stop it (give the workers more "
                "memory, or fewer runs a cell)."
            )
    if not est.device.startswith("cpu"):
        notes.append(
            f"on {est.device}, peak MB adds the memory estimate, which lies on the device "
            "(replay memories, networks), to this process's RSS; the CUDA path's figures were "
            "never checked against a run."
        )
    if any(t.resumes_at for t in est.trainings):
        notes.append("a training with a checkpoint is counted from its step there.")
    writes = sum(t.checkpoints for t in est.trainings)
    notes.append(
        "left out: the start of the process"
        + (" and of the Dask cluster" if not workers.local else "")
        + ", TensorBoard's writes, checkpoint writes (train.checkpoint_every"
        + (f"; {writes:,} in all here" if writes else "")
        + ") and episode videos."
    )
    return notes


def format_estimate(est: StudyEstimate) -> str:
    """The estimate as the table ``sosrl study --estimate`` prints."""
    workers = est.workers
    n = len(est.trainings)
    head = (
        f"estimate for {est.name}: {est.cells} cells, {n} training{'s' * (n != 1)} to run "
        f"{workers.label}; nothing is written"
    )
    lines = [head]
    if est.done:
        lines.append(f"done already (nothing to do): {', '.join(est.done)}")
    if not est.trainings:
        lines.append("nothing left to train or evaluate")
        return "\n".join(lines)
    parallel = workers.slots > 1
    width = max(len("training"), *(len(t.name) for t in est.trainings))
    header = (
        f"{'#':>3}  {'training':<{width}}  {'cells':>5}  {'runs':>5}  {'N':>3}  "
        f"{'env steps/run':>14}  {'s/step':>8}  {'train s':>9}  {'eval s':>8}  {'peak MB':>8}"
    )
    if parallel:
        header += f"  {'worker':>6}  {'start s':>8}"
    lines += ["", header]
    for i, t in enumerate(est.trainings, 1):
        steps = f"{_slowest(t).mark}{t.steps:,}" if t.steps else "trained"
        if t.cached:
            steps += "*"
        row = (
            f"{i:>3}  {t.name:<{width}}  {len(t.cells):>5}  {t.runs:>5}  {t.agents:>3}  "
            f"{steps:>14}  {t.seconds_per_step:>8.4f}  {t.train_s:>9,.1f}  {t.eval_s:>8,.1f}  "
            f"{_mb(t.peak_bytes):>8}"
        )
        if parallel and t.slot is not None:
            row += f"  {t.slot.worker + 1:>6}  {t.slot.start:>8,.0f}"
        lines.append(row)
    cell_width = max(len("cell"), *(len(e.id) for t in est.trainings for e in t.cells))
    lines += [
        "",
        f"{'cell':<{cell_width}}  {'training':>8}  {'env steps/run':>14}  {'at most':>9}  "
        f"{'episode':>7}  {'train s':>9}  {'eval s':>8}  calibration episodes ended by",
    ]
    for i, t in enumerate(est.trainings, 1):
        for e in t.cells:
            trained = e.basis == "trained"
            steps = "trained" if trained else f"{e.mark}{e.steps:,}"
            most = "-" if trained else f"{e.steps_most:,}"
            length = "-" if trained else f"{e.length:.1f}"
            ended = "" if trained else _ended(e.endings)
            lines.append(
                f"{e.id:<{cell_width}}  {i:>8}  {steps:>14}  {most:>9}  {length:>7}  "
                f"{e.train_s:>9,.1f}  {e.eval_s:>8,.1f}  {ended}"
            )
    most = ""
    if est.wall_most_s > est.wall_s * 1.01:
        most = f" (up to {_duration(est.wall_most_s)} with every episode to its time limit)"
    shared = " (* shares another training's)" if any(t.cached for t in est.trainings) else ""
    memory = f"peak memory about {_mb(est.peak_bytes)} MB"
    if _remote(workers):  # what one worker needs, not a sum over hosts
        memory = f"peak memory about {_mb(est.peak_bytes)} MB on a worker"
    lines += [
        "",
        f"study: about {_duration(est.wall_s)} of wall time{most}, {memory}",
        f"calibration: {est.trainings_calibrated} training(s){shared} and "
        f"{est.tests_calibrated} test batch shape(s) in {est.calibration_s:,.1f} s",
        "",
        *(f"- {note}" for note in est.notes),
    ]
    return "\n".join(lines)
