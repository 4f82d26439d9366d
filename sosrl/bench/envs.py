"""Environment throughput: the TorchRL env against the bare arithmetic it wraps.

For each world count the env is stepped the way a collector steps it
(``step_and_maybe_reset`` with random actions) and, beside it, the same pure functions are called
on plain tensors with the same partial resets but no TensorDict or spec machinery. The ratio says
what the ``EnvBase`` shell costs. Figures are env-steps per second summed over worlds.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np
import torch

from sosrl.envs.box_pushing import BoxPushingConfig, BoxPushingEnv
from sosrl.envs.box_pushing.contact import contact_along
from sosrl.envs.box_pushing.dynamics import BoxPushingParams, step_motion
from sosrl.envs.box_pushing.observation import observe
from sosrl.envs.box_pushing.reward import BoxPushingRewards, reward_and_end
from sosrl.envs.self_assembly import SelfAssemblyEnv
from sosrl.envs.self_assembly.dynamics import (
    apply_pushes,
    contacts,
    first_contact,
    free_motion,
    pose_at,
)
from sosrl.envs.self_assembly.observation import observe as sa_observe
from sosrl.envs.self_assembly.pymunk_backend import PymunkWorlds
from sosrl.envs.step import N_ACTIONS

ACTION_POOL = 16
"""Random action batches drawn before timing and cycled, so that drawing them is not timed."""


@dataclass
class EnvBenchResult:
    """One row of the env benchmark."""

    name: str
    kind: str
    num_envs: int
    agents: int
    device: str
    env_steps_per_s: float
    bare_steps_per_s: float
    overhead: float
    """Bare throughput over env throughput (1.0 = the shell costs nothing)."""

    def to_json(self) -> dict:
        # Every row of `sosrl bench --json` names runs and run-steps/s; for an env row a "run"
        # is a world and a run-step an env step without any learning.
        return {**asdict(self), "runs": self.num_envs, "run_steps_per_s": self.env_steps_per_s}


def sync(device: str) -> None:
    """Wait for the device's queued work (CUDA), so that a timer sees it done."""
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def seconds_per_call(
    step: Callable[[int], None], min_time: float, device: str, warmup: int, check_every: int = 10
) -> float:
    """Seconds per call of ``step(i)`` after ``warmup`` calls, timed for at least ``min_time``:
    the clock is read (the device synced first) every ``check_every`` calls. ``i`` counts the
    calls, from 0 in the warm-up and again in the timed ones. Every benchmark's timer."""
    for i in range(warmup):
        step(i)
    sync(device)
    n, start = 0, time.perf_counter()
    while True:
        step(n)
        n += 1
        if n % check_every == 0:
            sync(device)
            elapsed = time.perf_counter() - start
            if elapsed >= min_time:
                return elapsed / n


def _rate(step: Callable[[int], None], num_envs: int, min_time: float, device: str) -> float:
    """Env-steps per second of ``step(i)``, timed for at least ``min_time`` s after a warm-up."""
    return num_envs / seconds_per_call(step, min_time, device, warmup=3, check_every=8)


