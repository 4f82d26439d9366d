"""Self-assembly physics, the batched torch twin of the pymunk model (SPEC §3), pure functions.

A step: every agent's impulse of ``impulse`` N·s at its region's centre along the inward normal
changes the moving box's velocity (Δv = J/m) and spin (Δω = (r × J)/I); then the box moves
freely (no damping, no other force) for ``step_time`` seconds, and contact with the walls and the
target is tested at the end of each of ``substeps`` equal parts. Free motion of a rigid body is
exact in closed form: pose(t) = pose + (vx, vy, ω)·t. Shapes: ``E`` worlds, ``N`` agents,
``S`` substeps; substep poses are ``[S, E]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import torch

from sosrl.envs.geometry import box_reach
from sosrl.envs.self_assembly.config import SelfAssemblyConfig

N_ACTIONS = 6
# SPEC §3 push table (box frame): region centre in units of the half-extents, inward direction.
REGION_CENTRES = ((1.0, -0.5), (1.0, 0.5), (0.0, 1.0), (-1.0, 0.5), (-1.0, -0.5), (0.0, -1.0))
PUSH_DIRECTIONS = ((-1.0, 0.0), (-1.0, 0.0), (0.0, -1.0), (1.0, 0.0), (1.0, 0.0), (0.0, 1.0))


@dataclass(frozen=True)
class SelfAssemblyParams:
    """The task's constants as tensors on one device and dtype."""

    half_extents: tuple[float, float]
    target_half: tuple[float, float]
    kick: torch.Tensor
    """``[6, 3]``: box-frame Δvx, Δvy (px/s) and Δω (rad/s) of one push of each action."""
    substep_times: torch.Tensor
    """``[S, 1]``: times ``dt, 2dt, ..., step_time`` at which contact is tested."""
    target_pose: torch.Tensor
    """``[3]``."""
    goal: torch.Tensor
    """``[2]``."""
    world_size: tuple[float, float]
    start_pose: torch.Tensor

    @classmethod
    def from_config(cls, cfg: SelfAssemblyConfig, device, dtype) -> SelfAssemblyParams:
        def t(value) -> torch.Tensor:
            return torch.as_tensor(value, dtype=dtype, device=device)

        a, b = cfg.half_extents
        rows = []
        for (ux, uy), (dx, dy) in zip(REGION_CENTRES, PUSH_DIRECTIONS, strict=True):
            rx, ry = ux * a, uy * b
            torque = rx * dy - ry * dx  # r × J per unit impulse
            rows.append(
                (
                    dx * cfg.impulse / cfg.mass,
                    dy * cfg.impulse / cfg.mass,
                    torque * cfg.impulse / cfg.moment,
                )
            )
        times = torch.arange(1, cfg.substeps + 1, dtype=dtype, device=device) * (
            cfg.step_time / cfg.substeps
        )
        x, y, deg = cfg.target_pose
        sx, sy, sdeg = cfg.box_start
        return cls(
            half_extents=cfg.half_extents,
            target_half=cfg.target_half_extents,
            kick=t(rows),
            substep_times=times[:, None],
            target_pose=t((x, y, math.radians(deg))),
            goal=t(cfg.goal),
            world_size=cfg.world_size,
            start_pose=t((sx, sy, math.radians(sdeg))),
        )


def apply_pushes(
    params: SelfAssemblyParams, pose: torch.Tensor, velocity: torch.Tensor, actions: torch.Tensor
) -> torch.Tensor:
    """Velocities ``[E, 3]`` (vx, vy, ω) after every agent's push; ``actions`` ``[E, N]``."""
    counts = torch.zeros(*actions.shape[:-1], N_ACTIONS, dtype=pose.dtype, device=pose.device)
    counts.scatter_add_(-1, actions, torch.ones_like(actions, dtype=pose.dtype))
    local = counts @ params.kick  # [E, 3] box-frame Δv and Δω
    cos, sin = torch.cos(pose[:, 2]), torch.sin(pose[:, 2])
    dvx = cos * local[:, 0] - sin * local[:, 1]
    dvy = sin * local[:, 0] + cos * local[:, 1]
    return velocity + torch.stack((dvx, dvy, local[:, 2]), dim=-1)


