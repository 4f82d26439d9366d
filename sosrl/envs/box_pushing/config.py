"""Parameters of the box-pushing task (SPEC §2), with the spec's defaults.

Every value marked [ours] in the spec lives here so that a user can change it from YAML or the
command line (``env.substeps=10``). :meth:`BoxPushingConfig.validate` rejects layouts that cannot
be run (a box that starts in a wall, a goal outside the world, ...) before anything is computed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, get_args

from sosrl.config import check

GoalTest = Literal["outline", "check_points"]
CollisionTest = Literal["path", "check_points"]
SensorObstacles = Literal["extent", "centre"]
GoalBearing = Literal["box_to_goal", "goal_in_box"]
RotationReward = Literal["goal_angle", "heading"]
GoalAndCollision = Literal["collision", "success"]
"""The variants of the task's rules (SPEC §2, the paper's text or the authors'), each one type:
the config's fields, the env's constants (:class:`~sosrl.envs.box_pushing.dynamics.
BoxPushingParams`, :class:`~sosrl.envs.box_pushing.reward.BoxPushingRewards`) and the tables
that pick a rule by them (:mod:`~sosrl.envs.box_pushing.contact`) share them."""


def check_variants(obj: Any, variants: dict[str, Any]) -> None:
    """Refuse a field of ``obj`` that holds none of its variant type's values (ValueError
    naming it): the env's constants are built with known variants only, so that no rule
    silently matches nothing."""
    for field, kind in variants.items():
        value = getattr(obj, field)
        if value not in get_args(kind):
            raise ValueError(f"{field} must be one of {get_args(kind)}, got {value!r}")


@dataclass(frozen=True)
class BoxPushingConfig:
    """Geometry, kinematics, reward and episode limits of box-pushing (SPEC §2).

    Lengths are world pixels, angles degrees (converted to radians inside the env).
    """

    layout: Literal["default", "two_obstacles", "gap", "rotated", "authors", "authors_wide"] = (
        "default"
    )
    """A named layout (:mod:`sosrl.envs.box_pushing.layouts`): its values fill ``box_start``,
    ``obstacles``, ``goal``, ``goal_line_x``, ``walls`` and ``wall_points`` where the config
    leaves them out. ``authors``: the authors' implementation (SPEC §2, its column)."""
    world_size: tuple[float, float] = (600.0, 480.0)
    """World width and height; the four edges are walls."""
    box_size: tuple[float, float] = (225.0, 90.0)
    """Box length (along its x-axis) and width."""
    box_start: tuple[float, float, float] = (130.0, 240.0, 90.0)
    """Start pose of the box: centre x, centre y, angle in degrees."""
    obstacles: tuple[tuple[float, float, float], ...] = ((330.0, 240.0, 10.0),)
    """Disc obstacles as (x, y, radius); may be empty."""
    goal: tuple[float, float] = (520.0, 240.0)
    """Goal point: the distance reward measures the box centre's distance to it."""
    goal_line_x: float = 520.0
    """Success when the box outline reaches x >= goal_line_x (``goal_test: outline``), or when a
    check point passes x > goal_line_x (``goal_test: check_points``)."""
    walls: Literal["edges", "points"] = "edges"
    """What the walls are (SPEC §2): the world's four ``edges`` (the paper's text), or the
    sampled ``points`` of ``wall_points`` (the authors' implementation: no edge is a wall)."""
    wall_points: tuple[tuple[float, float], ...] = ()
    """The walls as (x, y) sample points, with ``walls: points`` (the ``authors`` layout gives
    its 160)."""
    wall_tolerance: float = 5.0
    """With ``walls: points``: a wall point closer than this to the box is a collision, px."""
    goal_test: GoalTest = "outline"
    """How success is tested (SPEC §2, "Episode end"): the ``outline`` at every substep (max
    corner x >= goal_line_x), or any of the check points at the step's end pose beyond the line
    (x > goal_line_x, the authors')."""
    collision_test: CollisionTest = "path"
    """How collisions are tested (SPEC §2): the ``path`` — the outline at every substep touches
    an obstacle disc, a wall edge, or comes within ``wall_tolerance`` of a wall point; or the
    ``check_points`` at the step's end pose only (the authors'): one strictly inside an
    obstacle's radius, at or past a wall edge, or strictly within ``wall_tolerance`` of a wall
    point."""
    check_points: tuple[int, int] = (9, 3)
    """The box's perimeter check points (SPEC §2): points on each long side, corners included,
    spaced evenly; points strictly between the corners of each short side. (9, 3): the
    authors' 24. Box-frame offsets are truncated towards zero to whole pixels, as theirs."""
    sensor_obstacles: SensorObstacles = "extent"
    """What of an obstacle the sensor sees (SPEC §2, "Observation"): any point of its disc
    (``extent``), or only its centre (``centre``, the authors'). Wall points are always seen as
    points, wall edges exactly."""
    sensor_heading: float = 0.0
    """The axis from which the sensor's sectors and the goal angle are measured, in degrees
    counter-clockwise from the box x-axis (its length). The authors measure from the box's
    width axis, -90 for their upright start (SPEC §2)."""
    goal_bearing: GoalBearing = "box_to_goal"
    """s9's angle (SPEC §2): the sensor axis relative to the centre-to-goal direction
    (``box_to_goal``, the paper's text) or the goal's direction in the sensor's frame
    (``goal_in_box``, the authors'): the same angle of opposite sign."""
    sensor_range: float = 150.0
    """Radius of the 8 sensor sectors around the box centre."""
    push_distance: float = 5.0
    """Translation of one push along its direction, px."""
    push_rotation: float = 5.0
    """Rotation of one push at a quarter point, degrees."""
    push_threshold: float = 0.0
    """k, a heavy box's static friction in pushes (SPEC §2): the box translates only by what
    the step's net push exceeds k pushes' worth (``k · push_distance``), along the net push,
    and turns only by what its net turn exceeds ``k · push_rotation``. 0: the paper's box."""
    push_scaling: Literal["sum", "mean"] = "sum"
    """How the team's pushes combine (SPEC §2): ``sum`` (the paper's: N pushes move the box N
    times as far) or ``mean`` (averaged: a bigger team is not a faster one)."""
    substeps: int = 5
    """Interpolated poses per step on which contact and goal are tested (end pose included)."""
    weights: tuple[float, float, float, float] = (0.6, 0.1, 0.1, 0.2)
    """w1..w4 of R = w1·R_dis + w2·W_f·R_rot + w3·R_col + w4·R_goal."""
    w_f: float = 1.0
    """W_f, the extra weight of the rotation reward."""
    distance_scale: float = 2.5
    """R_dis = (D_old - D_new) · distance_scale."""
    rotation_offset: float = 0.98
    """R_rot = cos(α2 - α1) - rotation_offset."""
    rotation_reward: RotationReward = "goal_angle"
    """α of R_rot (SPEC §2): the goal angle θ_g (the paper's text), or the box's heading, so
    that R_rot = cos(Δθ) - rotation_offset for the step's own turn Δθ (the authors')."""
    collision_reward: float = -900.0
    """R_col on a collision."""
    goal_reward: float = 900.0
    """R_goal on success."""
    goal_and_collision: GoalAndCollision = "collision"
    """A step that both reaches the goal and collides (SPEC §2 tie rule): a ``collision`` (no
    goal reward), or a ``success`` paid both rewards (the authors')."""
    max_steps: int = 500
    """Episode length at which the episode is truncated (not terminated)."""
    distance_input: bool = False
    """Append the distance to the goal (divided by the world diagonal) as a 10th input."""

    PER_WORLD: ClassVar[tuple[str, ...]] = (
        "push_threshold",
        "weights",
        "w_f",
        "distance_scale",
        "rotation_offset",
        "collision_reward",
        "goal_reward",
        "max_steps",
    )
    """Fields that may differ between the worlds of one env (they change no tensor's shape):
    the heavy box's threshold, the reward parameters and the time limit."""

    @property
    def half_extents(self) -> tuple[float, float]:
        return (self.box_size[0] / 2.0, self.box_size[1] / 2.0)

    @property
    def observation_size(self) -> int:
        return 10 if self.distance_input else 9

    def validate(self, prefix: str = "") -> None:
        """Raise :class:`~sosrl.config.ConfigError` naming the first invalid field."""
        p = f"{prefix}." if prefix else ""
        width, height = self.world_size
        check(width > 0 and height > 0, f"{p}world_size", self.world_size, "must be positive")
        check(min(self.box_size) > 0, f"{p}box_size", self.box_size, "must be positive")
        for i, (x, y, r) in enumerate(self.obstacles):
            field = f"{p}obstacles[{i}]"
            check(r > 0, field, (x, y, r), "radius must be positive")
            check(0 <= x <= width and 0 <= y <= height, field, (x, y, r), "must lie in the world")
        gx, gy = self.goal
        check(0 < gx < width and 0 < gy < height, f"{p}goal", self.goal, "must lie in the world")
        check(
            0 < self.goal_line_x < width,
            f"{p}goal_line_x",
            self.goal_line_x,
            f"must lie inside the world (0, {width})",
        )
        check(
            self.walls == "edges" or len(self.wall_points) > 0,
            f"{p}wall_points",
            self.wall_points,
            "needs at least one point with walls: points",
        )
        check(
            self.wall_tolerance > 0, f"{p}wall_tolerance", self.wall_tolerance, "must be positive"
        )
        long_side, short_side = self.check_points
        check(
            long_side >= 2 and short_side >= 0,
            f"{p}check_points",
            self.check_points,
            "needs >= 2 points on each long side (its corners) and >= 0 between the corners of "
            "each short side",
        )
        check(
            math.isfinite(self.sensor_heading),
            f"{p}sensor_heading",
            self.sensor_heading,
            "must be a finite angle in degrees",
        )
        check(self.sensor_range > 0, f"{p}sensor_range", self.sensor_range, "must be positive")
        check(
            self.push_distance >= 0, f"{p}push_distance", self.push_distance, "must be non-negative"
        )
        check(
            self.push_threshold >= 0,
            f"{p}push_threshold",
            self.push_threshold,
            "must be non-negative (pushes of static friction)",
        )
        check(
            self.push_scaling == "sum" or self.push_threshold < 1,
            f"{p}push_threshold",
            self.push_threshold,
            "must be below 1 with push_scaling=mean: an averaged push is one push's worth at "
            "most, so the box would never move",
        )
        check(self.substeps >= 1, f"{p}substeps", self.substeps, "must be an integer >= 1")
        check(self.max_steps >= 1, f"{p}max_steps", self.max_steps, "must be an integer >= 1")
        self._validate_start(p)

    def _validate_start(self, p: str) -> None:
        """The start pose must be free: inside the walls, off the obstacles, short of the goal
        line, with the goal point ahead of the box."""
        x = self.box_start[0]
        reach_x, _ = self._reach()
        field = f"{p}box_start"
        for name, gap in self._start_gaps():
            check(gap > 0, field, self.box_start, f"the box must start clear of {name}")
        check(
            x + reach_x < self.goal_line_x,
            field,
            self.box_start,
            "the box must start short of the goal line",
        )
        # The distance reward pulls the box centre towards the goal point; one behind the box
        # would reward pushing it away from the goal line (SPEC §2).
        check(
            self.goal[0] > x + reach_x,
            f"{p}goal",
            self.goal,
            f"must lie ahead of the box (x beyond its start's front edge, {x + reach_x:g})",
        )

    def _reach(self) -> tuple[float, float]:
        """Half-width and half-height of the start box's axis-aligned bounding box."""
        _, _, deg = self.box_start
        a, b = self.half_extents
        c, s = abs(math.cos(math.radians(deg))), abs(math.sin(math.radians(deg)))
        return a * c + b * s, a * s + b * c

    def _start_gaps(self) -> list[tuple[str, float]]:
        """Each wall's and obstacle's distance from the box outline at its start pose, px."""
        x, y, deg = self.box_start
        a, b = self.half_extents
        reach_x, reach_y = self._reach()
        width, height = self.world_size
        cos, sin = math.cos(math.radians(deg)), math.sin(math.radians(deg))
        if self.walls == "edges":
            walls = min(x - reach_x, width - x - reach_x, y - reach_y, height - y - reach_y)
        else:  # the nearest wall point's distance from the outline, less the tolerance
            walls = min(
                _box_distance(px - x, py - y, cos, sin, a, b) for px, py in self.wall_points
            )
            walls -= self.wall_tolerance
        gaps = [("the walls", walls)]
        for i, (ox, oy, r) in enumerate(self.obstacles):
            gaps.append((f"obstacles[{i}]", _box_distance(ox - x, oy - y, cos, sin, a, b) - r))
        return gaps

    def largest_team(self) -> int | None:
        """The largest team this layout holds (None: any): a team whose random pushes — ε = 1
        at the start of training, each push one of the six of SPEC §2 with mean zero — move
        the box √N · push_distance in a step, typically, must move it less than the gap between
        its start and the nearest wall or obstacle; a larger one ends nearly every episode in
        a collision at its first step."""
        if self.push_distance == 0 or self.push_scaling == "mean":
            return None  # a team moves the box one push's worth a step at most
        gap = min(g for _, g in self._start_gaps())
        return max(1, math.ceil((gap / self.push_distance) ** 2) - 1)


def _box_distance(dx: float, dy: float, cos: float, sin: float, a: float, b: float) -> float:
    """Distance from a point at ``(dx, dy)`` from a box's centre to the box of half-extents
    ``(a, b)`` turned by the angle of ``cos, sin`` (0 inside)."""
    lx, ly = cos * dx + sin * dy, -sin * dx + cos * dy
    return math.hypot(max(abs(lx) - a, 0.0), max(abs(ly) - b, 0.0))
