"""``sosrl train``: many independent runs of IQL on a task, into a new run directory."""

from __future__ import annotations

import argparse
import time

import torch

from sosrl.cli.common import add_config_arguments, config_from_args
from sosrl.config import ConfigError
from sosrl.trainers.iql import train
from sosrl.trainers.outputs import create_run_dir

QUICK_PRESET = "box_pushing_quick"


def add_parser(sub: argparse._SubParsersAction, name: str) -> None:
    p = sub.add_parser(
        name,
        help="train R independent runs of a team by IQL",
        description="Train cfg.train.runs independent runs (seeds) of a team of n_agents by "
        f"independent deep Q-learning. With no config the quick preset {QUICK_PRESET!r} runs.",
    )
    add_config_arguments(p, default=QUICK_PRESET)
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress line")


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args.config, default=QUICK_PRESET)
    if args.threads < 1:
        raise ConfigError("--threads", args.threads, "must be an integer >= 1")
    if cfg.train.device.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError("train.device", cfg.train.device, "CUDA is not available here")
    name = cfg.train.name or f"{cfg.task}-N{cfg.n_agents}-{time.strftime('%Y%m%d-%H%M%S')}"
    run_dir = create_run_dir(cfg, name)
    torch.set_num_threads(args.threads)
    from torch.utils.tensorboard import SummaryWriter

    print(f"training {cfg.train.runs} runs of {cfg.task} with N = {cfg.n_agents} -> {run_dir}")
    with SummaryWriter(str(run_dir / "tb")) as writer:
        result = train(cfg, run_dir, progress=not args.no_progress, logger=writer)
    score = float(result.greedy.success.float().mean() * 100)
    print(f"greedy test: {score:.0f}% of {cfg.train.runs} runs succeed; outputs in {run_dir}")
    return 0
