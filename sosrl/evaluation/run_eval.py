"""Evaluate a finished training's run directory: greedy test, noise-injected transfer tests.

:func:`evaluate_run` reads ``config.yaml``, ``networks.pt`` and ``summary.json`` (the greedy test
made at the end of training), then for every noise level and test team size plays the transfer
test (SPEC §4) and returns one table row per setting, with the greedy score first.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from sosrl.config import ConfigError
from sosrl.envs.registry import get_task
from sosrl.evaluation.transfer import network_sets, transfer_test
from sosrl.experiment import ExperimentConfig, load_config


@dataclass(frozen=True)
class EvalSpec:
    """What to test."""

    noise: tuple[float, ...] = (0.1,)
    team_sizes: tuple[int, ...] = ()
    """#Ts values; empty means the trained team size only."""
    sets: int = 50
    episodes: int = 100
    seed: int = 0
    device: str = "cpu"

    def validate(self) -> None:
        for p in self.noise:
            if not 0.0 <= p <= 1.0:
                raise ConfigError("--noise", p, "noise levels must lie in [0, 1]")
        for n in self.team_sizes:
            if n < 1:
                raise ConfigError("--team-sizes", n, "team sizes must be >= 1")
        if self.sets < 1:
            raise ConfigError("--sets", self.sets, "must be >= 1")
        if self.episodes < 1:
            raise ConfigError("--episodes", self.episodes, "must be >= 1")


def read_run(run_dir: Path) -> tuple[ExperimentConfig, Any, dict]:
    """Config, networks and summary of a finished run directory, with clear errors."""
    import json

    from sosrl.trainers.outputs import load_networks

    for name in ("config.yaml", "networks.pt", "summary.json"):
        if not (run_dir / name).is_file():
            raise ConfigError("RUN_DIR", str(run_dir), f"no {name}: not a finished training")
    cfg = load_config(str(run_dir / "config.yaml"))
    networks = load_networks(run_dir / "networks.pt")
    if (networks.n_runs, networks.n_agents) != (cfg.train.runs, cfg.n_agents):
        raise ConfigError("RUN_DIR", str(run_dir), "networks.pt does not match config.yaml")
    summary = json.loads((run_dir / "summary.json").read_text())
    return cfg, networks, summary


def greedy_row(cfg: ExperimentConfig, summary: dict) -> dict[str, Any]:
    """The quality-of-knowledge score: % of runs whose greedy test succeeded (box-pushing)."""
    success = torch.tensor(summary["greedy"]["outcome"]) == 1
    x = 100.0 * success.float()
    sem = float(x.std() / len(x) ** 0.5) if len(x) > 1 else 0.0
    return {
        "test": "greedy",
        "task": cfg.task,
        "trained": cfg.n_agents,
        "tested": cfg.n_agents,
        "noise": 0.0,
        "episodes": 1,
        "sets": len(x),
        "runs": "",
        "score_mean": float(x.mean()),
        "score_sem": sem,
    }


def evaluate_run(run_dir: Path, spec: EvalSpec, progress=None) -> list[dict[str, Any]]:
    """All table rows for ``run_dir`` under ``spec`` (see the module docstring)."""
    spec.validate()
    cfg, networks, summary = read_run(run_dir)
    success = torch.tensor(summary["greedy"]["outcome"]) == 1
    gen = torch.Generator().manual_seed(spec.seed)
    runs = network_sets(cfg.task, success, spec.sets, gen)
    rows = [greedy_row(cfg, summary)]
    if not runs:
        return rows  # no successful run to transfer from
    sizes: Sequence[int] = spec.team_sizes or (cfg.n_agents,)
    for p in spec.noise:
        for n_test in sizes:
            result = transfer_test(
                cfg.task,
                cfg.env,
                networks,
                runs,
                n_test,
                spec.episodes,
                p,
                cfg.env.max_steps,
                seed=spec.seed,
                device=spec.device,
            )
            rows.append({"test": "transfer", **result.row()})
            if progress is not None:
                progress(rows[-1])
    return rows


def score_name(task: str) -> str:
    return get_task(task).score_name
