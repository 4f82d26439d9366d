"""Where one env step of sosrl's trainer goes: its phases timed, beside the floor.

:func:`breakdown_loop` builds the trainer of a config or a pack (``sosrl bench --breakdown``:
the bench's box-pushing config, as :func:`~sosrl.bench.training.sosrl_loop` does; ``sosrl
study --estimate``: a study's packs), warms it up, and then times every phase of each step
(:data:`PHASES`): inside the ``Collector``, the policy's call, the env's step and its partial
resets are timed by wrapping those methods of this learner's own policy and env; the rest of
the collector's work is what remains of its batch; the phases after collection are marked by
:func:`~sosrl.trainers.loop.step_learner`'s ``clock``. The floor (the bare update arithmetic for
the same networks, :func:`~sosrl.bench.training.floor_loop`) is timed in turns with it, so that
the step and the floor are compared at one machine speed.

What it shows is where a step's time goes beside the bare arithmetic: everything a step spends
outside ``update`` is the price of the collector, the TensorDict modules, the replay buffer and
the episode log.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import torch._dynamo

from sosrl.bench.training import Loop, floor_loop, sync, time_side_by_side
from sosrl.experiment import ExperimentConfig, load_config
from sosrl.trainers.learner import Learner, build_learner
from sosrl.trainers.loop import step_learner
from sosrl.trainers.pack import Pack

PHASES: dict[str, str] = {
    "policy": "the policy's call (QValueActor, PerRunEGreedyModule)",
    "env_step": "the env's step (its TensorDict shell around the pure functions)",
    "env_resets": "partial resets of the worlds that finished",
    "collector": "the rest of the Collector's batch (step_mdp, its buffers)",
    "store": "packing the step and writing it to the replay buffer",
    "bookkeeping": "ε annealing, the episode log, final-network snapshots",
    "draw": "the sampler's draw of mini-batch indices",
    "update": "reading the mini-batch, DQNLoss, backward pass, Adam",
    "target": "the target updater's step",
}


@dataclass
class StepBreakdown:
    """One trainer's step, phase by phase, with the floor timed beside it."""

    name: str
    runs: int
    agents: int
    device: str
    phases_ms: dict[str, float]
    """Mean milliseconds per step of each phase of :data:`PHASES`."""
    step_ms: float
    """Milliseconds per step of the instrumented trainer (its median round)."""
    floor_ms: float
    """Milliseconds per step of the floor (its median round), timed in turns with the step."""

    @property
    def outside_update_ms(self) -> float:
        return sum(ms for phase, ms in self.phases_ms.items() if phase != "update")

    def to_json(self) -> dict:
        return {**asdict(self), "outside_update_ms": self.outside_update_ms}


class PhaseClock:
    """Adds the time since the previous mark to the phase named at each mark.

    ``clock(phase)`` ends ``phase``; on CUDA the device is synchronised first, so that
    asynchronous kernels are counted in the phase that launched them.
    """

    def __init__(self, device: str, now: Callable[[], float] = time.perf_counter):
        self.device, self.now = device, now
        self.steps = 0
        self.totals = dict.fromkeys(PHASES, 0.0)
        self._last = now()

    def __call__(self, phase: str) -> None:
        sync(self.device)
        now = self.now()
        self.totals[phase] += now - self._last
        self._last = now

    def start(self) -> None:
        """Begin a step: what ran since the last mark (another loop's turn) is not counted."""
        sync(self.device)
        self.steps += 1
        self._last = self.now()

    def reset(self) -> None:
        self.steps, self.totals = 0, dict.fromkeys(PHASES, 0.0)

    def mean_ms(self) -> dict[str, float]:
        return {phase: 1e3 * total / max(self.steps, 1) for phase, total in self.totals.items()}


def _timing(method: Callable, clock: PhaseClock, phase: str) -> Callable:
    """``method``, its time counted to ``phase`` and the time before it to ``collector``."""

    def timed(*args, **kwargs):
        clock("collector")
        out = method(*args, **kwargs)
        clock(phase)
        return out

    return timed


@dataclass
class Instrumented:
    """A learner stepped by :attr:`loop`, every phase of its steps timed by :attr:`clock`."""

    loop: Loop
    clock: PhaseClock
    learner: Learner


def breakdown_loop(trained: ExperimentConfig | Pack, warmup: int = 100) -> Instrumented:
    """The trainer of ``trained`` (a config, or a pack of cells), instrumented phase by phase,
    already stepped ``warmup`` times (past the first updates and, compiled, past
    compilation): what ``sosrl bench --breakdown`` times and ``sosrl study --estimate``
    calibrates."""
    learner = build_learner(trained)
    tc = learner.pack.base.train
    clock = PhaseClock(tc.device)
    # Instance attributes shadow the methods for this learner's policy and env only; the
    # Collector and step_and_maybe_reset call them through the instance.
    learner.policy.forward = _timing(learner.policy.forward, clock, "policy")
    learner.env.step = _timing(learner.env.step, clock, "env_step")
    learner.env.maybe_reset = _timing(learner.env.maybe_reset, clock, "env_resets")

    def step() -> None:
        clock.start()
        step_learner(learner, clock)

    for _ in range(warmup):
        step()
    clock.reset()
    name = "sosrl_compiled" if tc.compile else "sosrl"
    runs = learner.pack.runs
    loop = Loop(name, runs, step, warmup=0, close=learner.collector.shutdown)
    return Instrumented(loop, clock, learner)


def bench_breakdown(
    runs: int, agents: int = 5, device: str = "cpu", min_time: float = 2.0, compile: bool = False
) -> StepBreakdown:
    """:func:`breakdown_loop` and the floor (compiled alike), timed in turns for ``min_time``
    seconds each."""
    if compile:  # compiled afresh, as bench_side_by_side does
        torch._dynamo.reset()
    overrides = [f"train.runs={runs}", f"n_agents={agents}", f"train.device={device}"]
    cfg = load_config("box_pushing", [*overrides, f"train.compile={compile}"])
    timed = breakdown_loop(cfg)
    loop, clock = timed.loop, timed.clock
    floor = floor_loop(runs, agents, device, compile=compile)
    try:
        seconds = time_side_by_side([floor, loop], min_time, device)
    finally:
        loop.close()
    return StepBreakdown(
        loop.name,
        runs,
        agents,
        device,
        clock.mean_ms(),
        1e3 * seconds[loop.name],
        1e3 * seconds[floor.name],
    )
