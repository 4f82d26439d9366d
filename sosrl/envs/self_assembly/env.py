"""The T-shape self-assembly task (SPEC §3) as a batched multi-agent TorchRL environment.

Two physics back-ends behind one env: ``"torch"``, the batched twin in
:mod:`~sosrl.envs.self_assembly.dynamics` (CPU or CUDA, all worlds at once), and ``"pymunk"``,
the reference (:mod:`~sosrl.envs.self_assembly.pymunk_backend`, CPU, float64 physics). Both
feed the same observation and reward functions, so their outputs differ only by the physics.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Categorical, Composite, Unbounded

from sosrl.envs.geometry import wrap_angle
from sosrl.envs.outcome import Outcome
from sosrl.envs.self_assembly.config import SelfAssemblyConfig
from sosrl.envs.self_assembly.dynamics import (
    N_ACTIONS,
    SelfAssemblyParams,
    apply_pushes,
    contacts,
    first_contact,
    free_motion,
    pose_at,
)
from sosrl.envs.self_assembly.observation import observe
from sosrl.envs.self_assembly.reward import COMPONENTS, reward_and_end
from sosrl.envs.worlds import WorldsEnv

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
    ):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if isinstance(n_agents, bool) or not isinstance(n_agents, int) or n_agents < 1:
            raise ValueError(f"n_agents must be an integer >= 1, got {n_agents!r}")
        self.config = config if config is not None else SelfAssemblyConfig()
        backend = self.config.backend if backend is None else backend
        if backend not in ("torch", "pymunk"):
            raise ValueError(f"backend must be 'torch' or 'pymunk', got {backend!r}")
        if backend == "pymunk" and torch.device(device).type != "cpu":
            raise ValueError(f"the pymunk back-end runs on the CPU, got device {device!r}")
        self.config.validate()
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.num_envs, self.n_agents, self.dtype, self.backend = num_envs, n_agents, dtype, backend
        self.params = SelfAssemblyParams.from_config(self.config, self.device, dtype)
        self.rng = torch.Generator(device=self.device)
        self._make_specs()
        e = num_envs
        self._pose = self.params.start_pose.expand(e, 3).clone()
        self._vel = torch.zeros(e, 3, dtype=dtype, device=self.device)
        self._steps = torch.zeros(e, dtype=torch.long, device=self.device)
        self._region = torch.zeros(e, n_agents, dtype=torch.long, device=self.device)
        self._start_obs = self._observe(self._pose[:1], self._vel[:1])[0]
        self._obs = self._start_obs.expand(e, -1).clone()
        self._components = dict.fromkeys(
            COMPONENTS, torch.zeros(e, dtype=dtype, device=self.device)
        )
        self._worlds = None
        if backend == "pymunk":
            from sosrl.envs.self_assembly.pymunk_backend import PymunkWorlds

            self._worlds = PymunkWorlds(self.config, e)
            self._worlds.set_state(
                np.arange(e), self._pose.double().numpy(), self._vel.double().numpy()
            )
        self.set_seed(seed)

    _state_names = ("pose", "vel", "steps", "region", "obs")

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

    def render(self, world: int = 0, scale: float = 1.0, caption: str | None = None):
        """An RGB frame ``[H, W, 3]`` (uint8) of world ``world``'s current state."""
        from sosrl.envs.self_assembly.render import render_frame

        if not 0 <= world < self.num_envs:
            raise IndexError(f"world must be in [0, {self.num_envs}), got {world}")
        return render_frame(
            self.config,
            self._pose[world].cpu(),
            self._region[world].tolist(),
            self._obs[world, :24].tolist(),
            scale=scale,
            caption=caption,
        )

    def _make_specs(self) -> None:
        e, n, dev, dt = self.num_envs, self.n_agents, self.device, self.dtype
        self.observation_spec = Composite(
            agents=Composite(
                observation=Unbounded((e, n, OBSERVATION_SIZE), device=dev, dtype=dt),
                region=Categorical(N_ACTIONS, (e, n), device=dev, dtype=torch.long),
                shape=(e, n),
            ),
            info=Composite(
                box_pose=Unbounded((e, 3), device=dev, dtype=dt),
                velocity=Unbounded((e, 3), device=dev, dtype=dt),
                step_count=Unbounded((e,), device=dev, dtype=torch.long),
                outcome=Categorical(len(Outcome), (e,), device=dev, dtype=torch.long),
                **{f"reward_{k}": Unbounded((e,), device=dev, dtype=dt) for k in COMPONENTS},
                shape=(e,),
            ),
            shape=(e,),
        )
        self.action_spec = Composite(
            agents=Composite(
                action=Categorical(N_ACTIONS, (e, n), device=dev, dtype=torch.long), shape=(e, n)
            ),
            shape=(e,),
        )
        self.reward_spec = Composite(
            agents=Composite(reward=Unbounded((e, n, 1), device=dev, dtype=dt), shape=(e, n)),
            shape=(e,),
        )
        self.done_spec = Composite(
            done=Categorical(2, (e, 1), device=dev, dtype=torch.bool),
            terminated=Categorical(2, (e, 1), device=dev, dtype=torch.bool),
            truncated=Categorical(2, (e, 1), device=dev, dtype=torch.bool),
            shape=(e,),
        )

    def _observe(self, pose: torch.Tensor, vel: torch.Tensor) -> torch.Tensor:
        cfg = self.config
        return observe(self.params, pose, vel, cfg.sensor_range, cfg.velocity_scale)

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            self.rng.seed()
        else:
            self.rng.manual_seed(int(seed))

    def _output(self, outcome, terminated, truncated, reward) -> TensorDictBase:
        e, n = self.num_envs, self.n_agents
        agents = {
            "observation": self._obs[:, None, :].expand(e, n, OBSERVATION_SIZE),
            "region": self._region.clone(),
        }
        if reward is not None:
            agents["reward"] = reward[:, None, None].expand(e, n, 1)
        info = {f"reward_{k}": v for k, v in self._components.items()}
        info.update(
            box_pose=self._pose.clone(),
            velocity=self._vel.clone(),
            step_count=self._steps.clone(),
            outcome=outcome,
        )
        return TensorDict(
            {
                "agents": TensorDict(agents, batch_size=(e, n), device=self.device),
                "info": TensorDict(info, batch_size=(e,), device=self.device),
                "terminated": terminated[:, None],
                "truncated": truncated[:, None],
                "done": (terminated | truncated)[:, None],
            },
            batch_size=(e,),
            device=self.device,
        )

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        e, n = self.num_envs, self.n_agents
        regions = torch.randint(N_ACTIONS, (e, n), generator=self.rng, device=self.device)
        mask = None if tensordict is None else tensordict.get("_reset", None)
        m = torch.ones(e, dtype=torch.bool, device=self.device) if mask is None else mask.reshape(e)
        self._pose = torch.where(m[:, None], self.params.start_pose, self._pose)
        self._vel = torch.where(m[:, None], 0.0, self._vel)
        self._steps = torch.where(m, 0, self._steps)
        self._region = torch.where(m[:, None], regions, self._region)
        self._obs = torch.where(m[:, None], self._start_obs, self._obs)
        self._components = {k: torch.where(m, 0.0, v) for k, v in self._components.items()}
        if self._worlds is not None:
            worlds = m.nonzero().flatten().cpu().numpy()
            self._worlds.set_state(
                worlds, self._pose[m].double().cpu().numpy(), self._vel[m].double().cpu().numpy()
            )
        false = torch.zeros(e, dtype=torch.bool, device=self.device)
        outcome = torch.full((e,), int(Outcome.RUNNING), dtype=torch.long, device=self.device)
        return self._output(outcome, false, false, None)

    def _physics(self, actions: torch.Tensor):
        """Pose where the step ended, velocity, and the wall / target contact flags."""
        if self._worlds is None:
            vel = apply_pushes(self.params, self._pose, self._vel, actions)
            path = free_motion(self.params, self._pose, vel)
            index, wall, target = first_contact(*contacts(self.params, path))
            return pose_at(path, index), vel, wall, target
        pose, vel, wall, target = self._worlds.step(actions.cpu().numpy())

        def t(x):
            return torch.as_tensor(x, device=self.device)

        return t(pose).to(self.dtype), t(vel).to(self.dtype), t(wall), t(target)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get(("agents", "action"))
        pose_new, vel, wall, target = self._physics(actions)
        pose_new = torch.cat((pose_new[:, :2], wrap_angle(pose_new[:, 2:])), dim=-1)
        self._steps = self._steps + 1
        comps, reward, terminated, truncated, outcome = reward_and_end(
            self.config, self.params, self._pose, pose_new, wall, target, self._steps
        )
        self._pose, self._vel, self._region = pose_new, vel, actions.clone()
        self._obs = self._observe(pose_new, vel)
        self._components = comps
        return self._output(outcome, terminated, truncated, reward)