class Path(NamedTuple):
    """Poses at the ends of the ``S`` substeps, each ``[S, E]``."""

    x: torch.Tensor
    y: torch.Tensor
    theta: torch.Tensor


def free_motion(params: SelfAssemblyParams, pose: torch.Tensor, velocity: torch.Tensor) -> Path:
    """Closed-form free motion over one step: ``pose + velocity · t`` at each substep end."""
    t = params.substep_times  # [S, 1]
    return Path(
        pose[:, 0] + t * velocity[:, 0],
        pose[:, 1] + t * velocity[:, 1],
        pose[:, 2] + t * velocity[:, 2],
    )


def boxes_overlap(
    x: torch.Tensor,
    y: torch.Tensor,
    theta: torch.Tensor,
    half: tuple[float, float],
    other: torch.Tensor,
    other_half: tuple[float, float],
) -> torch.Tensor:
    """Whether boxes at ``(x, y, θ)`` (any shape) touch the box at ``other`` ``[3]``.

    Separating-axis test on the four edge normals of the two rectangles: they touch unless one
    axis separates their projections.
    """
    dx, dy = other[0] - x, other[1] - y
    c1, s1 = torch.cos(theta), torch.sin(theta)
    c2, s2 = torch.cos(other[2]), torch.sin(other[2])
    a1, b1 = half
    a2, b2 = other_half
    # Relative rotation: cos/sin of (θ2 − θ1).
    cr, sr = c1 * c2 + s1 * s2, c1 * s2 - s1 * c2
    acr, asr = cr.abs(), sr.abs()
    # Axes of box 1 (its x and y), then of box 2.
    sep = (c1 * dx + s1 * dy).abs() > a1 + a2 * acr + b2 * asr
    sep |= (-s1 * dx + c1 * dy).abs() > b1 + a2 * asr + b2 * acr
    sep |= (c2 * dx + s2 * dy).abs() > a2 + a1 * acr + b1 * asr
    sep |= (-s2 * dx + c2 * dy).abs() > b2 + a1 * asr + b1 * acr
    return ~sep


def contacts(params: SelfAssemblyParams, path: Path) -> tuple[torch.Tensor, torch.Tensor]:
    """Wall and target contact at each substep end: ``([S, E], [S, E])`` bool."""
    cos, sin = torch.cos(path.theta), torch.sin(path.theta)
    rx, ry = box_reach(cos, sin, params.half_extents)
    width, height = params.world_size
    wall = (path.x - rx <= 0) | (path.x + rx >= width) | (path.y - ry <= 0)
    wall = wall | (path.y + ry >= height)
    target = boxes_overlap(
        path.x, path.y, path.theta, params.half_extents, params.target_pose, params.target_half
    )
    return wall, target


def first_contact(
    wall: torch.Tensor, target: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The substep of the first contact ``[E]`` (S when none) and which contacts it was.

    Returns ``(index, wall_hit, target_hit)``; both can be True at the same substep.
    """
    s = wall.shape[0]
    any_contact = wall | target
    steps = torch.arange(s, device=wall.device)[:, None].expand_as(any_contact)
    index = torch.where(any_contact, steps, s).amin(dim=0)  # [E]
    at = index.clamp(max=s - 1)[None]
    hit = index < s
    return index, wall.gather(0, at)[0] & hit, target.gather(0, at)[0] & hit


def pose_at(path: Path, index: torch.Tensor) -> torch.Tensor:
    """Pose ``[E, 3]`` at substep ``index`` ``[E]`` (the last substep where ``index == S``)."""
    at = index.clamp(max=path.x.shape[0] - 1)[None]
    return torch.stack([v.gather(0, at)[0] for v in path], dim=-1)
