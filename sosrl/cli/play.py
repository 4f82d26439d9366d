"""``sosrl play RUN_DIR``: episodes of a trained team, in a window or as an animation file."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from sosrl.cli.common import output_path
from sosrl.config import ConfigError
from sosrl.envs.drawing import display_available, pygame_module
from sosrl.rundir.evaluate import EvalConfig
from sosrl.rundir.read import greedy_scores, read_run
from sosrl.viewing.animation import SUFFIXES, write_animation
from sosrl.viewing.recording import record
from sosrl.viewing.window import play_window

DEFAULT_OUT = "play.gif"
"""Where the episodes go without ``--out`` and without a display: inside the run directory."""


def add_parser(sub: argparse._SubParsersAction, name: str) -> None:
    p = sub.add_parser(
        name,
        help="play episodes of a trained team in a window, or write them as a GIF or MP4",
        description="Play episodes of a run directory's trained networks with the evaluation's "
        "deployment rule (greedy; --noise p: each agent acts at random with probability p; "
        "--team-size N: a team of N drawn from the run's agents). With a display and no --out, "
        "in a window (space pause, right arrow step, n next episode, r restart, s sensor "
        "sectors, q quit); otherwise every step as a frame of an animation file.",
    )
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument(
        "--out",
        default=None,
        help="FILE.gif or FILE.mp4 (MP4: the video extra); default: a window where there is a "
        "display, else RUN_DIR/play.gif",
    )
    p.add_argument(
        "--run", type=int, default=None, help="which run (default: the best by greedy test)"
    )
    p.add_argument("--team-size", type=int, default=None, help="agents (default: the trained size)")
    p.add_argument("--noise", type=float, default=0.0, help="random-action probability p")
    p.add_argument("--episodes", type=int, default=1, help="episodes to play, one after another")
    p.add_argument("--seed", type=int, default=0, help="the worlds' starts and the noise")
    p.add_argument("--fps", type=float, default=10.0, help="frames a second")
    p.add_argument("--scale", type=float, default=1.0, help="screen px per world px")
    p.add_argument("--force", action="store_true", help="replace --out if it exists")


def run(args: argparse.Namespace) -> int:
    window = args.out is None and display_available()
    if window:
        pygame_module(display=True)  # before any drawing: SDL picks its video driver once
    value = args.out or str(Path(args.run_dir) / DEFAULT_OUT)
    if Path(value).suffix.lower() not in SUFFIXES:
        raise ConfigError("--out", value, "must end in .gif or .mp4")
    out = None if window else output_path(value, "--out", Path(value).suffix.lower(), args.force)
    for option, value, ok in (
        ("--episodes", args.episodes, args.episodes >= 1),
        ("--fps", args.fps, math.isfinite(args.fps) and args.fps > 0),
        ("--scale", args.scale, math.isfinite(args.scale) and args.scale > 0),
        ("--noise", args.noise, 0.0 <= args.noise <= 1.0),
        ("--seed", args.seed, args.seed >= 0),
    ):
        if not ok:
            raise ConfigError(option, value, "out of range")
    cfg, networks, summary = read_run(Path(args.run_dir))
    n = cfg.n_agents if args.team_size is None else args.team_size
    if n < 1:
        raise ConfigError("--team-size", n, "must be an integer >= 1")
    EvalConfig(team_sizes=(n,)).check_team_sizes(cfg, "--team-size")
    scores = greedy_scores(summary)
    chosen = int(scores.argmax()) if args.run is None else args.run
    if not 0 <= chosen < cfg.train.runs:
        raise ConfigError(
            "--run", args.run, f"the run directory has runs 0 to {cfg.train.runs - 1}"
        )
    recording = record(cfg, networks, chosen, n, args.episodes, args.noise, args.seed, args.scale)
    ends = ", ".join(
        f"{o} after {k} steps" for o, k in zip(recording.outcomes, recording.lengths, strict=True)
    )
    about = f"run {chosen} (greedy score {scores[chosen]:.0f}), N = {n}: {ends}"
    if out is None:
        print(f"{about}; keys: space pause, → step, n next, r restart, s sectors, q quit")
        play_window(recording, args.fps, title=f"sosrl play {args.run_dir}")
        return 0
    write_animation(recording.frames, out, args.fps)
    print(f"{about} -> {out}")
    return 0
