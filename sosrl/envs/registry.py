"""The tasks sosrl knows, by name: their config schema and how to build their env."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import torch
from torchrl.envs import EnvBase

from sosrl.config import ConfigError
from sosrl.envs.box_pushing import BoxPushingConfig, BoxPushingEnv
from sosrl.envs.box_pushing.layouts import with_layout, without_layout
from sosrl.envs.box_pushing.render import render_trace as box_pushing_trace
from sosrl.envs.self_assembly import SelfAssemblyConfig, SelfAssemblyEnv
from sosrl.envs.self_assembly.render import render_trace as self_assembly_trace


@dataclass(frozen=True)
class Task:
    """A task: its env-config dataclass, a factory ``(num_envs, n_agents, config, **kw)``, and
    how one test episode is scored (SPEC §4)."""

    name: str
    config_cls: type
    make: Callable[..., EnvBase]
    score: Callable[[Any], torch.Tensor]
    """Episode score 0–100 from an :class:`~sosrl.rollouts.episode.EpisodeResult` (``[W]``)."""
    score_name: str
    transfer_from_successful: bool
    """Whether transfer tests draw network sets from the runs whose greedy test succeeded."""
    render_trace: Callable[..., Any]
    """``(config, poses [T, 3], regions, every, scale, caption) -> [H, W, 3]`` motion trace."""
    state: bool = True
    """Whether the task has a global state for QMIX's mixer (SPEC §1 "Learners"): in both of
    sosrl's tasks every agent observes the moving box's sensor, so the state is that shared
    observation (agent 0's)."""
    test_sets: int = 50
    """Network sets a transfer test draws by default (SPEC §4: 50 for box-pushing, 100 — all
    runs — for self-assembly)."""
    train_defaults: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    """The paper's training values of this task where they differ from ``TrainConfig``'s
    defaults (box-pushing's), for the keys a config leaves out (SPEC §1's table)."""
    env_defaults: Callable[[Any], Any] = field(default=lambda data: data)
    """The ``env`` section's data with the values its named layout gives the keys it leaves
    out (box-pushing's ``env.layout``); the data as it is for a task without layouts."""
    env_saved: Callable[[Any], Any] = field(default=lambda data: data)
    """The inverse: plain ``env`` data without the keys whose values its layout gives (what a
    run's ``config.yaml`` holds)."""


def _box_pushing_score(result: Any) -> torch.Tensor:
    return 100.0 * result.success.float()  # SPEC §4: % of successful episodes


def _self_assembly_score(result: Any) -> torch.Tensor:
    return result.goal_reward  # SPEC §4: R_goal of the episode, 0 when it never touched


TASKS: dict[str, Task] = {
    "box_pushing": Task(
        name="box_pushing",
        config_cls=BoxPushingConfig,
        make=BoxPushingEnv,
        score=_box_pushing_score,
        score_name="success %",
        transfer_from_successful=True,
        render_trace=box_pushing_trace,
        test_sets=50,
        env_defaults=with_layout,
        env_saved=without_layout,
    ),
    "self_assembly": Task(
        name="self_assembly",
        config_cls=SelfAssemblyConfig,
        make=SelfAssemblyEnv,
        score=_self_assembly_score,
        score_name="R_goal",
        transfer_from_successful=False,
        render_trace=self_assembly_trace,
        test_sets=100,
        train_defaults=MappingProxyType(
            {"hidden": (64, 128), "eps_end": 0.01, "eps_steps": 250_000}
        ),
    ),
}


def get_task(name: str) -> Task:
    """The task called ``name``; a clear error listing the known ones otherwise."""
    try:
        return TASKS[name]
    except KeyError:
        raise ConfigError("task", name, f"must be one of {sorted(TASKS)}") from None


def make_env(
    task: str,
    num_envs: int,
    n_agents: int,
    config: Any = None,
    *,
    device: torch.device | str = "cpu",
    seed: int | None = None,
    compile_step: bool = False,
    per_world: Sequence[Any] | None = None,
) -> EnvBase:
    """Build ``num_envs`` worlds of ``task`` with ``n_agents`` agents each (``compile_step``:
    the step's pure arithmetic through ``torch.compile``; ``per_world``: one config per world,
    differing in reward parameters and time limit only)."""
    env = get_task(task).make
    return env(
        num_envs,
        n_agents,
        config,
        device=device,
        seed=seed,
        compile_step=compile_step,
        per_world=per_world,
    )
