"""The greedy episode as a TensorBoard video: at the end of a training (the run directory's
outputs) and, with ``train.eval_video``, at every evaluation (:class:`VideoHook`).

``SummaryWriter.add_video`` needs moviepy below 2 (the ``video`` extra): a training that asks
for a video where it is missing is refused before any work (:func:`require_video_writer`).
"""

from __future__ import annotations

import importlib.util

import numpy as np

from sosrl.envs.registry import get_task
from sosrl.errors import ConfigError
from sosrl.experiment import ExperimentConfig, greedy_env
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.rollouts.protocol import cpu_copy, greedy_test_of
from sosrl.trainers.hooks import HookContext
from sosrl.viewing.recording import record

VIDEO_FPS = 10
"""Frames a second of a TensorBoard video of a greedy episode."""


def video_writer_installed() -> bool:
    """Whether TensorBoard can write a video here: ``SummaryWriter.add_video`` needs moviepy
    below 2 (the ``video`` extra)."""
    return importlib.util.find_spec("moviepy") is not None


def require_video_writer(field: str) -> None:
    """Refuse a TensorBoard video (``field`` asks for one) where moviepy is missing, before
    any work."""
    if not video_writer_installed():
        raise ConfigError(
            field, True, 'a TensorBoard video needs moviepy<2: pip install -e ".[video]"'
        )


def greedy_video(
    cfg: ExperimentConfig, networks: BatchedDuelingQNet, run: int, scale: float = 0.5
) -> np.ndarray:
    """Run ``run``'s greedy episode, one frame per step and the start, ``[1, T + 1, 3, H, W]``
    (uint8) as ``SummaryWriter.add_video`` takes it, at ``scale`` of the world's size. Greedy
    play is deterministic, so this is the episode of the run's greedy test."""
    cap = greedy_env(cfg).max_steps
    recording = record(cfg, networks, run, cfg.n_agents, 1, scale=scale, max_steps=cap)
    return np.stack(recording.episodes[0]).transpose(0, 3, 1, 2)[None]


class VideoHook:
    """An evaluation hook (:mod:`sosrl.trainers.hooks`) for ``train.eval_video``: the greedy
    episode of the run of the best greedy score now, as a TensorBoard video
    ``eval/greedy_episode`` at the hook's env step. It plays in worlds of its own, seeded by
    the cell's seed, so filming does not change the training; it returns no scalars, and does
    nothing for a cell without ``train.eval_video`` or without a log."""

    def __call__(self, ctx: HookContext) -> dict[str, float]:
        cfg = ctx.cfg
        if ctx.logger is None or not cfg.train.eval_video:
            return {}
        nets = cpu_copy(ctx.networks)
        run = int(get_task(cfg.task).score(greedy_test_of(cfg, nets, cfg.seed)).argmax())
        video = greedy_video(cfg, nets, run)
        ctx.logger.add_video("eval/greedy_episode", video, ctx.env_steps, fps=VIDEO_FPS)
        return {}