def _action_pool(num_envs: int, n_agents: int, device: str, seed: int) -> list[torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    return [
        torch.randint(N_ACTIONS, (num_envs, n_agents), generator=gen).to(device)
        for _ in range(ACTION_POOL)
    ]


def _env_rate(env, actions: list[torch.Tensor], min_time: float, device: str) -> float:
    """Env-steps/s of ``env`` stepped as a collector does, cycling ``actions``."""
    holder = {"td": env.reset()}

    def env_step(i: int) -> None:
        data = holder["td"]
        data.set(("agents", "action"), actions[i % ACTION_POOL])
        _, holder["td"] = env.step_and_maybe_reset(data)

    return _rate(env_step, env.num_envs, min_time, device)


def _result(name: str, env, device: str, env_rate: float, bare_rate: float) -> EnvBenchResult:
    return EnvBenchResult(
        name=name,
        kind="env",
        num_envs=env.num_envs,
        agents=env.n_agents,
        device=device,
        env_steps_per_s=env_rate,
        bare_steps_per_s=bare_rate,
        overhead=bare_rate / env_rate,
    )


def _bare_box_pushing(
    cfg: BoxPushingConfig, params: BoxPushingParams, actions: list[torch.Tensor]
) -> Callable[[int], None]:
    """The box-pushing step and partial reset on plain tensors."""
    e = actions[0].shape[0]
    rewards = BoxPushingRewards.of([cfg] * e, params.goal.device, params.goal.dtype)
    state = {
        "pose": params.start_pose.expand(e, 3).clone(),
        "steps": torch.zeros(e, dtype=torch.long, device=params.goal.device),
    }

    def step(i: int) -> None:
        pose = state["pose"]
        path = step_motion(params, pose, actions[i % ACTION_POOL])
        collided, reached = contact_along(params, path)
        end = path.end()
        steps = state["steps"] + 1
        result = reward_and_end(rewards, params, pose, end, collided, reached, steps)
        observe(params, end, cfg.sensor_range, cfg.distance_input)
        done = result.terminated | result.truncated
        state["pose"] = torch.where(done[:, None], params.start_pose, end)
        state["steps"] = torch.where(done, 0, steps)

    return step


def bench_box_pushing(
    num_envs: int,
    n_agents: int = 5,
    device: str = "cpu",
    min_time: float = 1.0,
    seed: int = 0,
    compile: bool = False,
) -> EnvBenchResult:
    """Throughput of :class:`~sosrl.envs.BoxPushingEnv` with random actions (``compile``: the
    env built with ``compile_step=True``; "bare" stays the eager arithmetic)."""
    actions = _action_pool(num_envs, n_agents, device, seed)
    env = BoxPushingEnv(num_envs, n_agents, device=device, seed=seed, compile_step=compile)
    env_rate = _env_rate(env, actions, min_time, device)
    bare = _bare_box_pushing(env.config, env.params, actions)
    name = "box_pushing_compiled" if compile else "box_pushing"
    return _result(name, env, device, env_rate, _rate(bare, num_envs, min_time, device))


def bench_self_assembly(
    num_envs: int,
    n_agents: int = 5,
    device: str = "cpu",
    min_time: float = 1.0,
    seed: int = 0,
    backend: str = "torch",
    compile: bool = False,
) -> EnvBenchResult:
    """Throughput of :class:`~sosrl.envs.SelfAssemblyEnv` with random actions; "bare" is the
    physics, observation and reward on plain tensors (torch twin) or the pymunk step alone."""
    if backend == "pymunk":
        device = "cpu"
    actions = _action_pool(num_envs, n_agents, device, seed)
    env = SelfAssemblyEnv(
        num_envs, n_agents, backend=backend, device=device, seed=seed, compile_step=compile
    )
    env_rate = _env_rate(env, actions, min_time, device)
    p, cfg = env.params, env.config
    state = {
        "pose": p.start_pose.expand(num_envs, 3).clone(),
        "vel": torch.zeros(num_envs, 3, dtype=env.dtype, device=env.device),
    }
    numpy_actions = [a.cpu().numpy() for a in actions]
    worlds = None
    if backend == "pymunk":  # pymunk's step alone, in worlds of the bench's own at the start
        worlds = PymunkWorlds(cfg, num_envs, n_agents)
        start = p.start_pose.expand(num_envs, 3).double().numpy()
        worlds.set_state(np.arange(num_envs), start, np.zeros_like(start))

    def bare(i: int) -> None:
        if worlds is not None:
            worlds.step(numpy_actions[i % ACTION_POOL])
            return
        vel = apply_pushes(p, state["pose"], state["vel"], actions[i % ACTION_POOL])
        path = free_motion(p, state["pose"], vel)
        index, wall, target = first_contact(*contacts(p, path))
        pose = pose_at(path, index)
        sa_observe(p, pose, vel, cfg.sensor_range, cfg.velocity_scale)
        done = (wall | target)[:, None]
        state["pose"] = torch.where(done, p.start_pose, pose)
        state["vel"] = torch.where(done, 0.0, vel)

    bare_rate = _rate(bare, num_envs, min_time, device)
    name = f"self_assembly_{backend}" + ("_compiled" if compile else "")
    return _result(name, env, device, env_rate, bare_rate)


def _self_assembly_pymunk(num_envs: int, n_agents: int = 5, **kw) -> EnvBenchResult:
    return bench_self_assembly(num_envs, n_agents, backend="pymunk", **kw)


COMPILABLE = ("box_pushing", "self_assembly_torch")
"""The env benches that take ``compile=True`` (pymunk's step is not torch arithmetic)."""

ENV_BENCHES: dict[str, Callable[..., EnvBenchResult]] = {
    "box_pushing": bench_box_pushing,
    "self_assembly_torch": bench_self_assembly,
    "self_assembly_pymunk": _self_assembly_pymunk,
}
