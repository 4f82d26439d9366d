"""Frames written as an animation file: a GIF (pillow) or an MP4 (imageio with its ffmpeg
plugin, the ``video`` extra), atomically (``sosrl play --out``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sosrl.errors import InputError
from sosrl.files import atomic_write

SUFFIXES = (".gif", ".mp4")
"""The animation files :func:`write_animation` writes."""


def write_animation(frames: list[np.ndarray], path: str | Path, fps: float) -> Path:
    """``frames`` as an animation at ``fps`` frames a second: GIF or MP4 by the suffix,
    written atomically."""
    path = Path(path)
    if path.suffix.lower() == ".gif":
        from PIL import Image

        images = [Image.fromarray(f) for f in frames]
        duration = max(20, round(1000 / fps))  # ms; GIF viewers floor shorter delays

        def write(f) -> None:
            images[0].save(
                f,
                format="GIF",
                save_all=True,
                append_images=images[1:],
                duration=duration,
                loop=0,
                optimize=False,
            )

        return atomic_write(path, write)
    iio = _imageio()
    even = [_padded(f) for f in frames]  # H.264 players want sides of whole 16-px blocks

    def write_mp4(f) -> None:
        data = iio.imwrite("<bytes>", np.stack(even), extension=".mp4", fps=fps, codec="libx264")
        f.write(data)

    return atomic_write(path, write_mp4)


def _padded(frame: np.ndarray, block: int = 16) -> np.ndarray:
    h, w = frame.shape[:2]
    return np.pad(frame, ((0, -h % block), (0, -w % block), (0, 0)), mode="edge")


def _imageio():
    try:
        import imageio.v3 as iio
        import imageio_ffmpeg  # noqa: F401  (the MP4 writer's ffmpeg)
    except ImportError:
        raise InputError(
            'an MP4 needs imageio with its ffmpeg plugin: pip install -e ".[video]" '
            "(or write a .gif)"
        ) from None
    return iio
