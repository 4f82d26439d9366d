"""The box-pushing task (SPEC §2) as a batched multi-agent TorchRL environment.

:class:`BoxPushingEnv` is a thin shell: it keeps the state tensors of ``num_envs`` independent
worlds and calls the pure functions of :mod:`~sosrl.envs.box_pushing.dynamics`,
:mod:`~sosrl.envs.box_pushing.observation` and :mod:`~sosrl.envs.box_pushing.reward`.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence

import torch
from tensordict import TensorDictBase

from sosrl.envs.box_pushing.config import BoxPushingConfig
from sosrl.envs.box_pushing.contact import contact_along
from sosrl.envs.box_pushing.dynamics import BoxPushingParams, step_motion
from sosrl.envs.box_pushing.observation import N_SECTORS, observe
from sosrl.envs.box_pushing.render import render_frame
from sosrl.envs.box_pushing.reward import COMPONENTS, BoxPushingRewards, reward_and_end
from sosrl.envs.geometry import wrap_angle
from sosrl.envs.step import StepResult
from sosrl.envs.worlds import WorldsEnv, check_sizes, world_configs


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
      ``[E]``; ``("info", "outcome")`` ``[E]`` (:class:`~sosrl.envs.step.Outcome`);
      ``("info", "reward_<term>")`` ``[E]`` for the weighted terms ``distance``, ``rotation``,
      ``collision``, ``goal``, which sum to the reward.

    Args:
        num_envs: number of independent worlds (the batch size).
        n_agents: team size N >= 1.
        config: task parameters; the spec's defaults when omitted.
        device: where the state lives and the arithmetic runs.
        dtype: floating dtype of state and observations.
        seed: seeds the worlds' start draws (agent regions), one stream per world; see
            :meth:`~sosrl.envs.worlds.WorldsEnv.set_world_seeds`.
        per_world: one config per world, differing from ``config`` only in the reward
            parameters and the time limit (``BoxPushingConfig.PER_WORLD``): worlds of several
            study cells in one env.
        compile_step: run the step's pure arithmetic (:func:`advance`) through ``torch.compile``:
            one fused kernel instead of ~150 small ones, several times faster for hundreds of
            worlds, after a one-off compilation of some seconds (needs a C++ compiler on a CPU).
            Only the arithmetic: TorchRL's own ``compile=True`` would compile the whole
            ``EnvBase`` step, TensorDict handling included, which recompiles as keys move.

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
        compile_step: bool = False,
        per_world: Sequence[BoxPushingConfig] | None = None,
    ):
        check_sizes(num_envs, n_agents, dtype)
        self.config = config if config is not None else BoxPushingConfig()
        self.config.validate()
        worlds = world_configs(self.config, num_envs, per_world)
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self._world_configs, self._build_options = worlds, {"compile_step": compile_step}
        self.num_envs, self.n_agents, self.dtype = num_envs, n_agents, dtype
        self.params = BoxPushingParams.from_config(
            self.config, self.device, dtype, n_agents, worlds
        )
        self.rewards = BoxPushingRewards.of(worlds, self.device, dtype)
        self._make_specs(self.config.observation_size, COMPONENTS, bounded=True)
        self._pose = self.params.start_pose.expand(num_envs, 3).clone()
        self._steps = torch.zeros(num_envs, dtype=torch.long, device=self.device)
        self._region = torch.zeros(num_envs, n_agents, dtype=torch.long, device=self.device)
        # Every world starts from the same pose, so its observation is computed once.
        self._start_obs = self._observe(self.params.start_pose[None])[0]
        self._obs = self._start_obs.expand(num_envs, -1).clone()
        zeros = torch.zeros(num_envs, dtype=dtype, device=self.device)
        self._components = dict.fromkeys(COMPONENTS, zeros)
        step = torch.compile(advance, dynamic=False) if compile_step else advance
        self._advance = functools.partial(step, self.params, self.config, self.rewards)
        self.set_seed(seed)

    def _observe(self, pose: torch.Tensor) -> torch.Tensor:
        return observe(self.params, pose, self.config.sensor_range, self.config.distance_input)

    _frame = staticmethod(render_frame)
    _n_sectors = N_SECTORS

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = tensordict.get(("agents", "action"))
        self._steps = self._steps + 1
        pose_new, result, self._obs = self._advance(self._pose, actions, self._steps)
        self._pose, self._region = pose_new, actions.clone()
        self._components = result.components
        return self._output(result.outcome, result.terminated, result.truncated, result.reward)


def advance(
    params: BoxPushingParams,
    cfg: BoxPushingConfig,
    rewards: BoxPushingRewards,
    pose: torch.Tensor,
    actions: torch.Tensor,
    steps_done: torch.Tensor,
) -> tuple[torch.Tensor, StepResult, torch.Tensor]:
    """One step of ``E`` worlds, pure: the pose where it ends ``[E, 3]``, its reward and
    episode end, and the observation there ``[E, F]`` (SPEC §2).

    ``pose`` ``[E, 3]``, ``actions`` ``[E, N]``, ``steps_done`` ``[E]`` the step count
    including this step.
    """
    path = step_motion(params, pose, actions)  # [S, E] poses along the step
    collided, reached = contact_along(params, path)
    end = path.end()
    pose_new = torch.cat((end[:, :2], wrap_angle(end[:, 2:])), dim=-1)  # headings in (-π, π]
    result = reward_and_end(rewards, params, pose, pose_new, collided, reached, steps_done)
    return pose_new, result, observe(params, pose_new, cfg.sensor_range, cfg.distance_input)
