"""The authors' schedule, per env step: acting alone and the whole schedule, each beside its floor.

The paper's budget (8,000 episodes a run, 100 runs a team size) is trained with
``box_pushing_authors``'s schedule: one update of every network after every ``learn_every``-th
(5th) env step. There, acting — the policy, ε-greedy, the env's step, partial resets, the replay
write and the episode log — is most of an env step, so it is timed apart from the update:

* ``authors_acting``: the trainer's env step (:func:`~sosrl.trainers.loop.step_learner`) with no
  update at all (``train.learn_every`` past the timing; ε still anneals), R runs of N agents,
  collected as the schedule collects them (``learn_every`` env steps a batch);
* ``authors_acting_floor``: the arithmetic of that step on plain tensors, nothing else — the
  networks' forward pass, the ε-greedy choice from ready-made draws, the env's pure step
  (:func:`~sosrl.envs.box_pushing.env.advance`), the reset of the worlds that ended (a ``where``
  over every world) and the packed transition row written into a preallocated storage;
* ``authors_collector``: TorchRL's ``Collector`` alone, stepping the trainer's env with the
  trainer's exploring policy and nothing else (no replay write, no episode log, no update),
  ``learn_every`` env steps a batch (the fewest batches a step of this schedule can be collected
  in without splitting an update period): what any trainer composed around TorchRL's collector
  pays for acting, whatever else it does;
* ``authors_update_floor``: the bare update arithmetic of :func:`~sosrl.bench.training.floor_loop`
  for the preset's networks and mini-batch (per update, not per env step);
* ``authors_schedule``: the trainer's env step under the whole schedule, updates every
  ``learn_every``-th step and target copies included, past the first updates.

With ``compile``, each has a ``_compiled`` twin: the trainer with ``train.compile=true``, the
floors' arithmetic through ``torch.compile``. The schedule's floor per env step is
``acting_floor + update_floor / learn_every`` (:func:`schedule_floor_ms`); with the collector
composing it, ``collector + update_floor / learn_every`` (the ``collector_bound_ms`` that
:func:`print_schedule` reports). All rows of one mode
are timed in turns (:func:`~sosrl.bench.training.time_side_by_side`), so their ratios hold at one
machine speed. The preset's warm-up (``train.learning_starts``) is set to 0 so that the timing
starts after a short warm-up; the schedule that follows it is the preset's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import torch

from sosrl.bench.training import Loop, TrainBenchResult, floor_loop, row, time_side_by_side
from sosrl.envs.box_pushing.env import advance
from sosrl.envs.registry import make_env
from sosrl.envs.step import N_ACTIONS
from sosrl.experiment import ExperimentConfig, load_config
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.trainers.learner import build_learner
from sosrl.trainers.loop import step_learner
from sosrl.trainers.replay import transition_width

PRESET = "box_pushing_authors"
"""The preset whose schedule these rows time."""

KIND = "schedule"
"""The ``kind`` of these rows in a bench JSON file."""

NEVER = 10**9
"""A ``train.learn_every`` no timing reaches: acting alone."""

DRAWS = 64
"""ε-greedy draws the acting floor cycles through (drawn before the timing)."""


def schedule_config(
    runs: int, agents: int, device: str, compile: bool, acting_only: bool = False
) -> ExperimentConfig:
    """:data:`PRESET` at R runs of N agents, its warm-up 0 (and, ``acting_only``, no update)."""
    overrides = [
        f"train.runs={runs}",
        f"n_agents={agents}",
        f"train.device={device}",
        f"train.compile={compile}",
        "train.learning_starts=0",
    ]
    if acting_only:
        overrides.append(f"train.learn_every={NEVER}")
    return load_config(PRESET, overrides)


def trainer_loop(runs: int, agents: int, device: str, compile: bool, acting_only: bool) -> Loop:
    """The trainer's env step of :data:`PRESET` (``authors_acting`` or ``authors_schedule``)."""
    # Acting alone collects as the schedule does, learn_every env steps a batch (its
    # learn_every never reached, any batch keeps the trainer's result).
    trainer = build_learner(
        schedule_config(runs, agents, device, compile, acting_only), collect=learn_every()
    )
    name = schedule_row("acting" if acting_only else "schedule", compile)
    # Past the first updates (the memories hold a mini-batch after batch_size steps) and, with
    # compile, past compilation: a few learn_every periods beyond the batch.
    warmup = trainer.pack.base.train.batch_size + 60
    return Loop(name, runs, lambda: step_learner(trainer), warmup, trainer.collector.shutdown)


