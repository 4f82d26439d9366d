"""Parameters of the T-shape self-assembly task (SPEC §3), with the spec's defaults."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Literal

import torch

from sosrl.config import check
from sosrl.envs.geometry import overlap_gap


@dataclass(frozen=True)
class SelfAssemblyConfig:
    """Geometry, physics, sensor, reward and episode limits of self-assembly (SPEC §3).

    Lengths in world pixels (1 px = 1 m), angles in degrees, time in seconds.
    """

    world_size: tuple[float, float] = (800.0, 800.0)
    """World width and height; the four edges are walls."""
    box_size: tuple[float, float] = (60.0, 150.0)
    """Moving box width (along its x-axis) and length."""
    mass: float = 1.0
    target_size: tuple[float, float] = (60.0, 210.0)
    """Static target width (along its x-axis) and length."""
    target_pose: tuple[float, float, float] = (560.0, 400.0, 0.0)
    box_start: tuple[float, float, float] = (200.0, 400.0, 0.0)
    impulse: float = 1.0
    """N·s of one push, at the region's centre along the inward normal."""
    push_scaling: Literal["sum", "mean"] = "sum"
    """How the team's pushes combine (SPEC §3): ``sum`` (the paper's: every agent gives the box
    its impulse) or ``mean`` (each gives impulse / N: a bigger team is not a stronger one)."""
    step_time: float = 1.0
    """Simulated seconds per step after the pushes."""
    substeps: int = 10
    """Contact is tested at the end of each of these equal parts of a step."""
    sensor_range: float = 200.0
    velocity_scale: float = 100.0
    """Observation holds v / velocity_scale."""
    distance_scale: float = 0.02
    """R_dis = (D_old − D_new) · distance_scale."""
    rotation_offset: float = 0.98
    rotation_scale: float = 0.1
    """R_rot = (cos(α2 − α1) − rotation_offset) · rotation_scale."""
    w_f: float = 1.0
    collision_reward: float = -10.0
    goal_reward: float = 100.0
    """R_goal = goal_reward · |sin α| · |cos β| on touching the target."""
    max_steps: int = 500
    backend: Literal["torch", "pymunk"] = "torch"
    """Physics: the batched torch twin or the pymunk reference (CPU)."""

    PER_WORLD: ClassVar[tuple[str, ...]] = (
        "w_f",
        "distance_scale",
        "rotation_offset",
        "rotation_scale",
        "collision_reward",
        "goal_reward",
        "max_steps",
    )
    """Fields that may differ between the worlds of one env (they change no tensor's shape):
    the reward parameters and the time limit."""

    @property
    def half_extents(self) -> tuple[float, float]:
        return (self.box_size[0] / 2.0, self.box_size[1] / 2.0)

    @property
    def target_half_extents(self) -> tuple[float, float]:
        return (self.target_size[0] / 2.0, self.target_size[1] / 2.0)

    @property
    def moment(self) -> float:
        """Moment of inertia of a uniform box (pymunk's ``moment_for_box``): 2175 by default."""
        w, h = self.box_size
        return self.mass * (w * w + h * h) / 12.0

    @property
    def goal(self) -> tuple[float, float]:
        """Goal point: where the moving box's centre sits in a perfect T, on the target's side
        facing −x of the target frame (SPEC §3: (455, 400) by default)."""
        x, y, deg = self.target_pose
        offset = self.target_size[0] / 2.0 + self.box_size[1] / 2.0
        c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
        return (x - offset * c, y - offset * s)

    def validate(self, prefix: str = "") -> None:
        p = f"{prefix}." if prefix else ""
        width, height = self.world_size
        check(width > 0 and height > 0, f"{p}world_size", self.world_size, "must be positive")
        check(min(self.box_size) > 0, f"{p}box_size", self.box_size, "must be positive")
        check(min(self.target_size) > 0, f"{p}target_size", self.target_size, "must be positive")
        check(self.mass > 0, f"{p}mass", self.mass, "must be positive")
        check(self.impulse >= 0, f"{p}impulse", self.impulse, "must be non-negative")
        check(self.step_time > 0, f"{p}step_time", self.step_time, "must be positive")
        check(self.substeps >= 1, f"{p}substeps", self.substeps, "must be an integer >= 1")
        check(self.sensor_range > 0, f"{p}sensor_range", self.sensor_range, "must be positive")
        check(
            self.velocity_scale > 0, f"{p}velocity_scale", self.velocity_scale, "must be positive"
        )
        check(self.max_steps >= 1, f"{p}max_steps", self.max_steps, "must be an integer >= 1")
        for name, pose, half in (
            ("box_start", self.box_start, self.half_extents),
            ("target_pose", self.target_pose, self.target_half_extents),
        ):
            x, y, deg = pose
            c, s = abs(math.cos(math.radians(deg))), abs(math.sin(math.radians(deg)))
            rx, ry = half[0] * c + half[1] * s, half[0] * s + half[1] * c
            check(
                rx < x < width - rx and ry < y < height - ry,
                f"{p}{name}",
                pose,
                "the box must lie clear of the walls",
            )
        check(
            self._start_gap() > 0,
            f"{p}box_start",
            self.box_start,
            f"the box must start clear of the target (target_pose {self.target_pose}): touching "
            "it would end every episode at its first step",
        )

    def push_impulse(self, n_agents: int) -> float:
        """The impulse of one agent's push in a team of ``n_agents`` (``push_scaling``)."""
        return self.impulse / n_agents if self.push_scaling == "mean" else self.impulse

    def largest_team(self) -> int | None:
        """The largest team this layout holds (None: any): random pushes of a team of N — ε = 1
        at the start of training — give the box, typically, √N pushes' velocity (SPEC §3:
        Δv = J/m each); in its first step it must travel less than the gap between its start
        and the nearest wall or the target, or nearly every episode ends there."""
        reach = self.impulse / self.mass * self.step_time  # one push's travel in one step
        if reach == 0 or self.push_scaling == "mean":
            return None  # a team gives the box one push's worth a step at most
        x, y, deg = self.box_start
        c, s = abs(math.cos(math.radians(deg))), abs(math.sin(math.radians(deg)))
        a, b = self.half_extents
        rx, ry = a * c + b * s, a * s + b * c
        width, height = self.world_size
        gap = min(x - rx, width - x - rx, y - ry, height - y - ry, self._start_gap())
        return max(1, math.ceil((gap / reach) ** 2) - 1)

    def _start_gap(self) -> float:
        """How far the box at ``box_start`` is from touching the target (SPEC §3 geometry)."""
        x, y, deg = self.box_start
        tx, ty, tdeg = self.target_pose
        theta = torch.tensor(math.radians(deg), dtype=torch.float64)
        gap = overlap_gap(
            torch.tensor(x, dtype=torch.float64),
            torch.tensor(y, dtype=torch.float64),
            theta.cos(),
            theta.sin(),
            self.half_extents,
            (tx, ty, math.radians(tdeg)),
            self.target_half_extents,
        )
        return float(gap)
