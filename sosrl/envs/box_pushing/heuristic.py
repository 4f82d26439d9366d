"""A scripted team for the default box-pushing layout: the proof that the task is solvable.

The team turns the box's long axis to +x, slides it up into a lane clear of the obstacles, then
pushes it to the goal line. Agents work in pairs whose pushes cancel what is not wanted
(SPEC §2 push table): regions 2 + 5 turn −10° and 1 + 4 turn +10° with no translation; 4 + 5
move +10 px along the box y-axis and 1 + 2 move −10 px with no rotation; 3 + 6 cancel out. With an
odd team the agent left over alternates regions 3 and 6 (no net motion over two steps) until the
final push.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from sosrl.envs.box_pushing.config import BoxPushingConfig
from sosrl.envs.geometry import wrap_angle

# Pair actions (0-based action = region - 1).
_TURN_CW, _TURN_CCW = (1, 4), (0, 3)
_UP, _DOWN = (3, 4), (0, 1)
_IDLE, _PUSH = (2, 5), (5, 5)


def default_lane(cfg: BoxPushingConfig, margin: float = 60.0) -> float:
    """A lane (box centre y) above every obstacle, with ``margin`` px to spare."""
    b = cfg.half_extents[1]
    top = max((y + r for _, y, r in cfg.obstacles), default=cfg.box_start[1] - b)
    return min(top + b + margin, cfg.world_size[1] - b - margin / 4)


def heuristic_actions(
    pose: torch.Tensor,
    step_count: torch.Tensor,
    n_agents: int,
    lane_y: float,
    tolerance_deg: float = 7.5,
    tolerance_px: float = 6.0,
) -> torch.Tensor:
    """Actions ``[E, N]`` of the scripted team for box poses ``[E, 3]`` at steps ``[E]``.

    Args:
        pose: box poses (x, y, θ in radians).
        step_count: steps taken so far in each world (sets the parity of the odd agent).
        n_agents: team size N >= 2.
        lane_y: box centre height at which the box passes the obstacles.
    """
    if n_agents < 2:
        raise ValueError(f"the scripted team needs n_agents >= 2, got {n_agents}")
    e, pairs = pose.shape[0], n_agents // 2
    err = torch.rad2deg(wrap_angle(pose[:, 2]))  # [E] degrees off the +x heading
    dy = lane_y - pose[:, 1]
    rotate = err.abs() >= tolerance_deg
    lift = ~rotate & (dy.abs() >= tolerance_px)
    # How many pairs act: enough for the remaining error, at least one, at most all.
    need = torch.where(rotate, err.abs() / 10.0, dy.abs() / 10.0).round().clamp(1, pairs)
    active = torch.arange(pairs, device=pose.device) < need[:, None]  # [E, pairs]

    def table(pair: tuple[int, int]) -> torch.Tensor:
        return torch.tensor(pair, device=pose.device)

    turn = torch.where((err > 0)[:, None], table(_TURN_CW), table(_TURN_CCW))  # [E, 2]
    move = torch.where((dy > 0)[:, None], table(_UP), table(_DOWN))
    busy = torch.where(rotate[:, None], turn, move)[:, None, :]  # [E, 1, 2]
    acting = torch.where(active[..., None], busy, table(_IDLE))  # [E, pairs, 2]
    adjusting = (rotate | lift)[:, None, None]
    actions = torch.where(adjusting, acting, table(_PUSH)).reshape(e, 2 * pairs)
    if n_agents % 2:
        parity = torch.where(step_count % 2 == 0, 2, 5)
        odd = torch.where(rotate | lift, parity, 5)
        actions = torch.cat((actions, odd[:, None]), dim=1)
    return actions.long()


class HeuristicPolicy(TensorDictModuleBase):
    """The scripted team as a TensorDict policy for :class:`~sosrl.envs.BoxPushingEnv`.

    Reads ``("info", "box_pose")`` and ``("info", "step_count")``; writes
    ``("agents", "action")`` ``[E, N]``.

    Example:
        >>> env = BoxPushingEnv(num_envs=1, n_agents=2)
        >>> td = env.rollout(500, HeuristicPolicy(env.config, n_agents=2))
        >>> bool(td["next", "terminated"].any())
        True
    """

    def __init__(self, config: BoxPushingConfig, n_agents: int, lane_y: float | None = None):
        super().__init__()
        self.in_keys = [("info", "box_pose"), ("info", "step_count")]
        self.out_keys = [("agents", "action")]
        if n_agents < 2:
            raise ValueError(f"the scripted team needs n_agents >= 2, got {n_agents}")
        self.n_agents = n_agents
        self.lane_y = default_lane(config) if lane_y is None else lane_y
        if not math.isfinite(self.lane_y):
            raise ValueError(f"lane_y must be finite, got {self.lane_y}")

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        pose = tensordict.get(("info", "box_pose"))
        steps = tensordict.get(("info", "step_count"))
        actions = heuristic_actions(pose, steps, self.n_agents, self.lane_y)
        tensordict.set(("agents", "action"), actions)
        return tensordict
