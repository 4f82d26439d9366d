"""``sosrl bench``: measured throughput, printed as tables and optionally written as JSON.

Two parts: the environments alone (env-steps/s against the bare arithmetic) and training:
run-steps/s of a stock TorchRL IQL loop, of sosrl's trainer at several R, and of the bare update
arithmetic, the floor; self-assembly's trainer and floor at its paper team; and a study row,
five W_f cells packed into one training against the same cells one after another
(:mod:`sosrl.bench.packing`).

The JSON's top level carries ``speedup_vs_stock`` (sosrl at the largest R over the stock loop),
``fraction_of_floor`` (floor time over sosrl time, same R) and ``packed_speedup`` (the study
row's one-by-one time over its packed time); with ``--compile``, also
``speedup_vs_stock_compiled``, ``fraction_of_floor_compiled`` (against the same, eager floor),
``fraction_of_compiled_floor_compiled`` (against the floor with its forward and backward pass
compiled, as the trainer's are) and ``packed_speedup_compiled``. ``--breakdown`` adds
``breakdown``: for the trainer (and, with ``--compile``, the compiled one) at that R, the
milliseconds of each phase of a step beside the floor's (:mod:`sosrl.bench.breakdown`).
``--learners iql,vdn,qmix,shared`` adds the trainer of each ``train.learner`` at that R (and,
with ``--compile``, compiled), each timed in turns with a floor of its own: rows
``sosrl_<learner>`` and ``floor_<learner>`` (:func:`sosrl.bench.training.row_name`).
``--schedule`` adds the authors' schedule (``box_pushing_authors``: an update every 5th env
step) at that R: acting alone and the whole schedule, each beside its floor
(:mod:`sosrl.bench.schedule`), and ``schedule``: their milliseconds per env step.
``--against DIR`` (with ``--schedule``) times that schedule's trainer of another sosrl source
tree in turns with this one's, each in a process of its own (:mod:`sosrl.bench.against`),
compiled with ``--compile``: ``against``, the two trees' milliseconds per env step.
"""

from __future__ import annotations

import argparse
import json
import platform
import shlex
import time
from collections.abc import Sequence
from pathlib import Path

import torch

from sosrl.bench import ENV_BENCHES
from sosrl.bench.against import bench_trees, check_tree
from sosrl.bench.breakdown import PHASES, StepBreakdown, bench_breakdown
from sosrl.bench.envs import COMPILABLE
from sosrl.bench.packing import bench_packing
from sosrl.bench.schedule import bench_schedule, print_schedule
from sosrl.bench.tables import markdown
from sosrl.bench.training import (
    LEARNERS,
    PAPER_AGENTS,
    TrainBenchResult,
    bench_config,
    bench_side_by_side,
    bench_stock,
    row_name,
)
from sosrl.cli.common import output_path, require_compiler, require_device
from sosrl.config import ConfigError
from sosrl.errors import ArtifactError
from sosrl.files import make_folder, write_json

ENV_SIZES = (1, 100, 1_000, 10_000)
RUN_COUNTS = (1, 10, 100)


