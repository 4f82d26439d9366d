"""``sosrl compare``: runs' goal fraction per episode window beside a reference table."""

from __future__ import annotations

import argparse
from pathlib import Path

from sosrl.config import ConfigError
from sosrl.files import check_folder
from sosrl.studies.reference import compare


def add_parser(sub: argparse._SubParsersAction, name: str) -> None:
    p = sub.add_parser(
        name,
        help="set runs' goal fraction per episode window beside a reference (a paper's logs)",
        description="The goal fraction of each run of each RUN_DIR (a training or a study "
        "cell) in the windows of a reference table, mean and spread over runs beside the "
        "reference's, as goal_windows.csv/.json and goal_windows.png in --out. The reference "
        "is a wide CSV: window_start, window_end, then one column a run (fractions 0-1); "
        "docs/data/authors_dqn_pytorch_n5_windows.csv holds the authors' logged training.",
    )
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR")
    p.add_argument("--reference", required=True, metavar="CSV", help="the reference table")
    p.add_argument("--out", required=True, metavar="DIR", help="folder to write (new or empty)")
    p.add_argument(
        "--label",
        action="append",
        default=[],
        help="a name for each RUN_DIR, in order (default: the folder's name)",
    )
    p.add_argument("--reference-label", default="reference", help="the reference's name")
    p.add_argument("--force", action="store_true", help="write into a non-empty --out")


def run(args: argparse.Namespace) -> int:
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ConfigError("--out", args.out, "is a file, not a folder")
    if out.is_dir() and any(out.iterdir()) and not args.force:
        raise ConfigError("--out", args.out, "is not empty; add --force to write into it")
    check_folder(out.parent, "--out", file=args.out)
    rows, runs = compare(
        [Path(d) for d in args.run_dirs],
        Path(args.reference),
        out,
        args.label,
        args.reference_label,
    )
    for row in rows:
        if row["source"] == args.reference_label or not row["runs"]:
            continue
        inside = "inside" if row["within_range"] else "OUTSIDE"
        print(
            f"{row['source']}  episodes {row['window_start']:>5}-{row['window_end']:<5} "
            f"{row['mean']:5.1f} ± {row['sem']:4.1f} % ({row['runs']} runs)  {inside} the "
            f"reference's range, z = {row['z']}"
        )
    for r in runs:
        greedy = f", greedy test {r['greedy']} ± {r['greedy_sem']} %" if "greedy" in r else ""
        print(
            f"{r['source']}: {r['runs']} runs of {r['episodes_min']}-{r['episodes_max']} "
            f"episodes, {r['converged']} at >= 80 % goals and {r['stuck']} stuck in time-outs "
            f"(>= half) over their last 50{greedy}"
        )
    print(f"compare: {out / 'goal_windows.csv'}, {out / 'goal_windows.png'}")
    return 0
