"""Box-pushing's collision and goal tests (SPEC §2, "Episode end"), as pure batched functions.

Two ways to test each, chosen by the config (``collision_test``, ``goal_test``):

- ``path`` / ``outline`` (the paper's text): the box's outline at every substep of the step —
  touching an obstacle's disc, reaching a wall edge, coming within ``wall_tolerance`` of a
  wall point; reaching the goal line.
- ``check_points`` (the authors' implementation): the box's perimeter check points at the
  step's end pose only — one strictly inside an obstacle's radius of its centre, at or past a
  wall edge, strictly within ``wall_tolerance`` of a wall point; one strictly beyond the goal
  line. What passes between check points, or through a wall between two of its samples, is not
  seen: the authors' walls leak, and so do these.

Shapes: ``E`` worlds, ``S`` substeps, ``C`` check points, ``P`` wall points. Every test is
elementwise, then a reduction by ``amin``/``amax``, which rounds nothing: a world's outcome
does not depend on how many worlds are tested beside it.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from sosrl.envs.box_pushing.config import CollisionTest, GoalTest
from sosrl.envs.box_pushing.dynamics import BoxPushingParams, Path
from sosrl.envs.geometry import box_reach, near_points, point_box_sqdist, to_world


def contact_along(params: BoxPushingParams, path: Path) -> tuple[torch.Tensor, torch.Tensor]:
    """Collision and goal tests of the step whose substep poses are ``path`` → ``([E], [E])``
    bool: whether the box collided, and whether it reached the goal (the config's tests, from
    :data:`COLLISION_TESTS` and :data:`GOAL_TESTS`)."""
    points = None
    if CHECK_POINTS in (params.collision_test, params.goal_test):
        points = check_points(params, path.end())  # [E, C, 2]
    collided = COLLISION_TESTS[params.collision_test](params, path, points)
    reached = GOAL_TESTS[params.goal_test](params, path, points)
    return collided, reached


def outline_reaches(params: BoxPushingParams, path: Path, points=None) -> torch.Tensor:
    """``[E]``: at some substep of ``path`` the outline reaches the goal line (x ≥ line)."""
    cos, sin = torch.cos(path.theta), torch.sin(path.theta)
    reach_x, _ = box_reach(cos, sin, params.half_extents)
    return (path.x + reach_x).amax(dim=0) >= params.goal_line_x


def points_reach(params: BoxPushingParams, path: Path, points: torch.Tensor) -> torch.Tensor:
    """``[E]``: a check point of the end pose ``points`` ``[E, C, 2]`` lies beyond the goal line
    (x > line, strictly)."""
    return points[..., 0].amax(dim=-1) > params.goal_line_x


def check_points(params: BoxPushingParams, pose: torch.Tensor) -> torch.Tensor:
    """World positions ``[E, C, 2]`` of the perimeter check points of boxes at ``pose``
    ``[E, 3]`` (offsets: :func:`~sosrl.envs.box_pushing.dynamics.check_point_offsets`)."""
    return to_world(params.check_offsets, pose)


def outline_collides(params: BoxPushingParams, path: Path) -> torch.Tensor:
    """``[E]``: at some substep of ``path`` the outline touches a wall edge (a corner at or past
    it) or an obstacle (the disc centre's distance to the box <= its radius), or lies within
    ``wall_tolerance`` of a wall point (strictly)."""
    cos, sin = torch.cos(path.theta), torch.sin(path.theta)  # [S, E]
    x, y, half = path.x, path.y, params.half_extents
    if params.wall_points is None:
        # Signed clearance to the walls, then to each obstacle (squared): contact where <= 0.
        reach_x, reach_y = box_reach(cos, sin, half)
        width, height = params.world_size
        clearance = torch.minimum(x - reach_x, width - x - reach_x)
        clearance = torch.minimum(clearance, torch.minimum(y - reach_y, height - y - reach_y))
        hit = clearance.amin(dim=0) <= 0.0
    else:
        px = params.wall_points[:, 0, None, None]  # [P, 1, 1] against poses [S, E]
        py = params.wall_points[:, 1, None, None]
        sqdist = point_box_sqdist(px, py, x, y, cos, sin, half)  # [P, S, E]
        hit = sqdist.amin(dim=1).amin(dim=0) < params.wall_tolerance**2
    for ox, oy, r in params.discs:
        sqdist = point_box_sqdist(ox, oy, x, y, cos, sin, half)
        hit = hit | (sqdist.amin(dim=0) <= r * r)
    return hit


def points_collide(params: BoxPushingParams, points: torch.Tensor) -> torch.Tensor:
    """``[E]``: a check point of ``points`` ``[E, C, 2]`` lies strictly within an obstacle's
    radius of its centre, at or past a wall edge, or strictly within ``wall_tolerance`` of a
    wall point."""
    px, py = points[..., 0], points[..., 1]  # [E, C]
    if params.wall_points is None:
        width, height = params.world_size
        edge = torch.minimum(torch.minimum(px, width - px), torch.minimum(py, height - py))
        hit = edge.amin(dim=-1) <= 0.0
    else:
        # Each check point against the wall points near its grid cell only: the same answer as
        # against all of them, at a few per point instead of 160.
        lists, grid = params.wall_grid
        hit = near_points(px, py, lists, grid, params.wall_tolerance).any(dim=-1)
    for ox, oy, r in params.discs:
        dx, dy = px - ox, py - oy
        hit = hit | ((dx * dx + dy * dy).amin(dim=-1) < r * r)
    return hit


CHECK_POINTS = "check_points"
"""The authors' tests' name, in both :data:`CollisionTest` and :data:`GoalTest`: the end
pose's check points are computed once for either."""

COLLISION_TESTS: dict[CollisionTest, Callable[..., torch.Tensor]] = {
    "path": lambda params, path, points: outline_collides(params, path),
    CHECK_POINTS: lambda params, path, points: points_collide(params, points),
}
"""``collision_test`` → its test ``(params, path, points) → [E]`` (SPEC §2)."""

GOAL_TESTS: dict[GoalTest, Callable[..., torch.Tensor]] = {
    "outline": outline_reaches,
    CHECK_POINTS: points_reach,
}
"""``goal_test`` → its test ``(params, path, points) → [E]`` (SPEC §2). A test holds that both
tables hold every variant of their type, no more."""
