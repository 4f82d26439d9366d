"""``sosrl doctor DIR``: check every artefact of a run, pack or study directory and say which
command repairs it (:mod:`sosrl.doctor`); exit status 0 when all is well, 1 otherwise."""

from __future__ import annotations

import argparse
from pathlib import Path

from sosrl.config import ConfigError
from sosrl.doctor import examine, format_report


def add_parser(sub: argparse._SubParsersAction, name: str) -> None:
    p = sub.add_parser(
        name,
        help="check a run, pack or study directory and say how to repair it",
        description="Read every file of a run, pack or study directory with the loaders sosrl "
        "uses, print what is missing, broken or left over, and the commands that repair it. "
        "Writes nothing. Exit status 0 when all is well, 1 when something needs repair.",
    )
    p.add_argument("dir", metavar="RUN_DIR|STUDY_DIR", help="the directory to check")


def run(args: argparse.Namespace) -> int:
    folder = Path(args.dir)
    if not folder.is_dir():
        raise ConfigError("DIR", args.dir, "no such directory")
    report = examine(folder)
    print(format_report(report))
    return 0 if report.healthy else 1
