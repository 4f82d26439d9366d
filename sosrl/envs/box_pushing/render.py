"""Pictures of box-pushing worlds: a frame of one state, and the motion trace of an episode.

A frame shows the walls, the obstacles, the goal line and point, the sensor's eight sectors
(lit where they see something), the box and the agents standing on the regions they push from.
A motion trace shows the box's outline along its path, fading from start to end, as in the
paper's trajectory figure. Both return ``uint8`` arrays ``[H, W, 3]``; see
:func:`sosrl.envs.drawing.save_png`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from sosrl.envs.box_pushing.config import BoxPushingConfig
from sosrl.envs.box_pushing.dynamics import PUSH_DIRECTIONS, region_points
from sosrl.envs.box_pushing.observation import sensor_axis
from sosrl.envs.drawing import (
    BOX_EDGE,
    BOX_FILL,
    GOAL,
    OBSTACLE,
    WALL,
    Canvas,
    Scene,
    queued_agents,
)
from sosrl.envs.geometry import box_corners

AGENT_RADIUS = 7.0


def _pose_tensor(pose: Sequence[float] | torch.Tensor) -> torch.Tensor:
    return torch.as_tensor(pose, dtype=torch.float64).reshape(-1, 3)


def draw_layout(canvas: Canvas, cfg: BoxPushingConfig) -> None:
    """Walls (the world's edges, or each wall point as a dot), obstacles, the goal line and the
    goal point."""
    if cfg.walls == "edges":
        canvas.walls()
    for x, y in cfg.wall_points if cfg.walls == "points" else ():
        canvas.disc(x, y, 2.5, WALL)
    for x, y, r in cfg.obstacles:
        canvas.disc(x, y, r, OBSTACLE)
    canvas.line((cfg.goal_line_x, 0.0), (cfg.goal_line_x, cfg.world_size[1]), GOAL, 2)
    canvas.disc(*cfg.goal, 4.0, GOAL)


def draw_box(
    canvas: Canvas, cfg: BoxPushingConfig, pose: torch.Tensor, fill=BOX_FILL, edge=BOX_EDGE
) -> None:
    corners = box_corners(_pose_tensor(pose), cfg.half_extents)[0].numpy()
    canvas.polygon(corners, fill, edge, width=2)


def draw_agents(
    canvas: Canvas, cfg: BoxPushingConfig, pose: torch.Tensor, regions: Sequence[int]
) -> None:
    """Each agent as a disc just outside the region it pushes; agents sharing a region queue up."""
    p = _pose_tensor(pose)
    centres = region_points(p, cfg.half_extents)[0].numpy()  # [6, 2]
    queued_agents(canvas, centres, float(p[0, 2]), PUSH_DIRECTIONS, regions, AGENT_RADIUS)


SCENE = Scene(layout=draw_layout, box=draw_box, agents=draw_agents)
"""A box-pushing picture's layers, in the order they are drawn."""


def render_frame(
    cfg: BoxPushingConfig,
    pose: Sequence[float] | torch.Tensor,
    regions: Sequence[int] = (),
    sensor_bits: Sequence[float] | None = None,
    scale: float = 1.0,
    caption: str | None = None,
) -> np.ndarray:
    """One world's state as an RGB frame ``[H, W, 3]``.

    Args:
        pose: box pose (x, y, θ in radians).
        regions: each agent's region (action index 0..5).
        sensor_bits: the eight sector bits to light (the first 8 observation entries).
        caption: text drawn in the top-left corner.
    """

    def lit_sectors(canvas: Canvas, p: torch.Tensor) -> None:
        if sensor_bits is not None:
            bits = [float(b) for b in sensor_bits][:8]
            axis = sensor_axis(float(p[2]), math.radians(cfg.sensor_heading))  # as observe() bins
            canvas.sectors(float(p[0]), float(p[1]), axis, cfg.sensor_range, bits)

    return SCENE.frame(cfg, pose, regions, lit_sectors, scale, caption)


def render_trace(
    cfg: BoxPushingConfig,
    poses: Sequence[Sequence[float]] | torch.Tensor,
    regions: Sequence[int] = (),
    every: int = 1,
    scale: float = 1.0,
    caption: str | None = None,
) -> np.ndarray:
    """The motion trace of an episode: box outlines at ``poses`` ``[T, 3]`` along its path.

    Every ``every``-th pose is outlined (the first and last always), shading from light to dark;
    the centre's path is drawn as a line, the last pose filled with the agents on it.
    """
    return SCENE.trace(cfg, poses, regions, every, scale, caption)
