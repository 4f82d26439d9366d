"""Self-assembly reward and episode end (SPEC §3), pure and batched (``E`` worlds)."""

from __future__ import annotations

import torch

from sosrl.envs.outcome import outcome_codes
from sosrl.envs.self_assembly.config import SelfAssemblyConfig
from sosrl.envs.self_assembly.dynamics import SelfAssemblyParams
from sosrl.envs.self_assembly.observation import alpha_beta

COMPONENTS = ("distance", "rotation", "collision", "goal")


def goal_reward(cfg: SelfAssemblyConfig, params: SelfAssemblyParams, pose: torch.Tensor):
    """``goal_reward · |sin α| · |cos β|`` ``[E]``: 100 for a perfect T (SPEC §3)."""
    alpha, beta = alpha_beta(params, pose)
    return cfg.goal_reward * torch.sin(alpha).abs() * torch.cos(beta).abs()


def reward_and_end(
    cfg: SelfAssemblyConfig,
    params: SelfAssemblyParams,
    pose_old: torch.Tensor,
    pose_new: torch.Tensor,
    wall: torch.Tensor,
    target: torch.Tensor,
    steps_done: torch.Tensor,
) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Reward terms, reward, terminated, truncated and outcome ``[E]`` of one step.

    ``pose_new`` is the pose where the step ended (at the first contact, if any); ``wall`` and
    ``target`` say which contact ended it. R = R_dis + W_f·R_rot + R_col + R_goal; a contact
    with both the target and a wall at the same substep counts as a collision.
    """
    d_old = torch.linalg.vector_norm(pose_old[:, :2] - params.goal, dim=-1)
    d_new = torch.linalg.vector_norm(pose_new[:, :2] - params.goal, dim=-1)
    a_old, _ = alpha_beta(params, pose_old)
    a_new, _ = alpha_beta(params, pose_new)
    dtype = pose_new.dtype
    success = target & ~wall
    components = {
        "distance": (d_old - d_new) * cfg.distance_scale,
        "rotation": cfg.w_f * (torch.cos(a_new - a_old) - cfg.rotation_offset) * cfg.rotation_scale,
        "collision": cfg.collision_reward * wall.to(dtype),
        "goal": torch.where(success, goal_reward(cfg, params, pose_new), 0.0),
    }
    reward = components["distance"] + components["rotation"]
    reward = reward + components["collision"] + components["goal"]
    terminated = wall | target
    truncated = ~terminated & (steps_done >= cfg.max_steps)
    outcome = outcome_codes(success, wall, truncated)
    return components, reward, terminated, truncated, outcome