def add_parser(sub: argparse._SubParsersAction, name: str) -> None:
    p = sub.add_parser(
        name,
        help="measure env and training throughput",
        description="Measure env-steps/s of each environment (beside its bare arithmetic) and "
        "run-steps/s of training: a stock TorchRL IQL loop, sosrl's trainer at several R, and "
        "the bare update arithmetic (the floor). Box-pushing, the paper's networks.",
    )
    p.add_argument("--quick", action="store_true", help="short timings (well under 2 minutes)")
    p.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    p.add_argument("--force", action="store_true", help="replace --json if it exists")
    p.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    p.add_argument("--only", choices=("env", "train"), help="run one part only")
    p.add_argument("--envs", default=",".join(map(str, ENV_SIZES)), help="world counts")
    p.add_argument(
        "--runs",
        default=None,
        help="run counts R for training (default 1,10,100; and 1000 on CUDA)",
    )
    p.add_argument("--agents", type=int, default=5, help="team size N (default 5)")
    p.add_argument(
        "--breakdown",
        action="store_true",
        help="also time each phase of one trainer step (collector, policy, env, replay buffer, "
        "episode log, update, ...) beside the floor, at R = 100 (or the largest R given)",
    )
    p.add_argument(
        "--learners",
        default="",
        help="also time the trainer of each of these train.learner values (comma-separated, of "
        f"{','.join(LEARNERS)}) at R = 100 (or the largest R given), each in turns with the "
        "floor, compiled too with --compile (default: none)",
    )
    p.add_argument(
        "--schedule",
        action="store_true",
        help="also time the authors' schedule (box_pushing_authors, an update every 5th env "
        "step) at R = 100 (or the largest R given): acting alone and the whole schedule, each "
        "beside its floor, compiled too with --compile",
    )
    p.add_argument(
        "--against",
        metavar="DIR",
        help="with --schedule: also time that schedule's trainer of another sosrl source tree "
        "(e.g. a worktree of an older commit) in turns with this one's, each in a process of "
        "its own, compiled with --compile",
    )
    p.add_argument(
        "--compile",
        action="store_true",
        help="also time the envs built with compile=True and the trainer with "
        "train.compile=true (torch.compile; some seconds of compilation each, needs a C++ "
        "compiler on a CPU)",
    )
    p.add_argument(
        "--assembly-runs",
        default="10,100",
        help="run counts R of the self-assembly training rows (N = 12, the paper's networks; "
        "default 10,100)",
    )
    p.add_argument(
        "--study-runs",
        type=int,
        default=100,
        help="runs per cell of the study row: five W_f cells packed into one training against "
        "the five one after another (default 100)",
    )
    p.add_argument(
        "--tables",
        metavar="FILE.json",
        help="measure nothing: print the Markdown tables of a JSON file an earlier run wrote",
    )


def _counts(text: str, field: str) -> list[int]:
    try:
        values = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise ConfigError(field, text, "expected comma-separated integers") from None
    if not values or min(values) < 1:
        raise ConfigError(field, text, "counts must be integers >= 1")
    return values


def _learners(text: str) -> list[str]:
    """The learners of ``--learners``: known ``train.learner`` values, each once."""
    values = [s.strip() for s in text.split(",") if s.strip()]
    if not values:
        raise ConfigError("--learners", text, f"expected comma-separated learners of {LEARNERS}")
    for value in values:
        if value not in LEARNERS:
            raise ConfigError("--learners", value, f"must be one of {LEARNERS}")
        if values.count(value) > 1:
            raise ConfigError("--learners", value, "names a learner twice")
    return values


def summary_runs(runs: list[int]) -> int:
    """The R of the summary ratios, ``--breakdown`` and ``--learners``: 100 where it is timed
    (the issue's marks are stated at R = 100), else the largest R given."""
    return 100 if 100 in runs else max(runs)


