"""The box's sensor and goal angle (SPEC §2, "Observation"), as pure batched functions.

All agents share one observation, the moving box's: eight sector bits, then the goal angle, then
(optionally) the distance to the goal. Shapes: ``E`` worlds.
"""

from __future__ import annotations

import math

import torch

from sosrl.envs.box_pushing.dynamics import BoxPushingParams
from sosrl.envs.geometry import (
    TWO_PI,
    atan2,
    disc_targets,
    point_sectors,
    point_sectors_near,
    sector_hits,
    wall_targets,
)

N_SECTORS = 8
"""Eight 45° sectors counter-clockwise from the box x-axis (SPEC §2)."""


def sensor_axis(theta, heading: float):
    """The sensor's axis, radians: the box x-axis ``theta`` (``[E]``, or one angle) turned by
    ``heading`` (``sensor_heading`` in radians; the authors' −90°, their box's width axis,
    SPEC §2). The sectors, the goal angle and the drawn sectors all measure from it."""
    return theta + heading


def goal_angle(params: BoxPushingParams, pose: torch.Tensor) -> torch.Tensor:
    """θ_g ``[E]`` in radians, ``[0, 2π)`` (SPEC §2): the sensor's axis (the box x-axis turned
    by ``sensor_heading``) relative to the centre→goal direction; with ``goal_bearing:
    goal_in_box`` the goal's direction relative to that axis, the same angle of opposite sign
    (the authors')."""
    to_goal = atan2(params.goal[1] - pose[..., 1], params.goal[0] - pose[..., 0])
    axis = sensor_axis(pose[..., 2], params.sensor_heading)
    turn = axis - to_goal if params.goal_bearing == "box_to_goal" else to_goal - axis
    angle = torch.remainder(turn, TWO_PI)
    return torch.where(angle >= TWO_PI, angle - TWO_PI, angle)  # remainder can round up to 2π


def goal_distance(params: BoxPushingParams, pose: torch.Tensor) -> torch.Tensor:
    """D ``[E]``: distance from the box centre to the goal point, px."""
    return torch.linalg.vector_norm(pose[..., :2] - params.goal, dim=-1)


def sensor(params: BoxPushingParams, pose: torch.Tensor, radius: float) -> torch.Tensor:
    """Sector bits ``[E, 8]`` (0/1 in the pose's dtype): walls or obstacles seen.

    SPEC §2: sector k covers [k·45°, (k+1)·45°) from the sensor's axis (the box x-axis turned by
    ``sensor_heading``); a bit is 1 when any point of an obstacle or a wall lies in that sector
    within ``radius`` of the box centre. Wall edges and discs are exact (see
    :func:`~sosrl.envs.geometry.wall_targets` and :func:`~sosrl.envs.geometry.disc_targets`);
    wall points, and the discs' centres alone with ``sensor_obstacles: centre`` (the authors'),
    are points, seen strictly within ``radius`` in half-open sectors, as the authors bin them
    (:func:`~sosrl.envs.geometry.point_sectors`). For edges and discs sectors are closed: a
    wall or disc that only touches the boundary ray between two sectors lights both (the spec's
    half-open sectors would light one). Such exact tangencies can occur on the 5-px lattice of
    poses, but whether a float computation lands exactly on them is decided by rounding, so no
    implementation can honour the half-open rule reliably.
    """
    x, y = pose[:, 0], pose[:, 1]
    theta = sensor_axis(pose[:, 2], params.sensor_heading)
    cos, sin = torch.cos(theta), torch.sin(theta)
    exact = []
    if params.wall_points is None:
        exact.append(wall_targets(x, y, cos, sin, params.world_size, N_SECTORS, radius))
    if params.discs and params.sensor_obstacles != "centre":
        exact.append(disc_targets(x, y, cos, sin, params.disc_tensor, N_SECTORS, radius))
    bits = None
    if exact:
        vx, vy, tau = (torch.cat(parts) for parts in zip(*exact, strict=True))
        bits = sector_hits(vx, vy, tau, params.sectors)
    if params.sensed_points is not None:
        grid = params.sensed_grid
        if grid is not None and grid[2] == radius:  # the points near each box's cell only
            seen = point_sectors_near(x, y, cos, sin, grid[0], grid[1], N_SECTORS, radius)
        else:
            seen = point_sectors(x, y, cos, sin, params.sensed_points, N_SECTORS, radius)
        bits = seen if bits is None else torch.maximum(bits, seen)
    return bits


def observe(
    params: BoxPushingParams, pose: torch.Tensor, radius: float, distance_input: bool
) -> torch.Tensor:
    """The observation ``[E, 9]`` (or ``[E, 10]`` with ``distance_input``) of poses ``[E, 3]``.

    ``s1..s8`` the sector bits, ``s9 = (θ_g − 180°)/180°`` in ``[−1, 1)``; the optional ``s10``
    is D over the world diagonal.
    """
    columns = [goal_angle(params, pose) / math.pi - 1.0]
    if distance_input:
        diagonal = math.hypot(*params.world_size)
        columns.append(goal_distance(params, pose) / diagonal)
    return torch.cat((sensor(params, pose, radius), torch.stack(columns, dim=-1)), dim=-1)
