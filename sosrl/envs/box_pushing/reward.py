"""Box-pushing reward and episode end (SPEC §2, "Reward" and "Episode end"), pure and batched.

Shapes: ``E`` worlds. The components are returned already weighted, so that they sum exactly to
the reward every agent receives; logging them shows each term's share of the return. Every
reward parameter is a tensor with one value per world (:class:`BoxPushingRewards`), so that the
worlds of one env may differ in them: the cells of a W_f study train side by side.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import torch

from sosrl.envs.box_pushing.config import (
    BoxPushingConfig,
    GoalAndCollision,
    RotationReward,
    check_variants,
)
from sosrl.envs.box_pushing.dynamics import BoxPushingParams
from sosrl.envs.box_pushing.observation import goal_angle, goal_distance
from sosrl.envs.step import StepResult

COMPONENTS = ("distance", "rotation", "collision", "goal")
"""Names of the reward terms, in the order of the spec's weights w1..w4."""


@dataclass(frozen=True)
class BoxPushingRewards:
    """Each world's reward weights and time limit, ``[E]`` each (SPEC §2).

    The products of a weight with its reward (``w2·W_f``, ``w3·R_col``, ``w4·R_goal``) are
    taken in double precision per world, then stored in the env's dtype: the same numbers as
    the config's scalars give.
    """

    distance: torch.Tensor
    """w1."""
    distance_scale: torch.Tensor
    rotation: torch.Tensor
    """w2 · W_f."""
    rotation_offset: torch.Tensor
    collision: torch.Tensor
    """w3 · R_col."""
    goal: torch.Tensor
    """w4 · R_goal."""
    max_steps: torch.Tensor
    """Steps at which an episode is truncated (long)."""
    rotation_reward: RotationReward = "goal_angle"
    """α of R_rot: ``goal_angle`` or ``heading`` (the same in every world)."""
    goal_and_collision: GoalAndCollision = "collision"
    """What a step that both collides and reaches the goal is (the same in every world)."""

    def __post_init__(self) -> None:
        check_variants(
            self, {"rotation_reward": RotationReward, "goal_and_collision": GoalAndCollision}
        )

    @classmethod
    def of(
        cls, configs: Sequence[BoxPushingConfig], device: torch.device | str, dtype: torch.dtype
    ) -> BoxPushingRewards:
        """The parameters of worlds whose configs are ``configs`` (one per world)."""

        def column(values, kind=dtype) -> torch.Tensor:
            return torch.tensor(list(values), dtype=kind, device=device)

        return cls(
            distance=column(c.weights[0] for c in configs),
            distance_scale=column(c.distance_scale for c in configs),
            rotation=column(c.weights[1] * c.w_f for c in configs),
            rotation_offset=column(c.rotation_offset for c in configs),
            collision=column(c.weights[2] * c.collision_reward for c in configs),
            goal=column(c.weights[3] * c.goal_reward for c in configs),
            max_steps=column((c.max_steps for c in configs), torch.long),
            rotation_reward=configs[0].rotation_reward,
            goal_and_collision=configs[0].goal_and_collision,
        )


def reward_and_end(
    rewards: BoxPushingRewards,
    params: BoxPushingParams,
    pose_old: torch.Tensor,
    pose_new: torch.Tensor,
    collided: torch.Tensor,
    reached: torch.Tensor,
    steps_done: torch.Tensor,
) -> StepResult:
    """Reward and termination of the step ``pose_old`` → ``pose_new`` (``[E, 3]`` each).

    Args:
        rewards: each world's weights and time limit.
        collided, reached: ``[E]`` bool, from
            :func:`~sosrl.envs.box_pushing.contact.contact_along`.
        steps_done: ``[E]`` long, steps taken in the episode including this one.

    The terms are w1·R_dis, w2·W_f·R_rot, w3·R_col and w4·R_goal; R_rot's angle is the goal
    angle θ_g, or the box's heading (``rotation_reward: heading``, the authors'). A step with
    both a collision and the goal counts as a collision (SPEC §2 tie rule), or, with
    ``goal_and_collision: success`` (the authors'), as a success paid both rewards. An
    episode that reaches ``max_steps`` without terminating is truncated, not terminated.
    """
    if rewards.goal_and_collision == "success":
        success, collided_outcome = reached, collided & ~reached
    else:
        success, collided_outcome = reached & ~collided, collided
    r_dis = goal_distance(params, pose_old) - goal_distance(params, pose_new)
    r_dis = r_dis * rewards.distance_scale
    if rewards.rotation_reward == "heading":
        turn = pose_new[..., 2] - pose_old[..., 2]  # the step's own turn (cos ignores wrapping)
    else:
        turn = goal_angle(params, pose_new) - goal_angle(params, pose_old)
    r_rot = torch.cos(turn) - rewards.rotation_offset
    dtype = pose_new.dtype
    components = {
        "distance": rewards.distance * r_dis,
        "rotation": rewards.rotation * r_rot,
        "collision": rewards.collision * collided.to(dtype),
        "goal": rewards.goal * success.to(dtype),
    }
    return StepResult.of(components, success, collided_outcome, steps_done, rewards.max_steps)
