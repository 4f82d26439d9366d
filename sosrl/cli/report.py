"""``sosrl report``: figures, tables and report.md of a study directory."""

from __future__ import annotations

import argparse
from pathlib import Path

from sosrl.studies.report import make_report


def add_parser(sub: argparse._SubParsersAction, name: str) -> None:
    p = sub.add_parser(
        name,
        help="draw a study's figures and write its report",
        description="The paper's figure types as PNG, tables (CSV, JSON), the magic team size "
        "with a bootstrap interval, and report.md, into STUDY_DIR/report.",
    )
    p.add_argument("study_dir", metavar="STUDY_DIR")
    p.add_argument(
        "--only",
        action="append",
        default=[],
        metavar="KEY=V1,V2",
        help="report only the cells with one of these values of a grid key (repeatable), "
        "into STUDY_DIR/report-KEY=V1,V2: e.g. --only variant=full,text",
    )
    p.add_argument(
        "--beside",
        metavar="OTHER_DIR",
        type=Path,
        help="set each cell beside the cell of the same name in another study directory "
        "(e.g. the same study at another scale): greedy scores and their difference ± SEM, "
        "the noise tests at the trained size, the magic team sizes and one figure",
    )


def run(args: argparse.Namespace) -> int:
    out = make_report(Path(args.study_dir), args.only, args.beside)
    print(f"report: {out / 'report.md'}")
    return 0
