"""Box-pushing kinematics (SPEC §2): the constants as tensors, and a step's motion as pure
batched functions (contact along that motion is :mod:`sosrl.envs.box_pushing.contact`'s).

:class:`BoxPushingParams` holds the config as tensors on the env's device; the functions take it
and state tensors and return new tensors, touching nothing else. Shapes: ``E`` worlds, ``N``
agents, ``S`` substeps, ``K`` obstacles. Substep poses are laid out ``[S, E]`` (worlds last) so
that every elementwise operation and every reduction over substeps runs on contiguous rows.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import torch

from sosrl.envs.box_pushing.config import (
    BoxPushingConfig,
    CollisionTest,
    GoalBearing,
    GoalTest,
    SensorObstacles,
    check_variants,
)
from sosrl.envs.geometry import points_near_cells, sector_matrix, to_world
from sosrl.envs.step import pushes_total

# SPEC §2 push table, box frame: push direction (unit) and rotation sign per action.
PUSH_DIRECTIONS = ((0.0, -1.0), (0.0, -1.0), (-1.0, 0.0), (0.0, 1.0), (0.0, 1.0), (1.0, 0.0))
PUSH_ROTATION_SIGNS = (1.0, -1.0, 0.0, 1.0, -1.0, 0.0)
# Region centres in units of the half-extents (a, b): where an agent stands to push.
REGION_CENTRES = ((-0.5, 1.0), (0.5, 1.0), (1.0, 0.0), (0.5, -1.0), (-0.5, -1.0), (-1.0, 0.0))


@dataclass(frozen=True)
class BoxPushingParams:
    """The task's constants as tensors on one device and dtype (built once per env)."""

    half_extents: tuple[float, float]
    push_table: torch.Tensor
    """``[6, 3]``: box-frame translation (px) and rotation (rad) of one push of each action."""
    substep_fractions: torch.Tensor
    """``[S, 1]``: fractions ``1/S, 2/S, ..., 1`` of the step at which contact is tested."""
    discs: tuple[tuple[float, float, float], ...]
    """Obstacles as (x, y, r), as plain numbers for the contact test."""
    disc_tensor: torch.Tensor
    """``[K, 3]``: the same obstacles as a tensor, for the sensor."""
    goal: torch.Tensor
    """``[2]`` goal point."""
    goal_line_x: float
    world_size: tuple[float, float]
    start_pose: torch.Tensor
    """``[3]`` start pose (x, y, radians)."""
    sectors: torch.Tensor
    """``[8, 3]``: :func:`~sosrl.envs.geometry.sector_matrix` of the eight sensor sectors."""
    friction: torch.Tensor | None = None
    """``[E, 2]``: each world's heavy-box static friction, the net translation (px) and turn
    (rad) a step's pushes must exceed to move it; None where every world has the paper's box
    (``push_threshold`` may differ between worlds: a complexity study's cells train as one)."""
    wall_points: torch.Tensor | None = None
    """``[P, 2]``: the walls as sampled points (``walls: points``); None: the world's edges."""
    wall_tolerance: float = 5.0
    wall_grid: tuple[torch.Tensor, tuple[float, float, float, int, int]] | None = None
    """The wall points gridded for the check points' test
    (:func:`~sosrl.envs.geometry.points_near_cells`)."""
    sensed_points: torch.Tensor | None = None
    """``[P', 2]``: what the sensor sees as single points — the wall points, and with
    ``sensor_obstacles: centre`` the obstacles' centres — or None where it sees none."""
    sensed_grid: tuple[torch.Tensor, tuple[float, float, float, int, int], float] | None = None
    """:attr:`sensed_points` gridded for the sensor's range (lists, grid, the range), so that
    each box tests the points near its cell only
    (:func:`~sosrl.envs.geometry.points_near_cells`)."""
    check_offsets: torch.Tensor | None = None
    """``[C, 2]``: box-frame offsets of the perimeter check points (see
    :func:`check_point_offsets`)."""
    collision_test: CollisionTest = "path"
    goal_test: GoalTest = "outline"
    sensor_obstacles: SensorObstacles = "extent"
    sensor_heading: float = 0.0
    """Radians from the box x-axis to the sensor's reference axis."""
    goal_bearing: GoalBearing = "box_to_goal"

    def __post_init__(self) -> None:
        check_variants(
            self,
            {
                "collision_test": CollisionTest,
                "goal_test": GoalTest,
                "sensor_obstacles": SensorObstacles,
                "goal_bearing": GoalBearing,
            },
        )

    @classmethod
    def from_config(
        cls,
        cfg: BoxPushingConfig,
        device: torch.device | str,
        dtype: torch.dtype,
        n_agents: int = 1,
        worlds: Sequence[BoxPushingConfig] = (),
    ) -> BoxPushingParams:
        """The constants of ``cfg``, for a team of ``n_agents``; ``worlds``, one config per
        world, give each world's ``push_threshold`` (default: ``cfg``'s, for one world)."""

        def t(value) -> torch.Tensor:
            return torch.as_tensor(value, dtype=dtype, device=device)

        # SPEC §2 push scaling: each push counts 1/N of itself when the team's are averaged.
        share = 1.0 / n_agents if cfg.push_scaling == "mean" else 1.0
        distance, turn = cfg.push_distance * share, math.radians(cfg.push_rotation) * share
        table = [
            (dx * distance, dy * distance, sign * turn)
            for (dx, dy), sign in zip(PUSH_DIRECTIONS, PUSH_ROTATION_SIGNS, strict=True)
        ]
        thresholds = [c.push_threshold for c in (worlds or (cfg,))]
        rad = math.radians(cfg.push_rotation)
        friction = [(k * cfg.push_distance, k * rad) for k in thresholds]
        x, y, deg = cfg.box_start
        fractions = torch.arange(1, cfg.substeps + 1, dtype=dtype, device=device) / cfg.substeps
        walls = t(cfg.wall_points).reshape(-1, 2) if cfg.walls == "points" else None
        sensed = [tuple(p) for p in cfg.wall_points] if walls is not None else []
        if cfg.obstacles and cfg.sensor_obstacles == "centre":
            sensed += [(x, y) for x, y, _ in cfg.obstacles]
        points = t(sensed).reshape(-1, 2) if sensed else None
        grid = wall_grid = None
        where = (dtype, str(torch.device(device)))
        if points is not None:  # cells of a tenth of the range: lists of about a third
            cells = gridded(tuple(sensed), cfg.sensor_range, cfg.sensor_range / 10, *where)
            grid = (*cells, cfg.sensor_range)
        if walls is not None:
            points_of = tuple(tuple(p) for p in cfg.wall_points)
            wall_grid = gridded(points_of, cfg.wall_tolerance, 10.0, *where)
        return cls(
            half_extents=cfg.half_extents,
            push_table=t(table),
            substep_fractions=fractions[:, None],
            discs=tuple(tuple(d) for d in cfg.obstacles),
            disc_tensor=t(cfg.obstacles).reshape(-1, 3),
            goal=t(cfg.goal),
            goal_line_x=cfg.goal_line_x,
            world_size=cfg.world_size,
            start_pose=t((x, y, math.radians(deg))),
            sectors=sector_matrix(8, t(0.0)),
            friction=t(friction) if any(thresholds) else None,
            wall_points=walls,
            wall_tolerance=cfg.wall_tolerance,
            wall_grid=wall_grid,
            sensed_points=points,
            sensed_grid=grid,
            check_offsets=t(check_point_offsets(cfg.half_extents, cfg.check_points)),
            collision_test=cfg.collision_test,
            goal_test=cfg.goal_test,
            sensor_obstacles=cfg.sensor_obstacles,
            sensor_heading=math.radians(cfg.sensor_heading),
            goal_bearing=cfg.goal_bearing,
        )


