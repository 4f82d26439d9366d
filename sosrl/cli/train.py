"""``sosrl train``: many independent runs of IQL on a task, into a new run directory."""

from __future__ import annotations

import argparse
import dataclasses
import shutil
import sys
import time
from pathlib import Path

import torch

from sosrl.cli.common import (
    add_config_arguments,
    require_compiler,
    require_device,
    split_config_args,
)
from sosrl.config import ConfigError
from sosrl.envs.registry import get_task
from sosrl.experiment import ExperimentConfig, load_configs, values_name
from sosrl.files import check_folder
from sosrl.rundir.layout import (
    CHECKPOINT,
    CONFIG,
    FINAL_OUTPUTS,
    PACK_RECORD,
    create_pack_dir,
    create_run_dir,
    read_pack_record,
)
from sosrl.rundir.read import read_run_config
from sosrl.rundir.training import train_runs
from sosrl.trainers.checkpoint import check_belongs
from sosrl.trainers.memory import check_fits
from sosrl.trainers.pack import Pack
from sosrl.viewing.video import require_video_writer

QUICK_PRESET = "box_pushing_quick"


def add_parser(sub: argparse._SubParsersAction, name: str) -> None:
    p = sub.add_parser(
        name,
        help="train R independent runs of a team by IQL (or VDN, QMIX, shared: train.learner)",
        description="Train cfg.train.runs independent runs (seeds) of a team of n_agents by "
        f"independent deep Q-learning. With no config the quick preset {QUICK_PRESET!r} runs. "
        "A list for a reward parameter or the time limit (env.w_f=[0,1,10]) trains one run "
        "directory per value, all in one training.",
    )
    add_config_arguments(p, default=QUICK_PRESET)
    p.add_argument("--resume", metavar="RUN_DIR", help="continue a stopped training")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def default_run_name(cfg: ExperimentConfig) -> str:
    """``<task>-N<n_agents>-s<seed>-<date>-<time>``: trainings of several seeds started in the
    same second get their own directories."""
    return f"{cfg.task}-N{cfg.n_agents}-s{cfg.seed}-{time.strftime('%Y%m%d-%H%M%S')}"


def _resume_target(args: argparse.Namespace) -> tuple[list[tuple[ExperimentConfig, Path]], Path]:
    """The runs a ``--resume`` continues, and the directory of their checkpoint (which a
    training killed before its first checkpoint does not have yet: it starts again)."""
    if args.config:
        raise ConfigError(
            "--resume",
            args.resume,
            "takes no config or overrides: the run directory's config.yaml is used",
        )
    folder = Path(args.resume)
    if not folder.is_dir():
        raise ConfigError("--resume", args.resume, "no such run directory")
    run_dirs = read_pack_record(folder) if (folder / PACK_RECORD).is_file() else [folder]
    for needed in (d / CONFIG for d in run_dirs):
        if not needed.is_file():
            raise ConfigError("--resume", args.resume, f"no {needed}: not a run directory")
    return [(read_run_config(d / CONFIG), d) for d in run_dirs], folder


def _checked(configs: list[ExperimentConfig]) -> None:
    """What a config alone cannot say: the device is here, a compiler for ``torch.compile``,
    moviepy for ``train.eval_video``, memory for the training."""
    for cfg in configs:
        require_device(cfg.train.device, "train.device")
        if cfg.train.compile:
            require_compiler(cfg.train.device, "train.compile")
        if cfg.train.eval_video:
            require_video_writer("train.eval_video")
    check_fits(configs)


def _new_runs(args: argparse.Namespace) -> tuple[list[tuple[ExperimentConfig, Path]], Path]:
    """The run directories of a new training, claimed once everything is checked: one, or
    one per value of a key given a list (``env.w_f=[0,1,10]``: several runs trained as one, in
    a pack directory)."""
    configs = load_configs(*split_config_args(args.config, default=QUICK_PRESET))
    base = configs[0][1]
    name = base.train.name or default_run_name(base)
    check_folder(base.train.out_dir, "train.out_dir")
    if len(configs) > 1:
        Pack(tuple(cfg for _, cfg in configs))  # they can train as one (else a clear error)
    _checked([cfg for _, cfg in configs])
    if len(configs) == 1:
        return [(base, create_run_dir(base, name))], Path(base.train.out_dir) / name
    names = [values_name(values) for values, _ in configs]
    pack_dir = create_pack_dir(base.train.out_dir, name, names)
    runs = []
    for run_name, (_, cfg) in zip(names, configs, strict=True):
        placed = dataclasses.replace(
            cfg, train=dataclasses.replace(cfg.train, out_dir=str(pack_dir), name=run_name)
        )
        runs.append((placed, create_run_dir(placed, run_name)))
    return runs, pack_dir


def run(args: argparse.Namespace) -> int:
    if args.threads < 1:
        raise ConfigError("--threads", args.threads, "must be an integer >= 1")
    if args.resume:
        runs, pack_dir = _resume_target(args)
        if all((d / name).is_file() for _, d in runs for name in FINAL_OUTPUTS):
            print(f"{pack_dir} has finished already (its outputs exist); nothing to do")
            return 0
        _checked([cfg for cfg, _ in runs])
        resume = (pack_dir / CHECKPOINT).is_file()
        made = [d / name for _, d in runs for name in FINAL_OUTPUTS if (d / name).exists()]
        if not resume and made:
            raise ConfigError(
                "--resume",
                args.resume,
                f"has outputs ({made[0].name}, ...) but no checkpoint.pt: a finished run's "
                "outputs are made from its final checkpoint, which is gone; train a new run",
            )
        if resume:
            check_belongs(pack_dir / CHECKPOINT, [cfg for cfg, _ in runs])  # before any output
        else:
            print(f"{pack_dir} has no checkpoint yet: training it from the beginning")
    else:
        resume = False
        runs, pack_dir = _new_runs(args)
    torch.set_num_threads(args.threads)
    cfg = runs[0][0]
    verb = "resuming" if resume else "training"
    total = sum(c.train.runs for c, _ in runs)
    what = f"{total} runs of {cfg.task} with N = {cfg.n_agents}"
    if len(runs) > 1:
        what += f" ({len(runs)} run directories trained as one)"
    print(f"{verb} {what} -> {pack_dir}")
    try:
        results = train_runs(runs, pack_dir, resume=resume, progress=not args.no_progress)
    except BaseException:
        if not args.resume and not (pack_dir / CHECKPOINT).is_file():
            # A new training that stopped before its first checkpoint leaves nothing to resume:
            # nothing is left either, so that the same command can run again.
            shutil.rmtree(pack_dir, ignore_errors=True)
            print(f"stopped before its first checkpoint: {pack_dir} removed", file=sys.stderr)
        raise
    task = get_task(cfg.task)
    for (run_cfg, run_dir), result in zip(runs, results, strict=True):
        score = float(task.score(result.greedy).float().mean())
        print(
            f"greedy test: {score:.1f} ({task.score_name}, mean over {run_cfg.train.runs} "
            f"runs); outputs in {run_dir}"
        )
    return 0