def run(args: argparse.Namespace) -> int:
    if args.tables:
        path = Path(args.tables)
        payload = read_bench_json(path)
        try:
            text = markdown(payload)
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            reason = f"not a sosrl bench JSON file (its rows lack {err!r})"
            raise ArtifactError(path, reason) from None
        print(text, end="")
        return 0
    sizes = _counts(args.envs, "--envs")
    default_runs = (*RUN_COUNTS, 1000) if args.device.startswith("cuda") else RUN_COUNTS
    runs = _counts(args.runs, "--runs") if args.runs else list(default_runs)
    assembly_runs = _counts(args.assembly_runs, "--assembly-runs")
    if args.study_runs < 1:
        raise ConfigError("--study-runs", args.study_runs, "must be an integer >= 1")
    json_path = output_path(args.json, "--json", ".json", args.force) if args.json else None
    if args.threads < 1:
        raise ConfigError("--threads", args.threads, "must be an integer >= 1")
    if args.breakdown and args.only == "env":
        raise ConfigError("--breakdown", "--only env", "times a trainer step: drop --only env")
    if args.schedule and args.only == "env":
        raise ConfigError("--schedule", "--only env", "times the trainer: drop --only env")
    if args.against is not None and not args.schedule:
        raise ConfigError("--against", args.against, "times the authors' schedule: add --schedule")
    if args.against is not None:  # before any timing
        check_tree(Path(args.against))
    if args.agents < 1:
        raise ConfigError("--agents", args.agents, "must be an integer >= 1")
    learners = _learners(args.learners) if args.learners else []
    if learners and args.only == "env":
        raise ConfigError("--learners", "--only env", "times the trainer: drop --only env")
    require_device(args.device, "--device")
    if args.compile:
        require_compiler(args.device, "--compile")
    for learner in learners:  # what a learner needs of the team, refused before any timing
        try:
            bench_config(
                "box_pushing",
                summary_runs(runs),
                args.agents,
                args.device,
                args.compile,
                [f"train.learner={learner}"],
            )
        except ConfigError as err:
            raise ConfigError("--learners", learner, err.reason) from None
    torch.set_num_threads(args.threads)
    min_time = 0.25 if args.quick else 2.0
    rows: list[dict] = []
    summary: dict[str, object] = {}
    if args.only in (None, "env"):
        rows += _env_part(sizes, args, min_time)
    if args.only in (None, "train"):
        train_rows, summary = _train_part(runs, args, min_time, learners)
        rows += train_rows
        rows += _assembly_part(assembly_runs, args, min_time)
        study_rows, speedups = _study_part(args, min_time)
        rows += study_rows
        summary.update(speedups)
    if json_path is not None:
        meta = {
            "torch": torch.__version__,
            "threads": args.threads,
            "machine": platform.machine(),
            "processor": _processor(),
            "cuda": torch.cuda.get_device_name() if args.device.startswith("cuda") else None,
            "quick": args.quick,
            "date": time.strftime("%Y-%m-%d %H:%M %Z"),
            "command": " ".join(["sosrl", *map(shlex.quote, getattr(args, "argv", []))]),
        }
        make_folder(json_path.parent)
        write_json(json_path, {"meta": meta, "results": rows, **summary})
        print(f"-> {json_path}")
    return 0


