"""``sosrl eval``: greedy and noise-injected transfer tests of a finished training."""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

from sosrl.cli.common import require_device
from sosrl.config import ConfigError
from sosrl.envs.registry import get_task
from sosrl.files import check_folder, make_folder, write_table
from sosrl.progress import note, progress_bar
from sosrl.rundir.evaluate import EvalConfig, evaluate_run
from sosrl.rundir.layout import EVAL, EVAL_TABLE, TENSORBOARD
from sosrl.rundir.read import greedy_success, read_run


def add_parser(sub: argparse._SubParsersAction, name: str) -> None:
    p = sub.add_parser(
        name,
        help="test a trained run directory (greedy, noise, transfer across team sizes)",
        description="Greedy score of every run, and noise-injected tests of teams of other "
        "sizes drawn from the trained networks (SPEC §4). Tables go to RUN_DIR/eval/.",
    )
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("--noise", default="0.1", help="comma-separated noise levels p (default 0.1)")
    p.add_argument(
        "--team-sizes",
        default="",
        help="test team sizes, e.g. 1-10 or 2,4,8 (default: the trained size)",
    )
    p.add_argument(
        "--sets",
        type=int,
        default=None,
        help="network sets (runs) to test, at most (default: the paper's, 50 for box-pushing, "
        "100 for self-assembly)",
    )
    p.add_argument("--episodes", type=int, default=100, help="test episodes per set")
    p.add_argument(
        "--max-steps",
        type=int,
        default=0,
        metavar="N",
        help="step cap of every test episode, in env steps (default 0: the trained episode "
        "limit; the authors' noise test: 201)",
    )
    p.add_argument(
        "--select",
        default="successful",
        metavar="{successful,best}",
        help="which runs are the sets: 'successful' (default) draws up to --sets among the runs "
        "that passed their greedy test (SPEC §4); 'best' tests every run and keeps, per test "
        "team size, the --sets runs of the highest score at the first noise level (the "
        "authors' code; it favours high scores)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default="cpu")
    p.add_argument("--out", help="folder for the tables (default RUN_DIR/eval)")
    p.add_argument("--force", action="store_true", help="replace the tables in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


OPTIONS = {
    "noise": "--noise",
    "team_sizes": "--team-sizes",
    "sets": "--sets",
    "episodes": "--episodes",
    "max_steps": "--max-steps",
    "select": "--select",
}
"""The option of each field of :class:`~sosrl.rundir.EvalConfig`."""


def parse_sizes(text: str) -> tuple[int, ...]:
    """``"1-3,8"`` → ``(1, 2, 3, 8)``."""
    sizes: list[int] = []
    for part in filter(None, (p.strip() for p in text.split(","))):
        lo, _, hi = part.partition("-")
        try:
            first, last = int(lo), int(hi or lo)
        except ValueError:
            raise ConfigError(
                "--team-sizes", text, "expected sizes such as 1-10 or 2,4,8"
            ) from None
        if last < first:
            raise ConfigError("--team-sizes", text, f"the range {part} is empty")
        sizes += range(first, last + 1)
    return tuple(sizes)


def parse_noise(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(p) for p in text.split(",") if p.strip())
    except ValueError:
        raise ConfigError("--noise", text, "expected comma-separated numbers") from None
    if not values:
        raise ConfigError("--noise", text, "give at least one noise level")
    return values


def run(args: argparse.Namespace) -> int:
    run_dir = Path(args.run_dir)
    sets = EvalConfig.sets if args.sets is None else args.sets  # checked now, chosen below
    spec = EvalConfig(
        parse_noise(args.noise),
        parse_sizes(args.team_sizes),
        sets,
        args.episodes,
        args.max_steps,
        args.select,
    )
    try:
        spec.validate()
    except ConfigError as err:  # named as the user wrote it
        raise ConfigError(OPTIONS.get(err.field, err.field), err.value, err.reason) from None
    require_device(args.device, "--device")
    cfg, _, summary = read_run(run_dir)
    spec.check_team_sizes(cfg, "--team-sizes")
    if args.device != "cpu" and getattr(cfg.env, "backend", "torch") == "pymunk":
        raise ConfigError("--device", args.device, "the run's pymunk back-end runs on the CPU only")
    if args.sets is None:  # SPEC §4: the task's own count
        spec = dataclasses.replace(spec, sets=get_task(cfg.task).test_sets)
    out = check_folder(args.out, "--out") if args.out else run_dir / EVAL
    held = [out / f"{EVAL_TABLE}{ext}" for ext in (".csv", ".json")]
    if any(p.exists() for p in held) and not args.force:
        raise ConfigError("--out", str(out), "already holds results.csv; add --force to replace")
    if any(p.is_dir() for p in held):
        raise ConfigError("--out", str(out), "its results.csv or .json is a folder")
    task = get_task(cfg.task)
    unit = task.score_name
    # A setting is tested only where some network set qualifies (SPEC §4); "best" tests all.
    qualifying = (
        spec.select == "best" or greedy_success(summary).any() or not task.transfer_from_successful
    )
    settings = len(spec.noise) * len(spec.team_sizes or (cfg.n_agents,)) if qualifying else 0
    print(f"evaluating {run_dir} ({cfg.task}, trained with N = {cfg.n_agents})")
    if spec.select == "best":
        kept = min(spec.sets, cfg.train.runs)
        print(
            f"  sets: the best {kept} of {cfg.train.runs} runs per test team size, ranked by "
            f"their score at p = {spec.noise[0]} (a selection that favours high scores)"
        )
    bar = progress_bar(
        settings, "transfer tests", "test", enabled=settings and not args.no_progress
    )

    def show(row: dict) -> None:
        bar.update(1)
        note(
            bar,
            f"  #Tr {row['trained']:>3} -> #Ts {row['tested']:>3}  p = {row['noise']:<5} "
            f"{row['score_mean']:6.1f} ± {row['score_sem']:4.1f} {unit}  "
            f"({row['sets']} sets × {row['episodes']} episodes)",
        )

    with bar:
        rows = evaluate_run(run_dir, spec, args.seed, args.device, progress=show)
    g = rows[0]
    print(f"  greedy test: {g['score_mean']:.1f} ± {g['score_sem']:.1f} {unit}, {g['sets']} runs")
    if len(rows) == 1:
        print("  no run succeeded in its greedy test: no network set to transfer from")
    make_folder(out)
    csv_path, _ = write_table(rows, out / EVAL_TABLE)
    _log_to_tensorboard(run_dir, rows)
    print(f"-> {csv_path} (and .json)")
    return 0


def _log_to_tensorboard(run_dir: Path, rows: list[dict]) -> None:
    from torch.utils.tensorboard import SummaryWriter

    with SummaryWriter(str(run_dir / TENSORBOARD)) as writer:
        for row in rows:
            tag = "eval/greedy" if row["test"] == "greedy" else f"eval/transfer_p{row['noise']}"
            writer.add_scalar(tag, row["score_mean"], row["tested"])
