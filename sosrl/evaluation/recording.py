"""Recorded episodes of a trained team: one frame per step, as an animation (SPEC §4).

:func:`record` plays episodes of one run's networks with the deployment rule of the evaluation
(greedy, each agent acting at random with probability ``noise``; a test team of another size
draws its agents from the run's networks, as the transfer test does) in a world of its own,
and draws every step with the env's renderer (the same drawing as ``sosrl render``).
:func:`write_animation` writes the frames as a GIF (pillow) or an MP4 (imageio with its
ffmpeg plugin, the ``video`` extra).
"""

from __future__ import annotations

import dataclasses
import importlib.util
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from sosrl.envs.registry import get_task, make_env
from sosrl.envs.step import Outcome
from sosrl.errors import ConfigError, InputError
from sosrl.evaluation.deployment import draw_teams
from sosrl.evaluation.play import play
from sosrl.files import atomic_write
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.trainers.config import ExperimentConfig, episode_env, greedy_env
from sosrl.trainers.hooks import HookContext, cpu_copy, greedy_test_of

SUFFIXES = (".gif", ".mp4")


@dataclass
class Recording:
    """The frames ``[H, W, 3]`` of each episode (with the sensor's sectors lit, and without),
    what each step gave, and how each episode ended."""

    episodes: list[list[np.ndarray]]
    outcomes: list[str]
    lengths: list[int]
    plain: list[list[np.ndarray]] = field(default_factory=list)
    """The same frames without the lit sectors."""
    notes: list[list[list[str]]] = field(default_factory=list)
    """Per episode and frame: lines of text (step, reward terms, outcome, each agent's push)."""

    @property
    def frames(self) -> list[np.ndarray]:
        return [f for episode in self.episodes for f in episode]


def team_of(
    networks: BatchedDuelingQNet, run: int, n_agents: int, generator: torch.Generator
) -> BatchedDuelingQNet:
    """A team of ``n_agents`` from run ``run``'s networks, ``1 × n_agents``: the run's own
    agents when the size is the trained one, else agents drawn from them (SPEC §4)."""
    trained = networks.n_agents
    if n_agents == trained:
        local = torch.arange(trained)[None]
    else:
        local = draw_teams(trained, n_agents, 1, generator)
    return networks.select(run * trained + local)


def record(
    cfg: ExperimentConfig,
    networks: BatchedDuelingQNet,
    run: int,
    n_agents: int,
    episodes: int,
    noise: float = 0.0,
    seed: int = 0,
    scale: float = 1.0,
    max_steps: int = 0,
) -> Recording:
    """Play ``episodes`` episodes of run ``run``'s team of ``n_agents`` and draw each step;
    each ends at the team's episode limit, or at ``max_steps`` env steps where that is not 0
    (the greedy test's cap, ``train.greedy_max_steps``)."""
    gen = torch.Generator().manual_seed(seed)
    env_cfg = episode_env(cfg, n_agents)
    if max_steps:
        env_cfg = dataclasses.replace(env_cfg, max_steps=max_steps)
    out = Recording([], [], [])
    for e in range(episodes):
        team = team_of(networks, run, n_agents, gen)
        env = make_env(cfg.task, 1, n_agents, env_cfg, seed=seed + e)
        frames: list[np.ndarray] = []
        plain: list[np.ndarray] = []
        notes: list[list[str]] = []

        def draw(env, step: int, td, e: int = e, frames=frames, plain=plain, notes=notes) -> None:
            caption = f"run {run}, N = {n_agents}, p = {noise:g}: episode {e + 1}, step {step}"
            frames.append(env.render(0, scale=scale, caption=caption))
            plain.append(env.render(0, scale=scale, caption=caption, sectors=False))
            notes.append(_notes(td, step))

        result = play(env, team, env_cfg.max_steps, noise, gen, on_step=draw)
        out.episodes.append(frames)
        out.plain.append(plain)
        out.notes.append(notes)
        out.outcomes.append(Outcome(int(result.outcome[0])).name.lower())
        out.lengths.append(int(result.length[0]))
    return out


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


PUSHES = ("1", "2", "3", "4", "5", "6")
"""The push regions' names (SPEC §2 table: action k is region k + 1)."""


def _notes(td, step: int) -> list[str]:
    """The overlay's lines for one step's data (world 0)."""
    info = td.get("info")
    terms = [
        f"{k.removeprefix('reward_')} {float(info.get(k)[0]):+.2f}"
        for k in info.keys()
        if isinstance(k, str) and k.startswith("reward_")
    ]
    outcome = Outcome(int(info.get("outcome")[0])).name.lower()
    region = td.get(("agents", "region"), None) if step else None
    pushes = "" if region is None else " ".join(PUSHES[int(r)] for r in region[0])
    return [
        f"step {step}" + (f"   {outcome}" if outcome != "running" else ""),
        "   ".join(terms) if step else "start",
        f"pushes (region per agent): {pushes}" if pushes else "",
    ]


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
