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

from sosrl.envs.geometry import box_reach, overlap_gap
from sosrl.envs.masks import at_least_zero, on_worlds
from sosrl.envs.self_assembly.config import SelfAssemblyConfig
from sosrl.envs.step import pushes_total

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
    target: tuple[float, float, float]
    """The target pose as Python floats (x, y, θ in radians), for scalar arithmetic."""
    goal: torch.Tensor
    """``[2]``."""
    goal_xy: tuple[float, float]
    """The goal point as Python floats."""
    world_size: tuple[float, float]
    start_pose: torch.Tensor

    @classmethod
    def from_config(
        cls, cfg: SelfAssemblyConfig, device, dtype, n_agents: int = 1
    ) -> SelfAssemblyParams:
        def t(value) -> torch.Tensor:
            return torch.as_tensor(value, dtype=dtype, device=device)

        impulse = cfg.push_impulse(n_agents)  # SPEC §3 push scaling
        a, b = cfg.half_extents
        rows = []
        for (ux, uy), (dx, dy) in zip(REGION_CENTRES, PUSH_DIRECTIONS, strict=True):
            rx, ry = ux * a, uy * b
            torque = rx * dy - ry * dx  # r × J per unit impulse
            rows.append(
                (
                    dx * impulse / cfg.mass,
                    dy * impulse / cfg.mass,
                    torque * impulse / cfg.moment,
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
            target=(float(x), float(y), math.radians(deg)),
            goal=t(cfg.goal),
            goal_xy=(float(cfg.goal[0]), float(cfg.goal[1])),
            world_size=cfg.world_size,
            start_pose=t((sx, sy, math.radians(sdeg))),
        )


def apply_pushes(
    params: SelfAssemblyParams, pose: torch.Tensor, velocity: torch.Tensor, actions: torch.Tensor
) -> torch.Tensor:
    """Velocities ``[E, 3]`` (vx, vy, ω) after every agent's push; ``actions`` ``[E, N]``."""
    local = pushes_total(actions, params.kick)  # [E, 3] box-frame Δv and Δω
    cos, sin = torch.cos(pose[:, 2]), torch.sin(pose[:, 2])
    dvx = cos * local[:, 0] - sin * local[:, 1]
    dvy = sin * local[:, 0] + cos * local[:, 1]
    return velocity + torch.stack((dvx, dvy, local[:, 2]), dim=-1)


class Path(NamedTuple):
    """Poses at the ends of the ``S`` substeps, each ``[S, E]`` (views of one ``[3, S, E]``)."""

    x: torch.Tensor
    y: torch.Tensor
    theta: torch.Tensor


def free_motion(params: SelfAssemblyParams, pose: torch.Tensor, velocity: torch.Tensor) -> Path:
    """Closed-form free motion over one step: ``pose + velocity · t`` at each substep end."""
    # One fused multiply-add into a [3, S, E] block, worlds last. The inputs are made
    # contiguous first: the output takes their memory order, and strided [S, E] rows would slow
    # every contact test after this.
    t = params.substep_times[None]  # [1, S, 1]
    start, rate = pose.T.contiguous()[:, None, :], velocity.T.contiguous()[:, None, :]
    return Path(*torch.addcmul(start, rate, t).unbind(0))


def exact_contacts(params: SelfAssemblyParams, path: Path) -> tuple[torch.Tensor, torch.Tensor]:
    """Wall and target contact at each substep end: ``([S, E], [S, E])`` floats in {0, 1}.

    Floats rather than bools: on the CPU, comparisons over ``[S, E]`` cost several times the
    arithmetic around them (see :mod:`sosrl.envs.masks`).
    """
    cos, sin = torch.cos(path.theta), torch.sin(path.theta)
    rx, ry = box_reach(cos, sin, params.half_extents)
    width, height = params.world_size
    # Distance of the outline's hull to the nearest wall, <= 0 on contact.
    wall_gap = torch.minimum(
        torch.minimum(path.x, width - path.x) - rx, torch.minimum(path.y, height - path.y) - ry
    )
    target_gap = overlap_gap(
        path.x, path.y, cos, sin, params.half_extents, params.target, params.target_half
    )
    return at_least_zero(-wall_gap), at_least_zero(-target_gap)


def near_contact(params: SelfAssemblyParams, path: Path) -> torch.Tensor:
    """``[E]`` bool: worlds whose box may touch a wall or the target during the step.

    Conservative: the centre moves along a straight segment (free motion), and every point of
    the box lies within its circumradius of the centre, so a box whose segment keeps more than
    that (plus 1 px for rounding) from the walls and from the target's bounding box touches
    neither at any substep.
    """
    reach = math.hypot(*params.half_extents) + 1.0
    x0, x1, y0, y1 = path.x[0], path.x[-1], path.y[0], path.y[-1]
    x_lo, x_hi = torch.minimum(x0, x1), torch.maximum(x0, x1)
    y_lo, y_hi = torch.minimum(y0, y1), torch.maximum(y0, y1)
    width, height = params.world_size
    wall = torch.minimum(torch.minimum(x_lo, width - x_hi), torch.minimum(y_lo, height - y_hi))
    tx, ty, tt = params.target
    a, b = params.target_half
    c, s = abs(math.cos(tt)), abs(math.sin(tt))
    hx, hy = a * c + b * s, a * s + b * c  # the target's axis-aligned half-extents
    # Gap between the segment's bounding box and the target's, per axis (<= 0: they overlap).
    gap_x = torch.maximum(x_lo - (tx + hx), (tx - hx) - x_hi)
    gap_y = torch.maximum(y_lo - (ty + hy), (ty - hy) - y_hi)
    return torch.minimum(wall, torch.maximum(gap_x, gap_y)) <= reach


def contacts(params: SelfAssemblyParams, path: Path) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`exact_contacts`, computed only for the worlds :func:`near_contact` (the others
    touch nothing)."""
    return on_worlds(near_contact(params, path), lambda *p: exact_contacts(params, Path(*p)), *path)


def first_contact(
    wall: torch.Tensor, target: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The substep of the first contact ``[E]`` (S when none) and which contacts it was.

    ``wall`` and ``target`` are :func:`contacts`' ``[S, E]`` masks. Returns
    ``(index, wall_hit, target_hit)``, the hits as bools; both can be True at the same substep.
    """
    s = wall.shape[0]
    steps = torch.arange(s, dtype=wall.dtype, device=wall.device)[:, None]  # [S, 1]
    # Substep k scores k where there is a contact and k + S where not: the least is the first
    # contact, or S when there is none (float amin: integer reductions are slow on the CPU).
    index = torch.addcmul(steps, torch.maximum(wall, target), steps.new_tensor(-s)).add_(s)
    index = index.amin(dim=0).long()
    # Without a contact the last substep's flags are 0, so no further mask is needed.
    at = index.clamp(max=s - 1)[None]
    return index, wall.gather(0, at)[0].bool(), target.gather(0, at)[0].bool()


def pose_at(path: Path, index: torch.Tensor) -> torch.Tensor:
    """Pose ``[E, 3]`` at substep ``index`` ``[E]`` (the last substep where ``index == S``)."""
    at = index.clamp(max=path.x.shape[0] - 1)[None]
    return torch.stack([v.gather(0, at)[0] for v in path], dim=-1)
