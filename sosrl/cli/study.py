"""``sosrl study``: train and evaluate every cell of a grid (resumable)."""

from __future__ import annotations

import argparse
import math
import os
import sys
from contextlib import ExitStack
from pathlib import Path

import torch

from sosrl.config import ConfigError
from sosrl.envs.registry import get_task
from sosrl.files import check_folder
from sosrl.studies.cluster import DaskBackend, Workers, connect, local_cluster, parse_cluster
from sosrl.studies.config import SCALES, StudyConfig, load_study
from sosrl.studies.estimate import Calibrator, estimate_study, format_estimate
from sosrl.studies.layout import STUDY_RECORD
from sosrl.studies.lease import STALE_AFTER
from sosrl.studies.runner import LocalBackend, StudyFailed, planned, run_study
from sosrl.studies.status import format_status, study_status


def add_parser(sub: argparse._SubParsersAction, name: str) -> None:
    p = sub.add_parser(
        name,
        help="run a study: a grid of trainings, each followed by its evaluation",
        description="Train and evaluate every cell of a study (a grid over team size, W_f or "
        "any config key, R seeds per cell). A re-run skips finished cells and resumes "
        "interrupted ones. Presets: configs/studies/.",
    )
    p.add_argument("study", metavar="STUDY", help="study YAML or preset name")
    p.add_argument("overrides", nargs="*", metavar="key=value", help="applied to every cell")
    p.add_argument("--scale", default="quick", choices=SCALES)
    p.add_argument("--out", default="studies", help="parent folder of the study directory")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--no-progress", action="store_true", help="no progress bars or cell lines")
    p.add_argument(
        "--no-pack",
        action="store_true",
        help="train every cell alone (by default the cells that differ only in reward "
        "parameters, time limit or seed train together, with the same results)",
    )
    p.add_argument(
        "--pack-max",
        type=int,
        default=None,
        help="runs per packed training, at most (default: what fits in half the memory)",
    )
    p.add_argument(
        "--cluster",
        default=None,
        metavar="local[:K]|tcp://HOST:PORT",
        help="train the cells on Dask workers: a local cluster of K workers on 127.0.0.1 "
        "(default K: cores // --threads), or a running scheduler; needs the [cluster] extra",
    )
    p.add_argument(
        "--dashboard",
        action="store_true",
        help="with --cluster local: serve Dask's dashboard on 127.0.0.1:8787",
    )
    p.add_argument(
        "--lease-timeout",
        type=float,
        default=STALE_AFTER,
        metavar="SECONDS",
        help="a cell whose training sent no heartbeat for this long is taken over "
        f"(default {STALE_AFTER:.0f})",
    )
    p.add_argument(
        "--status",
        action="store_true",
        help="print every cell's state, episodes and score, and the time left; train nothing",
    )
    p.add_argument(
        "--estimate",
        action="store_true",
        help="predict the wall time and peak memory of every training and of the study on "
        "this machine (with --cluster: on its workers), from a short calibration; train and "
        "write nothing",
    )


def run(args: argparse.Namespace) -> int:
    for item in args.overrides:
        if "=" not in item:
            raise ConfigError(item, item, "expected key=value overrides after the study")
    if args.threads < 1:
        raise ConfigError("--threads", args.threads, "must be an integer >= 1")
    if args.pack_max is not None and args.pack_max < 1:
        raise ConfigError("--pack-max", args.pack_max, "must be an integer >= 1")
    if not (math.isfinite(args.lease_timeout) and args.lease_timeout > 0):
        why = "must be a finite number of seconds > 0"
        raise ConfigError("--lease-timeout", args.lease_timeout, why)
    if args.dashboard and (args.cluster is None or parse_cluster(args.cluster)[0] != "local"):
        raise ConfigError("--dashboard", True, "needs --cluster local[:K]")
    if args.cluster is not None:
        parse_cluster(args.cluster)
    if args.estimate and args.status:
        raise ConfigError("--estimate", True, "cannot be combined with --status")
    out = check_folder(args.out, "--out")
    study = load_study(args.study)
    if args.status:
        return _status(study, args)
    planned(study, args.scale, list(args.overrides), out)  # a mismatch: before any cluster
    torch.set_num_threads(args.threads)
    if args.estimate:
        return _estimate(study, out, args)
    options = {
        "progress": not args.no_progress,
        "pack": not args.no_pack,
        "pack_max": args.pack_max,
        "threads": args.threads,
        "stale_after": args.lease_timeout,
    }
    with ExitStack() as stack:
        backend = LocalBackend()
        if args.cluster is not None:
            client = stack.enter_context(
                connect(args.cluster, threads=args.threads, dashboard=args.dashboard)
            )
            if args.dashboard:
                print(f"dashboard: {client.dashboard_link}", flush=True)
            backend = DaskBackend(client)
        try:
            study_dir = run_study(study, args.scale, list(args.overrides), out, backend, **options)
        except StudyFailed as failed:
            print(f"sosrl study: {failed}", file=sys.stderr)
            return 1
    print(f"study done: {study_dir}  (next: sosrl report {study_dir})")
    return 0


def _estimate(study: StudyConfig, out: Path, args: argparse.Namespace) -> int:
    """``--estimate``: plan the study for the workers it would have, calibrate, print the
    prediction; nothing is written and no cluster is started (a running scheduler is asked
    for its workers)."""
    workers = Workers()
    if args.cluster is not None:
        kind, where = parse_cluster(args.cluster)
        if kind == "local":  # as connect() would start it
            count = where or max(1, (os.cpu_count() or 1) // args.threads)
            workers = local_cluster(count, args.threads)
        else:
            with connect(args.cluster, threads=args.threads) as client:
                backend = DaskBackend(client)
                label = f"on the {backend.slots} worker threads of {args.cluster}"
                workers = Workers(backend.slots, backend.slot_bytes, False, None, label)
    note = None
    if not args.no_progress and sys.stderr.isatty():

        def note(text: str) -> None:
            print(text, file=sys.stderr, flush=True)

    estimate = estimate_study(
        study,
        args.scale,
        list(args.overrides),
        out,
        workers=workers,
        pack=not args.no_pack,
        pack_max=args.pack_max,
        threads=args.threads,
        calibrator=Calibrator(note=note),
    )
    print(format_estimate(estimate))
    return 0


def _status(study: StudyConfig, args: argparse.Namespace) -> int:
    study_dir, cells = planned(study, args.scale, list(args.overrides), Path(args.out))
    rows = study_status(study_dir, cells, stale_after=args.lease_timeout)
    units = {c.id: get_task(c.config.task).score_name for c in cells}
    record = study_dir / STUDY_RECORD  # written once, when the study started
    started = record.stat().st_mtime if record.is_file() else None
    print(f"{study_dir}{'' if started else '  (not started)'}")
    print(format_status(rows, units, started))
    return 0
