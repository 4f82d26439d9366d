"""Training throughput: sosrl's many-runs trainer against a stock TorchRL loop and the floor.

All three are measured on box-pushing (SPEC §2) with the paper's networks and batch (SPEC §1),
in "run-steps per second": env steps × runs per second, each run-step including one gradient
step of each of the run's N agents.

* ``stock``: how a TorchRL user would write IQL for one run today — ``MultiAgentMLP`` without
  parameter sharing in a ``QValueActor``, ``EGreedyModule``, ``DQNLoss``, a ``Collector`` with one
  frame per batch, a ``TensorDictReplayBuffer``, one update per env step.
* ``sosrl``: :func:`sosrl.trainers.loop.iteration` over the trainer's own collector, R runs.
* ``sosrl_compiled``: the same with ``train.compile`` (``torch.compile`` of the update).
* ``sosrl_<learner>`` (and ``sosrl_<learner>_compiled``): the same trainer with
  ``train.learner`` set (:data:`LEARNERS`: ``iql``, ``vdn``, ``qmix``, ``shared``), each timed in
  turns with a floor of its own, ``floor_<learner>`` (``floor_<learner>_compiled``): the same
  bare IQL arithmetic as ``floor``, the common yardstick of every learner.
* ``floor``: the bare batched update arithmetic for the same R × N networks — forward, target
  forward, TD target, squared loss, backward and Adam on ready-made tensors, nothing else.
* ``floor_compiled``: the same with its forward and backward pass compiled, as the compiled
  trainer's are: the arithmetic a compiled trainer cannot go below.

At each R the floors and the trainers are timed in turns (:func:`bench_side_by_side`), so that
the ratios of their times are not moved by the drift of a shared machine's speed.
"""

from __future__ import annotations

import dataclasses
import statistics
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import torch
import torch._dynamo
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.modules import EGreedyModule, MultiAgentMLP, QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, ValueEstimators

from sosrl.bench.envs import seconds_per_call, sync
from sosrl.envs.box_pushing import BoxPushingEnv
from sosrl.envs.registry import make_env
from sosrl.envs.step import N_ACTIONS
from sosrl.experiment import load_config
from sosrl.experiment.learners import LEARNERS as REGISTRY
from sosrl.modules.dueling import BatchedDuelingQNet, max_q
from sosrl.trainers.components import MULTI_AGENT_KEYS, compile_with_backward, make_optimizer
from sosrl.trainers.learner import build_learner
from sosrl.trainers.loop import step_learner


@dataclass
class TrainBenchResult:
    """One row of the training benchmark."""

    name: str
    kind: str
    runs: int
    agents: int
    device: str
    run_steps_per_s: float
    ms_per_step: float
    task: str = "box_pushing"

    def to_json(self) -> dict:
        return asdict(self)


@dataclass
class Loop:
    """One benchmarked training loop: ``step()`` is one env step of every run with its
    updates; ``close()`` releases what the loop holds."""

    name: str
    runs: int
    step: Callable[[], None]
    warmup: int
    close: Callable[[], None] = lambda: None


def _timed(step: Callable[[], None], min_time: float, device: str, warmup: int) -> float:
    """Seconds per call of ``step`` after ``warmup`` calls, timed for at least ``min_time``."""
    return seconds_per_call(lambda _: step(), min_time, device, warmup)


def time_side_by_side(
    loops: list[Loop], min_time: float, device: str, rounds: int = 5
) -> dict[str, float]:
    """Seconds per step of each loop, timed in turns: ``rounds`` rounds of ``min_time /
    rounds`` seconds per loop, the order rotating each round, and the median round kept.

    A shared machine's speed drifts by tens of percent within minutes; timing loops one after
    another would let that drift into their ratios, taking turns keeps it out.
    """
    for loop in loops:
        for _ in range(loop.warmup):
            loop.step()
    sync(device)
    per_round: dict[str, list[float]] = {loop.name: [] for loop in loops}
    for r in range(rounds):
        for loop in loops[r % len(loops) :] + loops[: r % len(loops)]:
            per_round[loop.name].append(_timed(loop.step, min_time / rounds, device, warmup=2))
    return {name: statistics.median(times) for name, times in per_round.items()}


def row(
    name: str, runs: int, agents: int, device: str, seconds: float, task: str = "box_pushing"
) -> TrainBenchResult:
    return TrainBenchResult(
        name, "train", runs, agents, device, runs / seconds, seconds * 1e3, task
    )


