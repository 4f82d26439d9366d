"""The pymunk reference back-end of self-assembly (SPEC §3): real bodies, shapes and contacts.

All ``E`` worlds live in one ``pymunk.Space``, each offset far from the others so that they
never interact: a dynamic moving box, thick static walls around the 800 × 800 area, and the
static target. Pushes are ``apply_impulse_at_local_point`` calls at the regions' centres; a step
is ``substeps`` calls of ``Space.step``, and contact is pymunk's own collision detection: the
``begin`` callbacks (``Space.on_collision``) record the first wall or target contact of each
world and reject the collision response, so the box keeps its free motion as in the torch twin.
"""

from __future__ import annotations

import math

import numpy as np

from sosrl.envs.self_assembly.config import SelfAssemblyConfig
from sosrl.envs.self_assembly.dynamics import PUSH_DIRECTIONS, REGION_CENTRES

BOX, WALL, TARGET = 1, 2, 3
WALL_THICKNESS = 1000.0
SPACING = 4000.0
"""Distance between world origins: far more than a box can travel past a wall in one step."""


def _pymunk():
    import pymunk

    return pymunk


class PymunkWorlds:
    """``num_envs`` self-assembly worlds in one pymunk space (float64, CPU)."""

    def __init__(self, cfg: SelfAssemblyConfig, num_envs: int):
        pm = _pymunk()
        self.cfg, self.num_envs = cfg, num_envs
        self.space = pm.Space()
        self.space.damping = 1.0  # no damping (SPEC §3)
        # Every collision is rejected in its begin callback, so the solver never has a contact
        # to resolve: one iteration instead of ten changes nothing but the time per step.
        self.space.iterations = 1
        self.space.on_collision(BOX, WALL, begin=self._begin, data={"kind": "wall"})
        self.space.on_collision(BOX, TARGET, begin=self._begin, data={"kind": "target"})
        cols = max(1, math.ceil(math.sqrt(num_envs)))
        self.offsets = np.array(
            [((i % cols) * SPACING, (i // cols) * SPACING) for i in range(num_envs)]
        )
        self.bodies = []
        a, b = cfg.half_extents
        self._regions = [(ux * a, uy * b) for ux, uy in REGION_CENTRES]
        self._pushes = [(dx * cfg.impulse, dy * cfg.impulse) for dx, dy in PUSH_DIRECTIONS]
        for i in range(num_envs):
            ox, oy = self.offsets[i]
            body = pm.Body(cfg.mass, pm.moment_for_box(cfg.mass, cfg.box_size))
            shape = pm.Poly.create_box(body, cfg.box_size)
            shape.collision_type, shape.world = BOX, i
            self.space.add(body, shape)
            self.bodies.append(body)
            statics = [(WALL, v) for v in self._wall_boxes(ox, oy)]
            statics.append((TARGET, self._target_box(ox, oy)))
            for kind, verts in statics:
                static = pm.Poly(self.space.static_body, verts)
                static.collision_type, static.world = kind, i
                self.space.add(static)
        self._wall_hit = np.zeros(num_envs, dtype=bool)
        self._target_hit = np.zeros(num_envs, dtype=bool)

    def _wall_boxes(self, ox: float, oy: float) -> list[list[tuple[float, float]]]:
        w, h, t = *self.cfg.world_size, WALL_THICKNESS

        def rect(x0, y0, x1, y1):
            return [(ox + x0, oy + y0), (ox + x1, oy + y0), (ox + x1, oy + y1), (ox + x0, oy + y1)]

        return [
            rect(-t, -t, 0, h + t),
            rect(w, -t, w + t, h + t),
            rect(0, -t, w, 0),
            rect(0, h, w, h + t),
        ]

    def _target_box(self, ox: float, oy: float) -> list[tuple[float, float]]:
        x, y, deg = self.cfg.target_pose
        a, b = self.cfg.target_half_extents
        c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
        return [
            (ox + x + c * px - s * py, oy + y + s * px + c * py)
            for px, py in ((a, b), (-a, b), (-a, -b), (a, -b))
        ]

    def _begin(self, arbiter, space, data) -> None:
        box, other = arbiter.shapes
        if box.collision_type != BOX:
            box, other = other, box
        arbiter.process_collision = False  # contact ends the episode; the motion stays free
        if box.world != other.world:
            return  # another world's wall: never reached before this world's own contact
        if data["kind"] == "wall":
            self._wall_hit[box.world] = True
        else:
            self._target_hit[box.world] = True

    def set_state(self, worlds: np.ndarray, pose: np.ndarray, velocity: np.ndarray) -> None:
        """Place the boxes of ``worlds`` at ``pose`` ``[K, 3]`` with ``velocity`` ``[K, 3]``."""
        for k, i in enumerate(worlds.tolist()):
            body = self.bodies[i]
            body.position = (self.offsets[i, 0] + pose[k, 0], self.offsets[i, 1] + pose[k, 1])
            body.angle = float(pose[k, 2])
            body.velocity = (float(velocity[k, 0]), float(velocity[k, 1]))
            body.angular_velocity = float(velocity[k, 2])

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Poses and velocities ``[E, 3]`` of all boxes, in world coordinates."""
        pose = np.array([(b.position.x, b.position.y, b.angle) for b in self.bodies])
        vel = np.array([(b.velocity.x, b.velocity.y, b.angular_velocity) for b in self.bodies])
        pose[:, :2] -= self.offsets
        return pose, vel

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Push, then simulate one step; returns the pose at the first contact (or the end),
        the velocity, and the wall and target contact flags, ``[E, 3]``, ``[E, 3]``, ``[E]``."""
        for body, row in zip(self.bodies, actions.tolist(), strict=True):
            for a in row:
                body.apply_impulse_at_local_point(self._pushes[a], self._regions[a])
        e = self.num_envs
        ended = np.zeros(e, dtype=bool)
        wall, target = np.zeros(e, dtype=bool), np.zeros(e, dtype=bool)
        pose_end = np.zeros((e, 3))
        dt = self.cfg.step_time / self.cfg.substeps
        for _ in range(self.cfg.substeps):
            self._wall_hit[:] = False
            self._target_hit[:] = False
            self.space.step(dt)
            new = (self._wall_hit | self._target_hit) & ~ended
            for i in np.flatnonzero(new).tolist():
                body = self.bodies[i]
                pose_end[i] = (
                    body.position.x - self.offsets[i, 0],
                    body.position.y - self.offsets[i, 1],
                    body.angle,
                )
            wall |= self._wall_hit & new
            target |= self._target_hit & new
            ended |= new
        pose, vel = self.state()
        pose_end[~ended] = pose[~ended]
        return pose_end, vel, wall, target