def _processor() -> str:
    """The CPU's model name (Linux's ``/proc/cpuinfo``), else what ``platform`` says."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def read_bench_json(path: Path) -> dict:
    """A ``sosrl bench --json`` file, with a one-line error naming it when it is not one."""
    try:
        payload = json.loads(path.read_text())
        payload["meta"], payload["results"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ArtifactError(path, f"not a sosrl bench JSON file ({type(err).__name__})") from None
    return payload


def _env_part(sizes: list[int], args: argparse.Namespace, min_time: float) -> list[dict]:
    rows = []
    print(f"{'env':<28}{'worlds':>8}{'env-steps/s':>16}{'bare steps/s':>16}{'bare/env':>10}")
    for name, bench in ENV_BENCHES.items():
        for compiled in (False, True) if args.compile and name in COMPILABLE else (False,):
            extra = {"compile": True} if compiled else {}
            for size in sizes:
                r = bench(size, args.agents, device=args.device, min_time=min_time, **extra)
                rows.append(r.to_json())
                label = f"{name} (compiled)" if compiled else name
                print(
                    f"{label:<28}{size:>8}{r.env_steps_per_s:>16,.0f}"
                    f"{r.bare_steps_per_s:>16,.0f}{r.overhead:>10.2f}"
                )
    print()
    return rows


def _train_part(
    runs: list[int], args: argparse.Namespace, min_time: float, learners: Sequence[str] = ()
) -> tuple[list[dict], dict[str, object]]:
    dev, n = args.device, args.agents
    stock = bench_stock(n, device=dev, min_time=min_time)
    rows = [stock.to_json()]
    title = f"training (N = {n})"
    print(
        f"{title:<20}{'runs':>6}{'run-steps/s':>14}{'ms/step':>10}"
        f"{'vs stock':>10}{'floor/sosrl':>13}"
    )
    print(
        f"{'stock TorchRL IQL':<20}{1:>6}{stock.run_steps_per_s:>14,.0f}"
        f"{stock.ms_per_step:>10.2f}{1.0:>10.1f}{'':>13}"
    )
    ratios: dict[str, dict[int, tuple[float, float]]] = {"sosrl": {}, "sosrl_compiled": {}}
    of_compiled_floor: dict[int, float] = {}
    for r in runs:
        timed = bench_side_by_side(r, n, device=dev, min_time=min_time, compile=args.compile)
        floors = [timed.pop(name) for name in ("floor", "floor_compiled") if name in timed]
        floor = floors[0]
        for ours in timed.values():
            speedup = ours.run_steps_per_s / stock.run_steps_per_s
            fraction = floor.ms_per_step / ours.ms_per_step
            ratios[ours.name][r] = (speedup, fraction)
            rows.append(ours.to_json())
            label = "sosrl (compiled)" if ours.name == "sosrl_compiled" else "sosrl"
            print(
                f"{label:<20}{r:>6}{ours.run_steps_per_s:>14,.0f}{ours.ms_per_step:>10.2f}"
                f"{speedup:>10.1f}{fraction:>13.2f}"
            )
        if len(floors) == 2:  # the compiled trainer against the compiled arithmetic too
            of_compiled_floor[r] = floors[1].ms_per_step / timed["sosrl_compiled"].ms_per_step
        for f in floors:
            rows.append(f.to_json())
            label = "floor (compiled)" if f.name == "floor_compiled" else "floor"
            print(f"{label:<20}{r:>6}{f.run_steps_per_s:>14,.0f}{f.ms_per_step:>10.2f}")
        if r in of_compiled_floor:
            print(f"{'':<20}{'':>6}  compiled floor / compiled sosrl: {of_compiled_floor[r]:.2f}")
    at = summary_runs(runs)
    if learners:
        rows += _learners_part(learners, at, stock, args, min_time)
    eager = ratios["sosrl"]
    summary: dict[str, object] = {
        "speedup_vs_stock": eager[at][0],
        "fraction_of_floor": eager[at][1],
        "summary_runs": at,
    }
    if args.compile:  # against the eager floor, as the marks are stated, and the compiled one
        compiled = ratios["sosrl_compiled"]
        summary["speedup_vs_stock_compiled"] = compiled[at][0]
        summary["fraction_of_floor_compiled"] = compiled[at][1]
        summary["fraction_of_compiled_floor_compiled"] = of_compiled_floor[at]
    if args.breakdown:
        modes = (False, True) if args.compile else (False,)
        steps = [bench_breakdown(at, n, dev, min_time, compile=c) for c in modes]
        _print_breakdown(steps)
        summary["breakdown"] = [b.to_json() for b in steps]
    if args.schedule:
        timed = bench_schedule(at, args.agents, args.device, min_time, compile=args.compile)
        rows += [r.to_json() for r in timed.values()]
        summary["schedule"] = print_schedule(timed, at, args.compile)
    if args.against is not None:
        here = Path(__file__).resolve().parents[2]  # this source tree
        trees = {"this": here, "against": check_tree(Path(args.against))}
        n, threads = args.agents, args.threads
        summary["against"] = bench_trees(trees, at, n, args.compile, min_time, threads)
    return rows, summary


def _learners_part(
    learners: Sequence[str],
    runs: int,
    stock: TrainBenchResult,
    args: argparse.Namespace,
    min_time: float,
) -> list[dict]:
    """The trainer of each ``train.learner`` at R = ``runs`` (eager, and compiled with
    ``--compile``), each timed in turns with a floor of its own (the same bare IQL arithmetic),
    printed as the trainer rows are: against the stock loop and the eager floor, and the
    compiled trainer against the compiled floor on a line of its own."""
    dev, n = args.device, args.agents
    rows = []
    title = f"learners (N = {n})"
    print(
        f"\n{title:<26}{'runs':>6}{'run-steps/s':>14}{'ms/step':>10}"
        f"{'vs stock':>10}{'floor/sosrl':>13}"
    )
    modes = (False, True) if args.compile else (False,)
    for learner in learners:
        timed = bench_side_by_side(runs, n, dev, min_time, compile=args.compile, learner=learner)
        ours = [timed[row_name("sosrl", learner, c)] for c in modes]
        floors = [timed[row_name("floor", learner, c)] for c in modes]
        for result, compiled in zip(ours, modes, strict=True):
            speedup = result.run_steps_per_s / stock.run_steps_per_s
            fraction = floors[0].ms_per_step / result.ms_per_step
            label = f"sosrl, {learner}" + (", compiled" if compiled else "")
            print(
                f"{label:<26}{runs:>6}{result.run_steps_per_s:>14,.0f}"
                f"{result.ms_per_step:>10.2f}{speedup:>10.1f}{fraction:>13.2f}"
            )
        for result, compiled in zip(floors, modes, strict=True):
            label = "floor (compiled)" if compiled else "floor"
            print(
                f"{label:<26}{runs:>6}{result.run_steps_per_s:>14,.0f}{result.ms_per_step:>10.2f}"
            )
        if args.compile:
            fraction = floors[1].ms_per_step / ours[1].ms_per_step
            print(f"{'':<26}{'':>6}  compiled floor / compiled sosrl, {learner}: {fraction:.2f}")
        rows += [r.to_json() for r in (*ours, *floors)]
    return rows


def _assembly_part(runs: list[int], args: argparse.Namespace, min_time: float) -> list[dict]:
    """Self-assembly's training rows at its paper team (N = 12) and networks, beside the floor."""
    dev, n = args.device, PAPER_AGENTS["self_assembly"]
    rows = []
    print(f"\n{'self-assembly (N = 12)':<24}{'runs':>6}{'run-steps/s':>14}{'ms/step':>10}")
    for r in runs:
        timed = bench_side_by_side(r, n, dev, min_time, compile=args.compile, task="self_assembly")
        for name, result in timed.items():
            rows.append(result.to_json())
            print(f"{name:<24}{r:>6}{result.run_steps_per_s:>14,.0f}{result.ms_per_step:>10.2f}")
    return rows


