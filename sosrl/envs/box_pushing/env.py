"""The box-pushing task (SPEC §2) as a batched multi-agent TorchRL environment.

:class:`BoxPushingEnv` is a thin shell: it keeps the state tensors of ``num_envs`` independent
worlds and calls the pure functions of :mod:`~sosrl.envs.box_pushing.dynamics`,
:mod:`~sosrl.envs.box_pushing.observation` and :mod:`~sosrl.envs.box_pushing.reward`.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded

from sosrl.envs.box_pushing.config import BoxPushingConfig
from sosrl.envs.box_pushing.dynamics import N_ACTIONS, BoxPushingParams, contact_along, step_motion
from sosrl.envs.box_pushing.observation import observe
from sosrl.envs.box_pushing.reward import COMPONENTS, reward_and_end
from sosrl.envs.geometry import wrap_angle
from sosrl.envs.outcome import Outcome
from sosrl.envs.worlds import WorldsEnv


class BoxPushingEnv(WorldsEnv):
    """``num_envs`` independent box-pushing worlds of ``n_agents`` agents each.

    Keys (``E = num_envs``, ``N = n_agents``, ``F = 9``, or 10 with ``distance_input``):

    * ``("agents", "observation")`` ``[E, N, F]`` float: the box's sensor, shared by all agents.
    * ``("agents", "action")`` ``[E, N]`` long: one of the six pushes (SPEC §2 push table).
    * ``("agents", "reward")`` ``[E, N, 1]``: the team reward, the same for every agent.
    * ``("agents", "region")`` ``[E, N]`` long: the region each agent stands on (last push;
      drawn at random on reset).
    * ``"done"``, ``"terminated"``, ``"truncated"`` ``[E, 1]`` bool: terminated on success or
      collision, truncated at ``max_steps``.
    * ``("info", "box_pose")`` ``[E, 3]`` (x, y, θ in radians); ``("info", "step_count")``
      ``[E]``; ``("info", "outcome")`` ``[E]`` (:class:`~sosrl.envs.outcome.Outcome`);
      ``("info", "reward_<term>")`` ``[E]`` for the weighted terms ``distance``, ``rotation``,
      ``collision``, ``goal``, which sum to the reward.

    Args:
        num_envs: number of independent worlds (the batch size).
        n_agents: team size N >= 1.
        config: task parameters; the spec's defaults when omitted.
        device: where the state lives and the arithmetic runs.
        dtype: floating dtype of state and observations.
        seed: seed of the env's own generator (agent start regions); see :meth:`set_seed`.

    Example:
        >>> env = BoxPushingEnv(num_envs=4, n_agents=3, seed=0)
        >>> td = env.rollout(10)
        >>> td["next", "agents", "reward"].shape
        torch.Size([4, 10, 3, 1])
    """

    def __init__(
        self,
        num_envs: int = 1,
        n_agents: int = 1,
        config: BoxPushingConfig | None = None,
        *,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
        seed: int | None = None,
    ):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        if isinstance(n_agents, bool) or not isinstance(n_agents, int) or n_agents < 1:
            raise ValueError(f"n_agents must be an integer >= 1, got {n_agents!r}")
        if not dtype.is_floating_point:
            raise ValueError(f"dtype must be a floating dtype, got {dtype}")
        self.config = config if config is not None else BoxPushingConfig()
        self.config.validate()
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.num_envs, self.n_agents, self.dtype = num_envs, n_agents, dtype
        self.params = BoxPushingParams.from_config(self.config, self.device, dtype)
        self.rng = torch.Generator(device=self.device)
        self._make_specs()
        self._pose = self.params.start_pose.expand(num_envs, 3).clone()
        self._steps = torch.zeros(num_envs, dtype=torch.long, device=self.device)
        self._region = torch.zeros(num_envs, n_agents, dtype=torch.long, device=self.device)
        # Every world starts from the same pose, so its observation is computed once.
        self._start_obs = self._observe(self.params.start_pose[None])[0]
        self._obs = self._start_obs.expand(num_envs, -1).clone()
        zeros = torch.zeros(num_envs, dtype=dtype, device=self.device)
        self._components = dict.fromkeys(COMPONENTS, zeros)
        self.set_seed(seed)

    def _make_specs(self) -> None:
        e, n, dev = self.num_envs, self.n_agents, self.device
        width = self.config.observation_size
        self.observation_spec = Composite(
            agents=Composite(
                observation=Bounded(-1.0, 1.0, (e, n, width), device=dev, dtype=self.dtype),
                region=Categorical(N_ACTIONS, (e, n), device=dev, dtype=torch.long),
                shape=(e, n),
            ),
            info=Composite(
                box_pose=Unbounded((e, 3), device=dev, dtype=self.dtype),
                step_count=Unbounded((e,), device=dev, dtype=torch.long),
                outcome=Categorical(len(Outcome), (e,), device=dev, dtype=torch.long),
                **{
                    f"reward_{name}": Unbounded((e,), device=dev, dtype=self.dtype)
                    for name in COMPONENTS
                },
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
            agents=Composite(
                reward=Unbounded((e, n, 1), device=dev, dtype=self.dtype), shape=(e, n)
            ),
            shape=(e,),
        )
        self.done_spec = Composite(
            done=Categorical(2, (e, 1), device=dev, dtype=torch.bool),
            terminated=Categorical(2, (e, 1), device=dev, dtype=torch.bool),
            truncated=Categorical(2, (e, 1), device=dev, dtype=torch.bool),
            shape=(e,),
        )

    def _observe(self, pose: torch.Tensor) -> torch.Tensor:
        return observe(self.params, pose, self.config.sensor_range, self.config.distance_input)

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            self.rng.seed()
        else:
            self.rng.manual_seed(int(seed))

    def _output(
        self,
        components: dict[str, torch.Tensor],
        outcome: torch.Tensor,
        terminated: torch.Tensor,
        truncated: torch.Tensor,
        reward: torch.Tensor | None,
    ) -> TensorDictBase:
        e, n = self.num_envs, self.n_agents
        obs = self._obs
        agents = {
            "observation": obs[:, None, :].expand(e, n, obs.shape[-1]),
            "region": self._region,
        }
        if reward is not None:
            agents["reward"] = reward[:, None, None].expand(e, n, 1)
        info = {f"reward_{k}": v for k, v in components.items()}
        # Copies: a caller editing its outputs in place must not move the worlds.
        info.update(box_pose=self._pose.clone(), step_count=self._steps.clone(), outcome=outcome)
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
        regions = torch.randint(
            N_ACTIONS, (e, n), generator=self.rng, device=self.device, dtype=torch.long
        )
        mask = None if tensordict is None else tensordict.get("_reset", None)
        if mask is None:
            self._pose = self.params.start_pose.expand(e, 3).clone()
            self._steps = torch.zeros_like(self._steps)
            self._region = regions
            self._obs = self._start_obs.expand(e, -1).clone()
        else:
            m = mask.reshape(e)
            self._pose = torch.where(m[:, None], self.params.start_pose, self._pose)
            self._steps = torch.where(m, 0, self._steps)
            self._region = torch.where(m[:, None], regions, self._region)
            self._obs = torch.where(m[:, None], self._start_obs, self._obs)
        false = torch.zeros(e, dtype=torch.bool, device=self.device)
        outcome = torch.full((e,), int(Outcome.RUNNING), dtype=torch.long, device=self.device)
        if mask is None:
            components = {k: torch.zeros_like(v) for k, v in self._components.items()}
        else:  # worlds not reset keep the terms of the step that led to their current state
            components = {k: torch.where(m, 0.0, v) for k, v in self._components.items()}
        self._components = components
        return self._output(components, outcome, false, false, None)

    def render(self, world: int = 0, scale: float = 1.0, caption: str | None = None):
        """An RGB frame ``[H, W, 3]`` (uint8) of world ``world``'s current state.

        See :func:`sosrl.envs.box_pushing.render.render_frame`.
        """
        from sosrl.envs.box_pushing.render import render_frame

        if not 0 <= world < self.num_envs:
            raise IndexError(f"world must be in [0, {self.num_envs}), got {world}")
        return render_frame(
            self.config,
            self._pose[world].cpu(),
            self._region[world].tolist(),
            self._obs[world, :8].tolist(),
            scale=scale,
            caption=caption,
        )

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get(("agents", "action"))
        path = step_motion(self.params, self._pose, actions)  # [S, E] poses along the step
        collided, reached = contact_along(self.params, path)
        pose_new = path.end()
        pose_new[:, 2] = wrap_angle(pose_new[:, 2])  # keep logged headings in (-π, π]
        self._steps = self._steps + 1
        result = reward_and_end(
            self.config, self.params, self._pose, pose_new, collided, reached, self._steps
        )
        self._pose, self._region = pose_new, actions.clone()
        self._obs = self._observe(pose_new)
        self._components = result.components
        return self._output(
            result.components, result.outcome, result.terminated, result.truncated, result.reward
        )
