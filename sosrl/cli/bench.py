"""``sosrl bench``: measured throughput, printed as a table and optionally written as JSON."""

from __future__ import annotations

import argparse
import json
import platform

import torch

from sosrl.bench import ENV_BENCHES
from sosrl.cli.common import output_path
from sosrl.config import ConfigError

FULL_SIZES = (1, 100, 1_000, 10_000)


def add_parser(sub: argparse._SubParsersAction, name: str) -> None:
    p = sub.add_parser(
        name,
        help="measure env throughput (env-steps/s) against the bare arithmetic",
        description="Measure each environment at several world counts with random actions, "
        "beside the same arithmetic without the TorchRL shell.",
    )
    p.add_argument("--quick", action="store_true", help="short timings (a few seconds in all)")
    p.add_argument("--json", metavar="PATH", help="also write the results as JSON")
    p.add_argument("--device", default="cpu", help="torch device, e.g. cpu or cuda")
    p.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    p.add_argument(
        "--envs",
        default=",".join(str(s) for s in FULL_SIZES),
        help="comma-separated world counts",
    )
    p.add_argument("--agents", type=int, default=5, help="team size N (default 5)")


def _sizes(text: str) -> list[int]:
    try:
        sizes = [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        raise ConfigError("--envs", text, "expected comma-separated integers") from None
    if not sizes or min(sizes) < 1:
        raise ConfigError("--envs", text, "world counts must be integers >= 1")
    return sizes


def run(args: argparse.Namespace) -> int:
    sizes = _sizes(args.envs)
    json_path = output_path(args.json, "--json", ".json") if args.json else None
    if args.threads < 1:
        raise ConfigError("--threads", args.threads, "must be an integer >= 1")
    if args.agents < 1:
        raise ConfigError("--agents", args.agents, "must be an integer >= 1")
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError("--device", args.device, "CUDA is not available on this machine")
    torch.set_num_threads(args.threads)
    min_time = 0.3 if args.quick else 2.0
    rows = []
    print(f"{'env':<14}{'worlds':>8}{'env-steps/s':>16}{'bare steps/s':>16}{'bare/env':>10}")
    for name, bench in ENV_BENCHES.items():
        for size in sizes:
            r = bench(size, args.agents, device=args.device, min_time=min_time)
            rows.append(r.to_json())
            print(
                f"{name:<14}{size:>8}{r.env_steps_per_s:>16,.0f}"
                f"{r.bare_steps_per_s:>16,.0f}{r.overhead:>10.2f}"
            )
    if json_path is not None:
        meta = {
            "torch": torch.__version__,
            "threads": args.threads,
            "machine": platform.machine(),
            "processor": platform.processor(),
            "quick": args.quick,
        }
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps({"meta": meta, "results": rows}, indent=2) + "\n")
        print(f"-> {json_path}")
    return 0