def _study_part(args: argparse.Namespace, min_time: float) -> tuple[list[dict], dict[str, float]]:
    """Five W_f cells of ``--study-runs`` runs: packed into one training, and one by one."""
    rows, speedups = [], {}
    print(
        f"\nstudy: W_f ∈ {{0, 0.1, 1, 10, 100}}, {args.study_runs} runs a cell, N = {args.agents}"
    )
    for compiled in (False, True) if args.compile else (False,):
        timed, speedup = bench_packing(
            args.study_runs, args.agents, args.device, min_time, compile=compiled
        )
        for name, result in timed.items():
            rows.append(result.to_json())
            print(f"{name:<28}{result.run_steps_per_s:>14,.0f} run-steps/s")
        key = "packed_speedup_compiled" if compiled else "packed_speedup"
        speedups[key] = speedup
        print(f"{key:<28}{speedup:>14.2f}")
    return rows, speedups


def _print_breakdown(steps: list[StepBreakdown]) -> None:
    labels = ["sosrl (compiled)" if b.name == "sosrl_compiled" else "sosrl" for b in steps]
    print(f"\none step at R = {steps[0].runs}, phase by phase, in ms")
    print(f"{'':<34}" + "".join(f"{label:>18}" for label in labels))
    lines = [(f"  {phase}", [b.phases_ms[phase] for b in steps]) for phase in PHASES]
    lines += [
        ("sum of the phases", [sum(b.phases_ms.values()) for b in steps]),
        ("  of which outside the update", [b.outside_update_ms for b in steps]),
        ("step, timed in turns with the floor", [b.step_ms for b in steps]),
        ("floor (compiled alike)", [b.floor_ms for b in steps]),
    ]
    for text, values in lines:
        print(f"{text:<34}" + "".join(f"{v:>18.2f}" for v in values))