PAPER_AGENTS = {"box_pushing": 5, "self_assembly": 12}
"""The team sizes the training rows are timed at by default (SPEC §1's networks for each)."""

LEARNERS: tuple[str, ...] = tuple(REGISTRY)
"""The values of ``train.learner`` (SPEC §1 "Learners"), read off the learner registry."""


def row_name(base: str, learner: str | None = None, compile: bool = False) -> str:
    """A training row's name: ``base`` (``sosrl``, ``floor``), then ``_<learner>`` for a row of
    one learner's group (:func:`bench_side_by_side` with ``learner``), then ``_compiled``."""
    return base + (f"_{learner}" if learner else "") + ("_compiled" if compile else "")


def bench_config(
    task: str, runs: int, agents: int, device: str, compile: bool = False, extra: Sequence[str] = ()
):
    """The config a training row times: the task's paper preset at R runs of N agents."""
    overrides = [f"train.runs={runs}", f"n_agents={agents}", f"train.device={device}"]
    return load_config(task, [*overrides, f"train.compile={compile}", *extra])


def stock_loop(agents: int = 5, device: str = "cpu") -> Loop:
    """A stock TorchRL IQL loop for one run (see the module docstring)."""
    torch.manual_seed(0)
    env = BoxPushingEnv(1, agents, device=device, seed=0)
    obs_dim = env.observation_spec["agents", "observation"].shape[-1]
    mlp = MultiAgentMLP(
        n_agent_inputs=obs_dim,
        n_agent_outputs=N_ACTIONS,
        n_agents=agents,
        centralized=False,
        share_params=False,
        depth=1,
        num_cells=16,
        activation_class=torch.nn.ReLU,
        device=device,
    )
    value = TensorDictModule(
        mlp, in_keys=[("agents", "observation")], out_keys=[("agents", "action_value")]
    )
    actor = QValueActor(
        value,
        spec=env.full_action_spec.clone(),
        action_key=("agents", "action"),
        action_value_key=("agents", "action_value"),
        chosen_action_value_key=("agents", "chosen_action_value"),
        action_space="categorical",
    )
    explore = EGreedyModule(
        env.full_action_spec,
        eps_init=1.0,
        eps_end=0.005,
        annealing_num_steps=100_000,
        action_key=("agents", "action"),
    )
    policy = TensorDictSequential(actor, explore)
    loss = DQNLoss(actor, action_space="categorical", delay_value=True)
    loss.set_keys(**MULTI_AGENT_KEYS)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.99)
    target = HardUpdate(loss, value_network_update_interval=199)
    optim = torch.optim.Adam(loss.parameters(), lr=1e-3)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(1000, device=device), batch_size=32)
    collector = Collector(
        env, policy, frames_per_batch=1, total_frames=-1, auto_register_policy_transforms=False
    )
    batches = iter(collector)

    def step() -> None:
        batch = next(batches).reshape(-1)
        nxt = batch.get("next")
        for key in ("done", "terminated"):  # the usual expansion to the agents' reward shape
            nxt.set(("agents", key), nxt.get(key)[:, None].expand(-1, agents, 1))
        buffer.extend(batch)
        explore.step(1)
        if len(buffer) >= 32:
            out = loss(buffer.sample())
            optim.zero_grad()
            out["loss"].backward()
            optim.step()
        target.step()

    return Loop("stock_torchrl", 1, step, warmup=40, close=collector.shutdown)


def sosrl_loop(
    runs: int,
    agents: int = 5,
    device: str = "cpu",
    compile: bool = False,
    task: str = "box_pushing",
    learner: str | None = None,
) -> Loop:
    """sosrl's trainer: one :func:`~sosrl.trainers.loop.iteration` per env step of R runs
    (with ``compile``, ``train.compile=true``; compilation happens in the warm-up). With
    ``learner``, the trainer of ``train.learner=<learner>``, named ``sosrl_<learner>``; without,
    the config's own learner (IQL), named ``sosrl``."""
    extra = [f"train.learner={learner}"] if learner else []
    cfg = bench_config(task, runs, agents, device, compile, extra)
    trainer = build_learner(cfg)

    def step() -> None:
        step_learner(trainer)

    # Warm-up past the first updates (and, compiled, past compilation).
    name = row_name("sosrl", learner, compile)
    return Loop(name, runs, step, warmup=100, close=trainer.collector.shutdown)


