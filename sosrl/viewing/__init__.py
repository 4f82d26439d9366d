"""Watching trained teams, above the trainer and beside the run directory: recorded episodes
(:mod:`~sosrl.viewing.recording`), a window to play them in (:mod:`~sosrl.viewing.window`),
GIF and MP4 files (:mod:`~sosrl.viewing.animation`) and TensorBoard videos, with the
evaluation hook that films the greedy episode while training (:mod:`~sosrl.viewing.video`).

pygame, pillow, imageio and moviepy are imported only when a picture is drawn or written, so
importing this package costs nothing on a machine without them.
"""

from sosrl.viewing.animation import SUFFIXES, write_animation
from sosrl.viewing.recording import Recording, record, team_of
from sosrl.viewing.video import VIDEO_FPS, VideoHook, greedy_video, require_video_writer

__all__ = [
    "SUFFIXES",
    "VIDEO_FPS",
    "Recording",
    "VideoHook",
    "greedy_video",
    "record",
    "require_video_writer",
    "team_of",
    "write_animation",
]
