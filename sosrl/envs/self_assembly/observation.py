"""The moving box's observation (SPEC §3): 24 three-valued sectors, α, β, ω and velocity."""

from __future__ import annotations

import math

import torch

from sosrl.envs.geometry import (
    box_corners,
    box_targets,
    sector_hits,
    sector_matrix,
    wall_targets,
    wrap_angle,
)
from sosrl.envs.self_assembly.dynamics import SelfAssemblyParams

N_SECTORS = 24
"""24 sectors of 15° counter-clockwise from the moving box's x-axis (SPEC §3)."""


def alpha_beta(params: SelfAssemblyParams, pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """α and β ``[E]`` in ``(−π, π]`` (SPEC §3).

    α: from the target vector (moving centre → target centre) to the moving box's x-axis.
    β: from the target's x-axis to the vector target centre → moving centre.
    """
    tx, ty, tt = params.target_pose
    to_target = torch.atan2(ty - pose[:, 1], tx - pose[:, 0])
    alpha = wrap_angle(pose[:, 2] - to_target)
    beta = wrap_angle(torch.atan2(pose[:, 1] - ty, pose[:, 0] - tx) - tt)
    return alpha, beta


def sectors(params: SelfAssemblyParams, pose: torch.Tensor, radius: float) -> torch.Tensor:
    """Sector values ``[24, E]``: −1 where the target is seen, else 1 where a wall is, else 0."""
    x, y, theta = pose[:, 0], pose[:, 1], pose[:, 2]
    cos, sin = torch.cos(theta), torch.sin(theta)
    matrix = sector_matrix(N_SECTORS, pose)
    walls = sector_hits(*wall_targets(x, y, cos, sin, params.world_size, N_SECTORS, radius), matrix)
    corners = box_corners(params.target_pose[None], params.target_half)[0]  # [4, 2]
    wx, wy = corners[:, 0, None] - x, corners[:, 1, None] - y  # [4, E], worlds last
    lx, ly = cos * wx + sin * wy, cos * wy - sin * wx  # in the moving box's frame
    target = sector_hits(*box_targets(lx, ly, N_SECTORS, radius), matrix)
    return walls - target * (walls + 1.0)  # target wins: −1; else the wall bit


def observe(
    params: SelfAssemblyParams,
    pose: torch.Tensor,
    velocity: torch.Tensor,
    radius: float,
    velocity_scale: float,
) -> torch.Tensor:
    """The observation ``[E, 29]``: 24 sectors, α/π, β/π, ω, vx/scale, vy/scale."""
    alpha, beta = alpha_beta(params, pose)
    rows = [
        sectors(params, pose, radius),
        (alpha / math.pi)[None],
        (beta / math.pi)[None],
        velocity[:, 2][None],
        (velocity[:, :2] / velocity_scale).T,
    ]
    return torch.cat(rows).T.contiguous()
