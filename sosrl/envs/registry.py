"""The tasks sosrl knows, by name: their config schema and how to build their env."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import torch
from torchrl.envs import EnvBase

from sosrl.envs.box_pushing import BoxPushingConfig, BoxPushingEnv
from sosrl.envs.self_assembly import SelfAssemblyConfig, SelfAssemblyEnv


@dataclass(frozen=True)
class Task:
    """A task: its env-config dataclass, a factory ``(num_envs, n_agents, config, **kw)``, and
    how one test episode is scored (SPEC §4)."""

    name: str
    config_cls: type
    make: Callable[..., EnvBase]
    score: Callable[[Any], torch.Tensor]
    """Episode score 0–100 from an :class:`~sosrl.evaluation.play.EpisodeResult` (``[W]``)."""
    score_name: str
    transfer_from_successful: bool
    """Whether transfer tests draw network sets from the runs whose greedy test succeeded."""
    render_trace: Callable[..., Any]
    """``(config, poses [T, 3], regions, every, scale, caption) -> [H, W, 3]`` motion trace."""
    test_sets: int = 50
    """Network sets a transfer test draws by default (SPEC §4: 50 for box-pushing, 100 — all
    runs — for self-assembly)."""
    train_defaults: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))
    """The paper's training values of this task where they differ from ``TrainConfig``'s
    defaults (box-pushing's), for the keys a config leaves out (SPEC §1's table)."""


def _box_pushing_score(result: Any) -> torch.Tensor:
    return 100.0 * result.success.float()  # SPEC §4: % of successful episodes


def _box_pushing_trace(*args, **kwargs):
    from sosrl.envs.box_pushing.render import render_trace

    return render_trace(*args, **kwargs)


def _self_assembly_trace(*args, **kwargs):
    from sosrl.envs.self_assembly.render import render_trace

    return render_trace(*args, **kwargs)


def _self_assembly_score(result: Any) -> torch.Tensor:
    return result.goal_reward  # SPEC §4: R_goal of the episode, 0 when it never touched


TASKS: dict[str, Task] = {
    "box_pushing": Task(
        "box_pushing",
        BoxPushingConfig,
        BoxPushingEnv,
        _box_pushing_score,
        "success %",
        True,
        _box_pushing_trace,
        50,
    ),
    "self_assembly": Task(
        "self_assembly",
        SelfAssemblyConfig,
        SelfAssemblyEnv,
        _self_assembly_score,
        "R_goal",
        False,
        _self_assembly_trace,
        100,
        MappingProxyType({"hidden": (64, 128), "eps_end": 0.01, "eps_steps": 250_000}),
    ),
}


def get_task(name: str) -> Task:
    """The task called ``name``; a clear error listing the known ones otherwise."""
    try:
        return TASKS[name]
    except KeyError:
        raise ValueError(f"unknown task {name!r}; known tasks: {sorted(TASKS)}") from None


def make_env(
    task: str,
    num_envs: int,
    n_agents: int,
    config: Any = None,
    *,
    device: torch.device | str = "cpu",
    seed: int | None = None,
    compile_step: bool = False,
) -> EnvBase:
    """Build ``num_envs`` worlds of ``task`` with ``n_agents`` agents each (``compile_step``:
    the step's pure arithmetic through ``torch.compile``)."""
    env = get_task(task).make
    return env(num_envs, n_agents, config, device=device, seed=seed, compile_step=compile_step)
