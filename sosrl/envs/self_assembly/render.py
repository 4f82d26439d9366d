"""Pictures of self-assembly worlds: a frame of one state and the motion trace of an episode.

A frame shows the walls, the static target, the moving box, the agents on the regions they push
from, and the sensor's 24 sectors coloured by what they see (amber: a wall, blue: the target).
A motion trace outlines the moving box along its path. Both return ``uint8`` ``[H, W, 3]``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

from sosrl.envs.drawing import BOX_EDGE, BOX_FILL, Canvas, Scene, queued_agents
from sosrl.envs.geometry import box_corners, to_world
from sosrl.envs.self_assembly.config import SelfAssemblyConfig
from sosrl.envs.self_assembly.dynamics import PUSH_DIRECTIONS, REGION_CENTRES

TARGET_FILL = (120, 140, 170)
TARGET_EDGE = (40, 60, 90)
SEES_WALL = (255, 200, 0, 110)
SEES_TARGET = (60, 120, 255, 120)
AGENT_RADIUS = 6.0


def _pose(pose) -> torch.Tensor:
    return torch.as_tensor(pose, dtype=torch.float64).reshape(-1, 3)


def _layout(canvas: Canvas, cfg: SelfAssemblyConfig) -> None:
    canvas.walls()
    x, y, deg = cfg.target_pose
    corners = box_corners(_pose((x, y, math.radians(deg))), cfg.target_half_extents)[0]
    canvas.polygon(corners.numpy(), TARGET_FILL, TARGET_EDGE)
    canvas.disc(*cfg.goal, 3.0, TARGET_EDGE)


def _box(canvas: Canvas, cfg: SelfAssemblyConfig, pose: torch.Tensor) -> None:
    canvas.polygon(box_corners(pose[None], cfg.half_extents)[0].numpy(), BOX_FILL, BOX_EDGE)


def _agents(canvas: Canvas, cfg: SelfAssemblyConfig, pose: torch.Tensor, regions) -> None:
    a, b = cfg.half_extents
    local = torch.tensor([(ux * a, uy * b) for ux, uy in REGION_CENTRES], dtype=torch.float64)
    centres = to_world(local, pose[None])[0].numpy()
    queued_agents(canvas, centres, float(pose[2]), PUSH_DIRECTIONS, regions, AGENT_RADIUS)


SCENE = Scene(layout=_layout, box=_box, agents=_agents)
"""A self-assembly picture's layers, in the order they are drawn."""


def _sectors(canvas: Canvas, pose: torch.Tensor, radius: float, values: Sequence[float]) -> None:
    n = len(values)
    x, y, theta = (float(v) for v in pose)
    for k, v in enumerate(values):
        arc = np.linspace(theta + k * 2 * math.pi / n, theta + (k + 1) * 2 * math.pi / n, 6)
        xy = np.concatenate(
            [[[x, y]], np.stack([x + radius * np.cos(arc), y + radius * np.sin(arc)], 1)]
        )
        colour = SEES_TARGET if v < 0 else SEES_WALL if v > 0 else (120, 120, 120, 50)
        canvas.pg.draw.polygon(canvas.overlay, colour, canvas.points(xy), 0 if v else 1)


def render_frame(
    cfg: SelfAssemblyConfig,
    pose,
    regions: Sequence[int] = (),
    sectors: Sequence[float] | None = None,
    scale: float = 1.0,
    caption: str | None = None,
) -> np.ndarray:
    """One world's state as an RGB frame; ``sectors`` are the 24 observation values."""

    def seen(canvas: Canvas, p: torch.Tensor) -> None:
        if sectors is not None:
            _sectors(canvas, p, cfg.sensor_range, [float(v) for v in sectors][:24])

    return SCENE.frame(cfg, pose, regions, seen, scale, caption)


def render_trace(
    cfg: SelfAssemblyConfig,
    poses,
    regions: Sequence[int] = (),
    every: int = 1,
    scale: float = 1.0,
    caption: str | None = None,
) -> np.ndarray:
    """Outlines of the moving box at ``poses`` ``[T, 3]``, light to dark, the last one filled."""
    return SCENE.trace(cfg, poses, regions, every, scale, caption)
