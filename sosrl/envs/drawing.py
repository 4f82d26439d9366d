"""Headless pygame drawing shared by the task renderers.

World coordinates are y-up pixels; :class:`Canvas` flips them for the screen and scales them.
pygame is imported lazily with ``SDL_VIDEODRIVER=dummy`` (unless the caller set a driver), so
rendering works on machines without a display. Frames are ``uint8`` arrays ``[H, W, 3]``.
"""

from __future__ import annotations

import io
import math
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from sosrl.envs.geometry import box_corners
from sosrl.files import atomic_write, make_folder

Color = tuple[int, int, int] | tuple[int, int, int, int]

WHITE: Color = (255, 255, 255)
WALL: Color = (60, 60, 60)
OBSTACLE: Color = (150, 40, 40)
GOAL: Color = (30, 140, 60)
BOX_FILL: Color = (214, 180, 130)
BOX_EDGE: Color = (90, 60, 30)
AGENT: Color = (40, 90, 200)
SECTOR_ON: Color = (255, 200, 0, 110)
SECTOR_OFF: Color = (120, 120, 120, 60)
TRACE: Color = (90, 60, 30)


def pygame_module(display: bool = False) -> Any:
    """Import pygame for off-screen drawing (no window, no greeting); with ``display``, for a
    window on the screen there is (the first import decides: SDL reads its video driver once)."""
    if not display and "pygame" not in sys.modules:
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    # sosrl plays no sound, but moviepy's import (TensorBoard's add_video) initialises all of
    # pygame, whose audio probes the sound card and prints a screen of ALSA errors without one.
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
    import pygame

    if not pygame.font.get_init():
        pygame.font.init()
    return pygame


def display_available() -> bool:
    """Whether a window can be shown here: a screen, and no headless SDL driver asked for."""
    if os.environ.get("SDL_VIDEODRIVER", "") in ("dummy", "offscreen"):
        return False
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class Canvas:
    """A pygame surface showing a ``width × height`` world at ``scale`` screen px per world px."""

    def __init__(self, width: float, height: float, scale: float = 1.0):
        if not (scale > 0 and math.isfinite(scale)):
            raise ValueError(f"scale must be a positive number, got {scale!r}")
        self.pg = pygame_module()
        self.width, self.height, self.scale = width, height, scale
        self.size = (max(1, round(width * scale)), max(1, round(height * scale)))
        self.surface = self.pg.Surface(self.size)
        self.surface.fill(WHITE)
        self.overlay = self.pg.Surface(self.size, self.pg.SRCALPHA)

    def point(self, x: float, y: float) -> tuple[float, float]:
        """Screen position of the world point ``(x, y)``."""
        return (x * self.scale, (self.height - y) * self.scale)

    def points(self, xy: np.ndarray) -> list[tuple[float, float]]:
        return [self.point(float(x), float(y)) for x, y in xy]

    def walls(self, thickness: float = 4.0) -> None:
        w = max(1, round(thickness * self.scale))
        self.pg.draw.rect(self.surface, WALL, self.surface.get_rect(), width=w)

    def disc(self, x: float, y: float, r: float, color: Color = OBSTACLE, width: int = 0) -> None:
        self.pg.draw.circle(self.surface, color, self.point(x, y), max(1.0, r * self.scale), width)

    def polygon(
        self, xy: np.ndarray, fill: Color | None, edge: Color | None, width: int = 2
    ) -> None:
        pts = self.points(xy)
        if fill is not None:
            self.pg.draw.polygon(self.surface, fill, pts)
        if edge is not None:
            self.pg.draw.polygon(self.surface, edge, pts, width=max(1, width))

    def line(
        self, start: Sequence[float], end: Sequence[float], color: Color, width: int = 2
    ) -> None:
        self.pg.draw.line(self.surface, color, self.point(*start), self.point(*end), width)

    def polyline(self, xy: np.ndarray, color: Color, width: int = 2) -> None:
        if len(xy) >= 2:
            self.pg.draw.lines(self.surface, color, False, self.points(xy), width)

    def sectors(
        self, x: float, y: float, theta: float, radius: float, lit: Sequence[float]
    ) -> None:
        """The sensor's sectors around ``(x, y)`` from heading ``theta``, lit ones highlighted."""
        n = len(lit)
        for k, on in enumerate(lit):
            arc = np.linspace(theta + k * 2 * math.pi / n, theta + (k + 1) * 2 * math.pi / n, 8)
            xy = np.concatenate(
                [[[x, y]], np.stack([x + radius * np.cos(arc), y + radius * np.sin(arc)], 1)]
            )
            color = SECTOR_ON if on > 0 else SECTOR_OFF
            self.pg.draw.polygon(self.overlay, color, self.points(xy), width=0 if on > 0 else 1)

    def trace(self, poses: Any, half_extents: tuple[float, float], every: int) -> Any:
        """A box's outline at every ``every``-th pose ``[T, 3]`` (the first and last always),
        light to dark, and its centre's path; returns the last pose ``[3]`` (float64 tensor)."""
        if every < 1:
            raise ValueError(f"every must be >= 1, got {every}")
        p = torch.as_tensor(poses, dtype=torch.float64).reshape(-1, 3)
        if p.shape[0] == 0:
            raise ValueError("render_trace needs at least one pose")
        keep = sorted({*range(0, p.shape[0], every), p.shape[0] - 1})
        outlines = box_corners(p[keep], half_extents).numpy()[:-1]
        for i, c in enumerate(outlines):
            shade = 1.0 - 0.75 * i / max(1, len(outlines))
            color = tuple(int(255 - (255 - v) * (1.0 - shade * 0.8)) for v in TRACE)
            self.polygon(c, None, color, width=1)
        self.polyline(p[:, :2].numpy(), TRACE, 2)
        return p[-1]

    def text(self, text: str, x: float, y: float, size: int = 16, color: Color = WALL) -> None:
        font = self.pg.font.Font(None, max(8, round(size * max(self.scale, 0.5))))
        self.surface.blit(font.render(text, True, color), self.point(x, y))

    def array(self) -> np.ndarray:
        """The picture as ``uint8`` ``[H, W, 3]``."""
        frame = self.surface.copy()
        frame.blit(self.overlay, (0, 0))
        return np.ascontiguousarray(self.pg.surfarray.array3d(frame).transpose(1, 0, 2))