def floor_loop(
    runs: int,
    agents: int = 5,
    device: str = "cpu",
    batch: int = 32,
    compile: bool = False,
    features: int = 9,
    hidden: Sequence[int] = (16,),
) -> Loop:
    """The bare update arithmetic for R × N networks (``features`` inputs, ``hidden`` widths:
    box-pushing's by default) on ready-made mini-batches.

    With ``compile``, its forward and backward pass go through ``torch.compile`` as the
    trainer's do with ``train.compile`` (one graph, Adam eager): the floor of a compiled
    trainer, which the compiler lowers too (compilation happens in the warm-up).
    """
    gen = torch.Generator().manual_seed(0)
    net = BatchedDuelingQNet(runs, agents, features, hidden, N_ACTIONS, device=device)
    target = BatchedDuelingQNet(runs, agents, features, hidden, N_ACTIONS, device=device)
    optim = make_optimizer(net, 1e-3)
    shape = (batch, runs, agents)

    def network_major(x: torch.Tensor) -> torch.Tensor:
        # [B, R, N, F] views of [R, N, B, F] storage, as the trainer's replay samples are laid
        # out: the networks read them without a copy, so none is timed here either.
        return x.permute(1, 2, 0, 3).contiguous().permute(2, 0, 1, 3).to(device)

    obs = network_major(torch.rand(*shape, features, generator=gen))
    nxt = network_major(torch.rand(*shape, features, generator=gen))
    action = torch.randint(N_ACTIONS, shape, generator=gen).to(device)
    reward = torch.randn(shape, generator=gen).to(device)
    terminated = (torch.rand(shape, generator=gen) < 0.01).to(device)

    def gradients() -> None:
        with torch.no_grad():
            y = reward + 0.99 * (~terminated) * max_q(target(nxt))[..., 0]
        q = net(obs).gather(-1, action[..., None])[..., 0]
        ((q - y) ** 2).mean(0).sum().backward()

    forward_backward = compile_with_backward(gradients) if compile else gradients

    def step() -> None:
        optim.zero_grad(set_to_none=True)
        forward_backward()
        optim.step()

    return Loop("floor_compiled" if compile else "floor", runs, step, warmup=10)


def _alone(loop: Loop, agents: int, device: str, min_time: float) -> TrainBenchResult:
    try:
        seconds = _timed(loop.step, min_time, device, loop.warmup)
    finally:
        loop.close()
    return row(loop.name, loop.runs, agents, device, seconds)


def bench_stock(agents: int = 5, device: str = "cpu", min_time: float = 2.0) -> TrainBenchResult:
    """Time :func:`stock_loop` alone."""
    return _alone(stock_loop(agents, device), agents, device, min_time)


def bench_side_by_side(
    runs: int,
    agents: int = 5,
    device: str = "cpu",
    min_time: float = 2.0,
    compile: bool = False,
    task: str = "box_pushing",
    learner: str | None = None,
) -> dict[str, TrainBenchResult]:
    """The floor and sosrl's trainer (and, with ``compile``, the compiled floor and trainer) at
    R runs of ``task`` (its paper networks), timed in turns (:func:`time_side_by_side`) so that
    their ratios are measured at one machine speed. ``min_time`` seconds per loop. Keyed by row
    name.

    With ``learner``, the trainer is that of ``train.learner=<learner>`` and the rows are named
    for it (:func:`row_name`: ``sosrl_vdn``, ``floor_vdn``, ``sosrl_vdn_compiled``, ...); the
    floor is the same bare IQL arithmetic whatever the learner, timed in turns with it."""
    if compile:  # compiled afresh, as a training process would, not beside the graphs of
        torch._dynamo.reset()  # other sizes (whose guards would be checked first)
    cfg = bench_config(task, runs, agents, device)
    one_world = make_env(task, 1, agents, cfg.env)  # the sizes, read off the env's specs
    features = one_world.observation_spec["agents", "observation"].shape[-1]
    shapes = {"features": features, "hidden": cfg.train.hidden, "batch": cfg.train.batch_size}
    loops = []
    for compiled in (False, True) if compile else (False,):
        floor = floor_loop(runs, agents, device, compile=compiled, **shapes)
        loops.append(dataclasses.replace(floor, name=row_name("floor", learner, compiled)))
        loops.append(sosrl_loop(runs, agents, device, compiled, task, learner))
    try:
        seconds = time_side_by_side(loops, min_time, device)
    finally:
        for loop in loops:
            loop.close()
    return {name: row(name, runs, agents, device, s, task) for name, s in seconds.items()}