@functools.lru_cache(maxsize=16)
def gridded(
    points: tuple[tuple[float, float], ...],
    tolerance: float,
    cell: float,
    dtype: torch.dtype,
    device: str,
) -> tuple[torch.Tensor, tuple[float, float, float, int, int]]:
    """:func:`~sosrl.envs.geometry.points_near_cells` of ``points``, computed once per layout:
    every env of a layout (a test builds one per batch, and more as it drops finished worlds)
    shares the same read-only lists."""
    tensor = torch.tensor(points, dtype=dtype, device=device).reshape(-1, 2)
    return points_near_cells(tensor, tolerance, cell)


def check_point_offsets(
    half_extents: tuple[float, float], counts: tuple[int, int]
) -> list[tuple[float, float]]:
    """Box-frame offsets of the perimeter check points (SPEC §2, authors' column): ``n`` evenly
    spaced on each long side (y = ±b), corners included, and ``m`` evenly spaced strictly
    between the corners of each short side (x = ±a); each coordinate truncated towards zero
    to a whole pixel, as the authors' ``int``. (9, 3) on a 150 × 60 box: their 24 points, the
    long sides' at x = 75, 56, 37, 18, 0, -18, ..., the short sides' at y = -15, 0, 15."""
    a, b = half_extents
    n, m = counts
    along = [math.trunc(a - k * 2.0 * a / (n - 1)) for k in range(n)]
    across = [math.trunc(-b + k * 2.0 * b / (m + 1)) for k in range(1, m + 1)]
    return [
        *((float(x), float(side * b)) for side in (1, -1) for x in along),
        *((float(side * a), float(y)) for side in (1, -1) for y in across),
    ]