def queued_agents(
    canvas: Canvas,
    centres: np.ndarray,
    theta: float,
    directions: Sequence[tuple[float, float]],
    regions: Sequence[int],
    radius: float,
) -> None:
    """Each agent as a disc just outside the region it pushes from: ``centres`` ``[6, 2]`` the
    regions' world points, ``directions`` their inward push directions in the box frame, the box
    at heading ``theta``; agents sharing a region queue up outward."""
    c, s = math.cos(theta), math.sin(theta)
    queue = [0] * len(centres)
    for region in regions:
        r = int(region)
        dx, dy = directions[r]
        out = np.array([-(c * dx - s * dy), -(s * dx + c * dy)])  # outward, world frame
        x, y = centres[r] + out * radius * (1 + 2 * queue[r])
        queue[r] += 1
        canvas.disc(float(x), float(y), radius, AGENT)


@dataclass(frozen=True)
class Scene:
    """How a task draws its world, in the order a picture is composed: ``layout(canvas, cfg)``
    (walls, obstacles, targets), then what lies under the box (a frame's sensor sectors, a
    trace's outlines), then ``box(canvas, cfg, pose [3])`` and ``agents(canvas, cfg, pose [3],
    regions)``, then the caption. ``cfg`` is the task's env config (``world_size``,
    ``half_extents``)."""

    layout: Callable[[Canvas, Any], None]
    box: Callable[[Canvas, Any, torch.Tensor], None]
    agents: Callable[[Canvas, Any, torch.Tensor, Sequence[int]], None]

    def frame(
        self,
        cfg: Any,
        pose: Any,
        regions: Sequence[int],
        under: Callable[[Canvas, torch.Tensor], None] | None,
        scale: float,
        caption: str | None,
    ) -> np.ndarray:
        """One world's state ``pose`` (x, y, θ) as ``uint8`` ``[H, W, 3]``; ``under(canvas,
        pose)`` draws before the box."""
        p = torch.as_tensor(pose, dtype=torch.float64).reshape(-1, 3)[0]

        def beneath(canvas: Canvas) -> torch.Tensor:
            if under is not None:
                under(canvas, p)
            return p

        return self._compose(cfg, scale, caption, regions, beneath)

    def trace(
        self,
        cfg: Any,
        poses: Any,
        regions: Sequence[int],
        every: int,
        scale: float,
        caption: str | None,
    ) -> np.ndarray:
        """The box's outlines along ``poses`` ``[T, 3]`` (:meth:`Canvas.trace`), the last pose
        drawn filled with the agents on it, as ``uint8`` ``[H, W, 3]``."""
        return self._compose(
            cfg, scale, caption, regions, lambda c: c.trace(poses, cfg.half_extents, every)
        )

    def _compose(
        self,
        cfg: Any,
        scale: float,
        caption: str | None,
        regions: Sequence[int],
        beneath: Callable[[Canvas], torch.Tensor],
    ) -> np.ndarray:
        canvas = Canvas(*cfg.world_size, scale=scale)
        self.layout(canvas, cfg)
        pose = beneath(canvas)  # draws what lies under the box; the pose it is drawn at
        self.box(canvas, cfg, pose)
        self.agents(canvas, cfg, pose, regions)
        if caption:
            canvas.text(caption, 8.0, cfg.world_size[1] - 8.0)
        return canvas.array()


def save_png(frame: np.ndarray, path: str | Path) -> Path:
    """Write an ``[H, W, 3]`` ``uint8`` frame as PNG (atomically), creating parent folders."""
    pg = pygame_module()
    path = Path(path)
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.dtype != np.uint8:
        raise ValueError(f"expected a uint8 [H, W, 3] frame, got {frame.dtype} {frame.shape}")
    make_folder(path.parent)
    surface = pg.surfarray.make_surface(np.ascontiguousarray(frame.transpose(1, 0, 2)))
    # Encoded in memory first: pygame's writer prints a full disk's error, and libpng's, to
    # stderr before its own; the file's write then fails as any other (a WriteError).
    picture = io.BytesIO()
    pg.image.save(surface, picture, "frame.png")
    return atomic_write(path, lambda file: file.write(picture.getvalue()))
