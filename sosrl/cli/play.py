"""``sosrl play RUN_DIR``: episodes of a trained team, as an animation file."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from sosrl.cli.common import output_path
from sosrl.config import ConfigError
from sosrl.evaluation.recording import SUFFIXES, record, write_animation
from sosrl.rundir.evaluate import EvalConfig
from sosrl.rundir.read import greedy_scores, read_run


def add_parser(sub: argparse._SubParsersAction, name: str) -> None:
    p = sub.add_parser(
        name,
        help="play episodes of a trained team and write them as a GIF or MP4",
        description="Play episodes of a run directory's trained networks with the evaluation's "
        "deployment rule (greedy; --noise p: each agent acts at random with probability p; "
        "--team-size N: a team of N drawn from the run's agents) and write every step as an "
        "animation.",
    )
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("--out", required=True, help="FILE.gif or FILE.mp4 (MP4: the video extra)")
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
    out = Path(args.out)
    if out.suffix.lower() not in SUFFIXES:
        raise ConfigError("--out", args.out, "must end in .gif or .mp4")
    out = output_path(args.out, "--out", out.suffix.lower(), args.force)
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
    EvalConfig(team_sizes=(n,)).check_layout(cfg.env, "--team-size")
    scores = greedy_scores(summary)
    chosen = int(scores.argmax()) if args.run is None else args.run
    if not 0 <= chosen < cfg.train.runs:
        raise ConfigError(
            "--run", args.run, f"the run directory has runs 0 to {cfg.train.runs - 1}"
        )
    recording = record(cfg, networks, chosen, n, args.episodes, args.noise, args.seed, args.scale)
    write_animation(recording.frames, out, args.fps)
    ends = ", ".join(
        f"{o} after {k} steps" for o, k in zip(recording.outcomes, recording.lengths, strict=True)
    )
    print(f"run {chosen} (greedy score {scores[chosen]:.0f}), N = {n}: {ends} -> {out}")
    return 0
