"""The T-shape self-assembly task (SPEC §3) as a batched multi-agent TorchRL environment.

Two physics back-ends behind one env: ``"torch"``, the batched twin in
:mod:`~sosrl.envs.self_assembly.dynamics` (CPU or CUDA, all worlds at once), and ``"pymunk"``,
the reference (:mod:`~sosrl.envs.self_assembly.pymunk_backend`, CPU, float64 physics). Both
feed the same observation and reward functions, so their outputs differ only by the physics.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Literal

import numpy as np
import torch
from tensordict import TensorDictBase

from sosrl.envs.geometry import wrap_angle
from sosrl.envs.self_assembly.config import SelfAssemblyConfig
from sosrl.envs.self_assembly.dynamics import (
    SelfAssemblyParams,
    apply_pushes,
    contacts,
    first_contact,
    free_motion,
    pose_at,
)
from sosrl.envs.self_assembly.observation import N_SECTORS, alpha_beta, observe
from sosrl.envs.self_assembly.pymunk_backend import PymunkWorlds
from sosrl.envs.self_assembly.render import render_frame
from sosrl.envs.self_assembly.reward import COMPONENTS, SelfAssemblyRewards, reward_and_end
from sosrl.envs.step import StepResult
from sosrl.envs.worlds import WorldsEnv, check_sizes, world_configs

OBSERVATION_SIZE = 29


class SelfAssemblyEnv(WorldsEnv):
    """``num_envs`` independent self-assembly worlds of ``n_agents`` agents each.

    Keys (``E = num_envs``, ``N = n_agents``): ``("agents", "observation")`` ``[E, N, 29]``
    (24 sectors: 0 nothing, 1 wall, −1 target; α/π, β/π, ω, vx/100, vy/100),
    ``("agents", "action")`` ``[E, N]`` (six pushes), ``("agents", "reward")`` ``[E, N, 1]``,
    ``("agents", "region")``, ``done`` / ``terminated`` / ``truncated`` ``[E, 1]``,
    ``("info", "box_pose")`` ``[E, 3]``, ``("info", "velocity")`` ``[E, 3]``,
    ``("info", "step_count")``, ``("info", "outcome")`` (success = target contact, collision =
    wall contact, time limit) and the reward terms ``("info", "reward_<term>")``.

    Args:
        backend: ``"torch"`` (the batched twin) or ``"pymunk"`` (the reference, CPU only);
            ``config.backend`` when omitted.
        per_world: one config per world, differing from ``config`` only in the reward
            parameters and the time limit (``SelfAssemblyConfig.PER_WORLD``).
        compile_step: run the step's pure arithmetic (:func:`twin_physics`, :func:`finish_step`)
            through ``torch.compile`` (one-off compilation of some seconds; needs a C++
            compiler on a CPU).
    """

    def __init__(
        self,
        num_envs: int = 1,
        n_agents: int = 1,
        config: SelfAssemblyConfig | None = None,
        *,
        backend: Literal["torch", "pymunk"] | None = None,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
        seed: int | None = None,
        compile_step: bool = False,
        per_world: Sequence[SelfAssemblyConfig] | None = None,
    ):
        check_sizes(num_envs, n_agents, dtype)
        self.config = config if config is not None else SelfAssemblyConfig()
        backend = self.config.backend if backend is None else backend
        if backend not in ("torch", "pymunk"):
            raise ValueError(f"backend must be 'torch' or 'pymunk', got {backend!r}")
        if backend == "pymunk" and torch.device(device).type != "cpu":
            raise ValueError(f"the pymunk back-end runs on the CPU, got device {device!r}")
        self.config.validate()
        worlds = world_configs(self.config, num_envs, per_world)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self._world_configs = worlds
        self._build_options = {"compile_step": compile_step, "backend": backend}
        self.num_envs, self.n_agents, self.dtype, self.backend = num_envs, n_agents, dtype, backend
        self.params = SelfAssemblyParams.from_config(self.config, self.device, dtype, n_agents)
        self.rewards = SelfAssemblyRewards.of(worlds, self.device, dtype)
        self._make_specs(OBSERVATION_SIZE, COMPONENTS, bounded=False)
        e = num_envs
        self._pose = self.params.start_pose.expand(e, 3).clone()
        self._velocity = torch.zeros(e, 3, dtype=dtype, device=self.device)
        self._steps = torch.zeros(e, dtype=torch.long, device=self.device)
        self._region = torch.zeros(e, n_agents, dtype=torch.long, device=self.device)
        self._start_obs = self._observe(self._pose[:1], self._velocity[:1])[0]
        self._obs = self._start_obs.expand(e, -1).clone()
        self._components = dict.fromkeys(
            COMPONENTS, torch.zeros(e, dtype=dtype, device=self.device)
        )
        twin, finish = twin_physics, finish_step
        if compile_step:
            twin, finish = (torch.compile(f, dynamic=False) for f in (twin, finish))
        self._twin = functools.partial(twin, self.params)
        self._finish = functools.partial(finish, self.params, self.config, self.rewards)
        self._worlds = None
        if backend == "pymunk":
            self._worlds = PymunkWorlds(self.config, e, n_agents)
            self._worlds.set_state(
                np.arange(e), self._pose.double().numpy(), self._velocity.double().numpy()
            )
        self.set_seed(seed)

    @property
    def selectable(self) -> bool:
        # pymunk's space keeps more than a checkpoint's poses and velocities (its contacts'
        # warm start): a copy of a world would not step exactly as the world itself.
        return self._worlds is None

    _state_names = ("pose", "velocity", "steps", "region", "obs", "resets")
    _extra_info = ("velocity",)

    def checkpoint_state(self) -> dict:
        state = super().checkpoint_state()
        if self._worlds is not None:  # pymunk's own state, angles unwrapped as pymunk has them
            pose, vel = self._worlds.state()
            state["pymunk"] = {"pose": torch.from_numpy(pose), "vel": torch.from_numpy(vel)}
        return state

    def load_checkpoint_state(self, state: dict) -> None:
        super().load_checkpoint_state(state)
        if self._worlds is not None:
            pm = state["pymunk"]
            self._worlds.set_state(np.arange(self.num_envs), pm["pose"].numpy(), pm["vel"].numpy())

    _frame = staticmethod(render_frame)
    _n_sectors = N_SECTORS

    def _observe(self, pose: torch.Tensor, vel: torch.Tensor, angles=None) -> torch.Tensor:
        cfg = self.config
        return observe(self.params, pose, vel, cfg.sensor_range, cfg.velocity_scale, angles)

    def _reset_worlds(self, mask: torch.Tensor) -> None:
        super()._reset_worlds(mask)
        if self._worlds is not None:  # place the reset worlds' pymunk bodies too
            m = mask.cpu()
            self._worlds.set_state(
                m.nonzero().flatten().numpy(),
                self._pose.cpu()[m].double().numpy(),
                self._velocity.cpu()[m].double().numpy(),
            )

    def _physics(self, actions: torch.Tensor):
        """Pose where the step ended, velocity, and the wall / target contact flags."""
        if self._worlds is None:
            return self._twin(self._pose, self._velocity, actions)
        pose, vel, wall, target = self._worlds.step(actions.cpu().numpy())

        def t(x):
            return torch.as_tensor(x, device=self.device)

        return t(pose).to(self.dtype), t(vel).to(self.dtype), t(wall), t(target)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get(("agents", "action"))
        pose_new, vel, wall, target = self._physics(actions)
        self._steps = self._steps + 1
        pose_new, result, self._obs = self._finish(
            self._pose, pose_new, vel, wall, target, self._steps
        )
        self._pose, self._velocity, self._region = pose_new, vel, actions.clone()
        self._components = result.components
        return self._output(result.outcome, result.terminated, result.truncated, result.reward)


def twin_physics(
    params: SelfAssemblyParams, pose: torch.Tensor, velocity: torch.Tensor, actions: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The torch twin's step (SPEC §3), pure: pushes, free motion, the first contact.

    Returns the pose where the step ended ``[E, 3]``, the velocity ``[E, 3]`` and the wall and
    target contact flags ``[E]``.
    """
    vel = apply_pushes(params, pose, velocity, actions)
    path = free_motion(params, pose, vel)
    index, wall, target = first_contact(*contacts(params, path))
    return pose_at(path, index), vel, wall, target


def finish_step(
    params: SelfAssemblyParams,
    cfg: SelfAssemblyConfig,
    rewards: SelfAssemblyRewards,
    pose_old: torch.Tensor,
    pose_new: torch.Tensor,
    velocity: torch.Tensor,
    wall: torch.Tensor,
    target: torch.Tensor,
    steps_done: torch.Tensor,
) -> tuple[torch.Tensor, StepResult, torch.Tensor]:
    """Everything after the physics, pure and shared by both back-ends (SPEC §3): the pose with
    its heading wrapped ``[E, 3]``, the step's reward and episode end, and the observation
    ``[E, 29]`` there."""
    pose_new = torch.cat((pose_new[:, :2], wrap_angle(pose_new[:, 2:])), dim=-1)
    angles = alpha_beta(params, pose_new)  # shared by the reward and observation
    result = reward_and_end(rewards, params, pose_old, pose_new, wall, target, steps_done, angles)
    obs = observe(params, pose_new, velocity, cfg.sensor_range, cfg.velocity_scale, angles)
    return pose_new, result, obs