class Path(NamedTuple):
    """The poses of one step at its ``S`` substeps, each ``[S, E]``; the last row ends it."""

    x: torch.Tensor
    y: torch.Tensor
    theta: torch.Tensor

    def end(self) -> torch.Tensor:
        """End pose ``[E, 3]``."""
        return torch.stack((self.x[-1], self.y[-1], self.theta[-1]), dim=-1)


def step_motion(params: BoxPushingParams, pose: torch.Tensor, actions: torch.Tensor) -> Path:
    """Poses along one step from ``pose`` ``[E, 3]`` under ``actions`` ``[E, N]``.

    SPEC §2: Δp = push_distance · R(θ_start) · Σ dir_k and Δθ = Σ rot_k (each push a share 1/N
    of itself with ``push_scaling: mean``; less a heavy box's static friction, see
    :func:`static_friction`), applied linearly over the step; contact does not change the
    motion (the box's moment of inertia is large).
    """
    local = pushes_total(actions, params.push_table)  # [E, 3] box frame
    if params.friction is not None:
        local = static_friction(local, params.friction)
    cos, sin = torch.cos(pose[:, 2]), torch.sin(pose[:, 2])
    dx = cos * local[:, 0] - sin * local[:, 1]
    dy = sin * local[:, 0] + cos * local[:, 1]
    f = params.substep_fractions  # [S, 1]
    return Path(pose[:, 0] + f * dx, pose[:, 1] + f * dy, pose[:, 2] + f * local[:, 2])


def static_friction(local: torch.Tensor, friction: torch.Tensor) -> torch.Tensor:
    """A heavy box's motion from the step's net push ``local`` ``[E, 3]`` (box-frame
    translation, turn) under each world's static friction ``friction`` ``[E, 2]`` (px, rad):
    SPEC §2, the translation shortened by the first along its own direction and the turn
    brought towards zero by the second, each zero where it does not exceed its threshold.
    Opposite pushes cancel before the threshold applies; a world without friction keeps its
    push exactly."""
    tx, ty, spin = local[:, 0], local[:, 1], local[:, 2]
    move, turn = friction[:, 0], friction[:, 1]
    size = torch.hypot(tx, ty)  # elementwise: a world's numbers do not depend on the others'
    keep = torch.where(size > move, (size - move) / torch.where(size > 0, size, 1.0), 0.0)
    heavy = move > 0
    tx, ty = torch.where(heavy, tx * keep, tx), torch.where(heavy, ty * keep, ty)
    slowed = torch.where(spin.abs() > turn, spin - torch.sign(spin) * turn, 0.0)
    spin = torch.where(turn > 0, slowed, spin)
    return torch.stack((tx, ty, spin), dim=-1)


def region_points(pose: torch.Tensor, half_extents: tuple[float, float]) -> torch.Tensor:
    """World centres ``[..., 6, 2]`` of the six push regions of boxes at ``pose`` ``[..., 3]``."""
    units = pose.new_tensor(REGION_CENTRES)
    return to_world(units * pose.new_tensor(half_extents), pose)
