"""The pymunk reference back-end of self-assembly (SPEC §3): real bodies, shapes and contacts.

Every world is a dynamic moving box, thick static walls around the 800 × 800 area and the static
target, offset far from all other worlds so that none ever interact; the worlds are grouped into
``pymunk.Space`` objects of :data:`WORLDS_PER_SPACE`. A step is ``substeps`` calls of
``Space.step`` on each space, and contact is pymunk's own collision detection at every substep:
the ``begin`` callbacks (``Space.on_collision``) record the first wall or target contact of each
world and reject the collision response, so the box keeps its free motion as in the torch twin.

Why the bodies are read and written in bulk: a step used to spend more time in per-body Python
calls (five ``apply_impulse_at_local_point`` per world, six property reads per world to read the
state) than in pymunk itself. :mod:`pymunk.batch` reads or writes every body of a space in one
native call, through buffers numpy views, so

* the state of all boxes is one ``get_space_bodies`` call per space
  (:meth:`PymunkWorlds._records`);
* the pushes are Chipmunk's ``cpBodyApplyImpulseAtLocalPoint`` arithmetic done for all worlds
  at once in numpy, operation for operation and agent after agent as the per-body calls do
  (:func:`apply_impulses`), and the new velocities go back with one ``set_space_bodies`` call
  per space; the numbers are the ones pymunk's method gives (a test holds them to it);
* placing reset boxes is one read and one write of all bodies (rewriting a body's own pose
  recomputes the same transform, so the worlds not reset do not change).

The motion itself stays pymunk's: every body is integrated by ``Space.step`` at every substep,
and every contact is found by its collision detection at every substep; no broad phase of ours
decides which worlds are tested. None is needed: with the bulk calls most of a step's time is
``Space.step``'s own per-body work (integration, shape and spatial-index updates), which
skipping contact tests would mostly not remove (``sosrl bench`` measures it). Python
runs per world only for the worlds whose box just made contact. Sleeping stays off (pymunk's
default), so the native body order, which the bulk calls follow, never changes after the spaces
are built.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from sosrl.envs.self_assembly.config import SelfAssemblyConfig
from sosrl.envs.self_assembly.dynamics import PUSH_DIRECTIONS, REGION_CENTRES

if TYPE_CHECKING:
    import pymunk

BOX, WALL, TARGET = 1, 2, 3
WALL_THICKNESS = 1000.0
SPACING = 4000.0
"""Distance between world origins: far more than a box can travel past a wall in one step."""
WORLDS_PER_SPACE = 256
"""Worlds per ``pymunk.Space``. Worlds never interact, so how they are grouped changes no
number (a test holds it), only the time: a ``Space.step`` costs more per world in bigger spaces
(the spatial indexes get deeper and fall out of the caches), while each extra space adds a call
from Python per substep; a few hundred worlds a space balance the two."""
GRID = 16
"""Worlds per row of the grid the worlds are laid out on (world ``i`` at column ``i mod 16``,
row ``i // 16``). A world's float64 arithmetic depends on where it lies, so world ``i`` steps
alike in envs of any size, but not at another index: cells on this back-end do not pack."""


def _pymunk():
    import pymunk

    return pymunk


def apply_impulses(
    pose: np.ndarray,
    velocity: np.ndarray,
    actions: np.ndarray,
    impulses: np.ndarray,
    points: np.ndarray,
    m_inv: float,
    i_inv: float,
) -> np.ndarray:
    """Velocities ``[E, 3]`` after every agent's push (SPEC §3: the pushes, then the motion).

    ``pose`` ``[E, 3]`` is the bodies' position (space coordinates) and angle, ``velocity``
    ``[E, 3]`` their (vx, vy, ω), ``actions`` ``[E, N]`` index the box-frame ``impulses`` and
    their local ``points`` (``[A, 2]`` each). This is Chipmunk's
    ``cpBodyApplyImpulseAtLocalPoint`` for all bodies at once, in its order of operations so
    that the numbers are the ones pymunk's method gives: the impulse and the point go through
    the body transform (rotation, then translation), the arm is that world point minus the
    centre of gravity (the body origin here), then ``v += J / m`` and ``ω += (r × J) / I``, agent
    after agent.
    """
    x, y, theta = pose[:, 0:1], pose[:, 1:2], pose[:, 2:3]
    cos, sin = np.cos(theta), np.sin(theta)
    jx, jy = impulses[:, 0][actions], impulses[:, 1][actions]
    px, py = points[:, 0][actions], points[:, 1][actions]
    # cpTransformVect and cpTransformPoint with a = d = cos, b = sin, c = −sin, t = (x, y).
    wjx, wjy = cos * jx - sin * jy, sin * jx + cos * jy
    rx = (cos * px - sin * py + x) - x
    ry = (sin * px + cos * py + y) - y
    dvx, dvy, dw = wjx * m_inv, wjy * m_inv, i_inv * (rx * wjy - ry * wjx)
    vx, vy, w = velocity[:, 0].copy(), velocity[:, 1].copy(), velocity[:, 2].copy()
    for k in range(actions.shape[1]):  # agent after agent, as the per-body calls add them
        vx += dvx[:, k]
        vy += dvy[:, k]
        w += dw[:, k]
    return np.stack((vx, vy, w), axis=-1)


class PymunkWorlds:
    """``num_envs`` self-assembly worlds in pymunk spaces of :data:`WORLDS_PER_SPACE` worlds
    each (float64, CPU)."""

    def __init__(self, cfg: SelfAssemblyConfig, num_envs: int, n_agents: int = 1):
        pm = _pymunk()
        from pymunk import batch

        self._batch = batch
        self.cfg, self.num_envs = cfg, num_envs
        # A world's place depends on its index alone, not on how many worlds there are or how
        # they are grouped into spaces: its float64 arithmetic, and so its results, are the
        # same in any env.
        index = np.arange(num_envs)
        self.offsets = np.stack((index % GRID, index // GRID), axis=-1) * SPACING
        self.bodies: list[pymunk.Body] = []
        moment = pm.moment_for_box(cfg.mass, cfg.box_size)
        # Chipmunk keeps 1/m and 1/I, computed once as here (cpBodySetMass, cpBodySetMoment).
        self._m_inv, self._i_inv = 1.0 / cfg.mass, 1.0 / moment
        a, b = cfg.half_extents
        self._regions = np.array([(ux * a, uy * b) for ux, uy in REGION_CENTRES])
        impulse = cfg.push_impulse(n_agents)  # SPEC §3 push scaling
        self._pushes = np.array([(dx * impulse, dy * impulse) for dx, dy in PUSH_DIRECTIONS])
        self.spaces: list[pymunk.Space] = []
        for i in range(num_envs):
            if i % WORLDS_PER_SPACE == 0:
                self.spaces.append(self._new_space())
            space = self.spaces[-1]
            ox, oy = self.offsets[i]
            body = pm.Body(cfg.mass, moment)
            shape = pm.Poly.create_box(body, cfg.box_size)
            shape.collision_type, shape.world = BOX, i
            space.add(body, shape)
            self.bodies.append(body)
            statics = [(WALL, v) for v in self._wall_boxes(ox, oy)]
            statics.append((TARGET, self._target_box(ox, oy)))
            for kind, verts in statics:
                static = pm.Poly(space.static_body, verts)
                static.collision_type, static.world = kind, i
                space.add(static)
        self._hits: list[tuple[int, bool]] = []
        """``(world, is_target)`` of each contact begun during the current substep."""
        self._init_bulk()

    def _new_space(self) -> pymunk.Space:
        space = _pymunk().Space()
        space.damping = 1.0  # no damping (SPEC §3)
        # Every collision is rejected in its begin callback, so the solver never has a contact
        # to resolve: one iteration instead of ten changes nothing but the time per step.
        space.iterations = 1
        space.on_collision(BOX, WALL, begin=self._begin, data=False)
        space.on_collision(BOX, TARGET, begin=self._begin, data=True)
        return space

    def _init_bulk(self) -> None:
        """Record layout and native order of the bodies for :mod:`pymunk.batch`.

        The bulk calls visit every body of a space (the space's static body too) in native
        order; reading the spaces one after another into one buffer gives one record array, and
        ``BODY_ID`` says which record is which world's box.
        """
        batch = self._batch
        fields = batch.BodyFields
        self._fields = fields.ANGLE | fields.POSITION | fields.VELOCITY | fields.ANGULAR_VELOCITY
        self._velocity_fields = fields.VELOCITY | fields.ANGULAR_VELOCITY
        layout = batch.get_body_layout(self._fields)
        self._stride = layout.float_stride
        angle, position = layout[fields.ANGLE][0], layout[fields.POSITION][0]
        velocity, spin = layout[fields.VELOCITY][0], layout[fields.ANGULAR_VELOCITY][0]
        self._pose_cols = np.array([position, position + 1, angle])
        self._vel_cols = np.array([velocity, velocity + 1, spin])
        vlayout = batch.get_body_layout(self._velocity_fields)
        v, s = vlayout[fields.VELOCITY][0], vlayout[fields.ANGULAR_VELOCITY][0]
        self._vel_only_cols = np.array([v, v + 1, s])

        order, blocks = [], []  # every record's body id; each space's block of records
        for space in self.spaces:
            ids = batch.Buffer()
            batch.get_space_bodies(space, fields.BODY_ID, ids)
            start = len(order)
            order += np.frombuffer(ids.int_buf(), dtype=np.uintp).tolist()
            blocks.append(slice(start, len(order)))
        row_of = {body_id: row for row, body_id in enumerate(order)}
        self._n_records = len(order)
        self._rows = np.array([row_of[body.id] for body in self.bodies], dtype=np.intp)
        """``[E]``: the record of each world's box."""
        self._read = batch.Buffer()
        # What is written goes through numpy arrays that live as long as the worlds (the
        # buffers over them must never be resized): one Buffer per space over its block.
        self._all_out = np.zeros((self._n_records, self._stride))
        self._vel_out = np.zeros((self._n_records, vlayout.float_stride))
        self._all_buffers, self._vel_buffers = [], []
        for block in blocks:
            for out, buffers in (
                (self._all_out, self._all_buffers),
                (self._vel_out, self._vel_buffers),
            ):
                buffer = batch.Buffer()
                buffer.set_float_buf(out[block].reshape(-1))
                buffers.append(buffer)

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

    def _begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, is_target: bool) -> None:
        box, other = arbiter.shapes
        if box.collision_type != BOX:
            box, other = other, box
        arbiter.process_collision = False  # contact ends the episode; the motion stays free
        if box.world == other.world:  # another world's wall is never reached before its own
            self._hits.append((box.world, is_target))

    def _records(self) -> np.ndarray:
        """A copy of every body's record ``[R, stride]`` (spaces in turn, each in native order):
        one native call per space."""
        self._read.clear()
        for space in self.spaces:  # each call appends its space's records
            self._batch.get_space_bodies(space, self._fields, self._read)
        records = np.frombuffer(self._read.float_buf(), dtype=np.float64)
        if records.size != self._n_records * self._stride:
            raise RuntimeError("bodies were added to or removed from the self-assembly spaces")
        return records.reshape(self._n_records, self._stride).copy()

    def _space_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All records, and the boxes' poses (space coordinates) and velocities ``[E, 3]``."""
        records = self._records()
        mine = records[self._rows]
        return records, mine[:, self._pose_cols], mine[:, self._vel_cols]

    def set_state(self, worlds: np.ndarray, pose: np.ndarray, velocity: np.ndarray) -> None:
        """Place the boxes of ``worlds`` at ``pose`` ``[K, 3]`` with ``velocity`` ``[K, 3]``."""
        worlds = np.asarray(worlds, dtype=np.intp).reshape(-1)
        if worlds.size == 0:
            return
        records = self._records()
        rows = self._rows[worlds]
        space_pose = np.array(pose, dtype=np.float64).reshape(-1, 3)
        space_pose[:, :2] += self.offsets[worlds]
        records[rows[:, None], self._pose_cols] = space_pose
        records[rows[:, None], self._vel_cols] = np.asarray(velocity, dtype=np.float64)
        self._all_out[:] = records
        for space, buffer in zip(self.spaces, self._all_buffers, strict=True):
            self._batch.set_space_bodies(space, self._fields, buffer)

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Poses and velocities ``[E, 3]`` of all boxes, in world coordinates."""
        _, pose, vel = self._space_state()
        pose[:, :2] -= self.offsets
        return pose, vel

    def _push(self, actions: np.ndarray) -> None:
        """Every agent's impulse at its region's centre (SPEC §3 push table), all worlds."""
        records, pose, vel = self._space_state()
        new = apply_impulses(
            pose, vel, actions, self._pushes, self._regions, self._m_inv, self._i_inv
        )
        self._vel_out[:] = records[:, self._vel_cols]  # other bodies keep theirs
        self._vel_out[self._rows[:, None], self._vel_only_cols] = new
        for space, buffer in zip(self.spaces, self._vel_buffers, strict=True):
            self._batch.set_space_bodies(space, self._velocity_fields, buffer)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Push, then simulate one step; returns the pose at the first contact (or the end),
        the velocity, and the wall and target contact flags, ``[E, 3]``, ``[E, 3]``, ``[E]``."""
        self._push(np.asarray(actions, dtype=np.intp))
        e = self.num_envs
        wall, target = np.zeros(e, dtype=bool), np.zeros(e, dtype=bool)
        first: dict[int, int] = {}  # world -> substep of its first contact in this step
        contact_pose: dict[int, tuple[float, float, float]] = {}
        dt = self.cfg.step_time / self.cfg.substeps
        self._hits.clear()
        for substep in range(self.cfg.substeps):
            for space in self.spaces:
                space.step(dt)
            if not self._hits:
                continue
            for world, is_target in self._hits:
                if first.setdefault(world, substep) != substep:
                    continue  # this world's step already ended at an earlier substep
                if world not in contact_pose:
                    body = self.bodies[world]
                    position = body.position
                    contact_pose[world] = (position.x, position.y, body.angle)
                if is_target:
                    target[world] = True
                else:
                    wall[world] = True
            self._hits.clear()
        pose, vel = self.state()
        if contact_pose:
            worlds = np.fromiter(contact_pose, dtype=np.intp, count=len(contact_pose))
            at = np.array(list(contact_pose.values()), dtype=np.float64)
            at[:, :2] -= self.offsets[worlds]
            pose[worlds] = at
        return pose, vel, wall, target