def collector_loop(runs: int, agents: int, device: str, compile: bool) -> Loop:
    """TorchRL's ``Collector`` of the trainer's env and exploring policy alone
    (``authors_collector``): one env step of every run a call, collected
    :func:`learn_every` env steps a batch."""
    per_batch = learn_every()
    cfg = schedule_config(runs, agents, device, compile, acting_only=True)
    trainer = build_learner(cfg, collect=per_batch)  # its collector, driven with nothing else
    batches, calls = iter(trainer.collector), [0]

    def step() -> None:  # a batch every per_batch-th call: one env step a call, on average
        if calls[0] % per_batch == 0:
            next(batches)
        calls[0] += 1

    name = schedule_row("collector", compile)
    return Loop(name, runs, step, 60, trainer.collector.shutdown)


class ActingFloor:
    """The arithmetic of one acting step of R worlds of N agents on plain tensors (see the
    module docstring): what an acting step cannot go below. :meth:`step` takes one; the worlds'
    state (``pose`` ``[R, 3]``, ``steps`` ``[R]``, ``obs`` ``[R, F]``) and ``storage``
    ``[DRAWS, R·N, W]`` (step ``t``'s transitions in row ``t % DRAWS``) are plain attributes."""

    def __init__(self, runs: int, agents: int, device: str = "cpu", compile: bool = False):
        cfg = schedule_config(runs, agents, device, compile=False, acting_only=True)
        env = make_env(cfg.task, runs, agents, cfg.env, device=device, seed=0)
        features = env.observation_spec["agents", "observation"].shape[-1]
        self.net = BatchedDuelingQNet(
            runs, agents, features, cfg.train.hidden, N_ACTIONS, device=device
        )
        self.env, self.runs, self.agents, self.features = env, runs, agents, features
        self.name = schedule_row("acting_floor", compile)
        self._act = torch.compile(self.act, dynamic=False) if compile else self.act
        gen = torch.Generator().manual_seed(0)
        self.explores = (torch.rand(DRAWS, runs, agents, generator=gen) < 0.1).to(device)
        self.randoms = torch.randint(N_ACTIONS, (DRAWS, runs, agents), generator=gen).to(device)
        width = transition_width(features)
        self.storage = torch.zeros(DRAWS, runs * agents, width, device=device)
        self.pose = env.params.start_pose.expand(runs, 3).clone()
        self.steps = torch.zeros(runs, dtype=torch.long, device=device)
        self.obs = env._start_obs.expand(runs, -1).clone()
        self.t = 0

    def act(self, pose, steps, obs, explores, random_actions):
        """One step: ε-greedy actions of the networks, the env's pure step, the packed
        transitions ``[R·N, W]`` (as :func:`~sosrl.trainers.replay.transitions` lays them
        out) and the worlds that ended restarted."""
        runs, agents, features, env = self.runs, self.agents, self.features, self.env
        k = runs * agents
        with torch.no_grad():
            seen = obs[:, None, :].expand(runs, agents, features)
            action = torch.where(explores, random_actions, self.net(seen).argmax(-1))  # [R, N]
            steps = steps + 1
            new_pose, result, new_obs = advance(
                env.params, env.config, env.rewards, pose, action, steps
            )
            done = result.terminated | result.truncated  # [R]

            def shared(x: torch.Tensor) -> torch.Tensor:  # [R, ...] -> [R·N, ...]
                return x.reshape(runs, 1, -1).expand(runs, agents, -1).reshape(k, -1)

            ended = (done.to(obs.dtype), result.terminated.to(obs.dtype))
            flags = torch.stack((result.reward, *ended), -1)  # [R, 3]
            actions = action.reshape(k, 1).to(obs.dtype)
            transition = torch.cat((shared(obs), actions, shared(new_obs), shared(flags)), -1)
            pose = torch.where(done[:, None], env.params.start_pose, new_pose)
            steps = torch.where(done, 0, steps)
            obs = torch.where(done[:, None], env._start_obs, new_obs)
        return pose, steps, obs, transition

    def step(self) -> None:
        i = self.t % DRAWS
        self.pose, self.steps, self.obs, transition = self._act(
            self.pose, self.steps, self.obs, self.explores[i], self.randoms[i]
        )
        self.storage[i] = transition
        self.t += 1

    def loop(self) -> Loop:
        return Loop(self.name, self.runs, self.step, warmup=20)


def bench_schedule(
    runs: int, agents: int = 5, device: str = "cpu", min_time: float = 2.0, compile: bool = False
) -> dict[str, TrainBenchResult]:
    """The rows of the module docstring at R runs of N agents, eager (and, with ``compile``,
    compiled: each mode's four loops timed in turns), keyed by row name."""
    results: dict[str, TrainBenchResult] = {}
    for compiled in (False, True) if compile else (False,):
        if compiled:  # compiled afresh, as a training process would
            torch._dynamo.reset()
        cfg = schedule_config(runs, agents, device, compiled)
        features = (
            make_env(cfg.task, 1, agents, cfg.env)
            .observation_spec["agents", "observation"]
            .shape[-1]
        )
        update = floor_loop(
            runs,
            agents,
            device,
            batch=cfg.train.batch_size,
            compile=compiled,
            features=features,
            hidden=cfg.train.hidden,
        )
        update.name = schedule_row("update_floor", compiled)
        loops = [
            ActingFloor(runs, agents, device, compiled).loop(),
            trainer_loop(runs, agents, device, compiled, acting_only=True),
            collector_loop(runs, agents, device, compiled),
            update,
            trainer_loop(runs, agents, device, compiled, acting_only=False),
        ]
        try:
            seconds = time_side_by_side(loops, min_time, device)
        finally:
            for loop in loops:
                loop.close()
        for name, sec in seconds.items():  # not "train" rows: not every step updates
            results[name] = dataclasses.replace(row(name, runs, agents, device, sec), kind=KIND)
    return results


def schedule_floor_ms(rows: dict[str, TrainBenchResult], learn_every: int, compile: bool) -> float:
    """The schedule's floor per env step: the acting floor plus one update floor every
    ``learn_every`` env steps (ms)."""
    acting = rows[schedule_row("acting_floor", compile)].ms_per_step
    return acting + rows[schedule_row("update_floor", compile)].ms_per_step / learn_every


def learn_every() -> int:
    """:data:`PRESET`'s ``train.learn_every``."""
    return load_config(PRESET).train.learn_every


def schedule_row(kind: str, compile: bool) -> str:
    """The name of a row of kind ``kind`` (of :data:`SCHEDULE_ROWS`): ``authors_<kind>``, then
    ``_compiled``."""
    return f"authors_{kind}" + ("_compiled" if compile else "")


SCHEDULE_ROWS: Sequence[str] = ("acting_floor", "acting", "collector", "update_floor", "schedule")
"""The kinds of row :func:`bench_schedule` times, in the order it lists them."""


def print_schedule(
    timed: dict[str, TrainBenchResult], runs: int, compile: bool
) -> list[dict[str, float | bool | int]]:
    """Print :func:`bench_schedule`'s rows as milliseconds per env step, acting and the
    schedule each beside its floor, and return them per mode (``sosrl bench``'s
    ``schedule``)."""
    every = learn_every()
    print(f"\nthe authors' schedule (an update every {every} env steps), R = {runs}, ms/env step")
    modes = (False, True) if compile else (False,)
    labels = ["compiled" if c else "eager" for c in modes]
    print(f"{'':<30}" + "".join(f"{label:>12}" for label in labels))
    ms = {kind: [timed[schedule_row(kind, c)].ms_per_step for c in modes] for kind in SCHEDULE_ROWS}
    floors = [schedule_floor_ms(timed, every, c) for c in modes]
    bounds = [
        collector + update / every
        for collector, update in zip(ms["collector"], ms["update_floor"], strict=True)
    ]
    for text, values in (
        ("acting", ms["acting"]),
        ("  its floor", ms["acting_floor"]),
        ("  TorchRL's collector alone", ms["collector"]),
        ("an update (per update)", ms["update_floor"]),
        ("the schedule", ms["schedule"]),
        (f"  its floor (acting + update/{every})", floors),
        (f"  with the collector (+ update/{every})", bounds),
    ):
        print(f"{text:<30}" + "".join(f"{v:>12.2f}" for v in values))
    return [
        {
            "compiled": c,
            "learn_every": every,
            "acting_ms": ms["acting"][i],
            "acting_floor_ms": ms["acting_floor"][i],
            "collector_ms": ms["collector"][i],
            "update_floor_ms": ms["update_floor"][i],
            "schedule_ms": ms["schedule"][i],
            "schedule_floor_ms": floors[i],
            "collector_bound_ms": bounds[i],
        }
        for i, c in enumerate(modes)
    ]
