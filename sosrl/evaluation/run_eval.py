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

from sosrl.config import ConfigError, check
from sosrl.envs.registry import get_task, make_env
from sosrl.evaluation.report_tables import standard_error
from sosrl.evaluation.transfer import network_sets, transfer_test
from sosrl.experiment import ExperimentConfig, load_config
from sosrl.modules.policy import q_net_for_env


@dataclass(frozen=True)
class EvalConfig:
    """What to test after training (a study's ``eval:`` section, or ``sosrl eval``'s options)."""

    noise: tuple[float, ...] = (0.1,)
    team_sizes: tuple[int, ...] = ()
    """Test team sizes #Ts; empty means the trained team size only."""
    sets: int = 50
    """Network sets (runs) tested, at most."""
    episodes: int = 100
    """Test episodes per set."""

    def validate(self, prefix: str = "") -> None:
        p = f"{prefix}." if prefix else ""
        check(
            len(self.noise) >= 1 and all(0 <= x <= 1 for x in self.noise),
            f"{p}noise",
            self.noise,
            "needs noise levels in [0, 1]",
        )
        check(
            all(n >= 1 for n in self.team_sizes),
            f"{p}team_sizes",
            self.team_sizes,
            "team sizes must be >= 1",
        )
        check(self.sets >= 1, f"{p}sets", self.sets, "must be >= 1")
        check(self.episodes >= 1, f"{p}episodes", self.episodes, "must be >= 1")


def read_run(run_dir: Path) -> tuple[ExperimentConfig, Any, dict]:
    """Config, networks and summary of a finished run directory, with clear errors."""
    import json

    from sosrl.trainers.outputs import load_networks

    for name in ("config.yaml", "networks.pt", "summary.json"):
        if not (run_dir / name).is_file():
            raise ConfigError("RUN_DIR", str(run_dir), f"no {name}: not a finished training")
    cfg = load_config(str(run_dir / "config.yaml"))
    networks = load_networks(run_dir / "networks.pt")
    # What config.yaml's task and env make: one world is enough to read the sizes off its specs.
    expected = q_net_for_env(make_env(cfg.task, 1, cfg.n_agents, cfg.env), cfg.train.hidden)
    sizes = ("in_features", "hidden", "n_actions")
    shape = (networks.n_runs, networks.n_agents, *(getattr(networks, k) for k in sizes))
    wanted = (cfg.train.runs, cfg.n_agents, *(getattr(expected, k) for k in sizes))
    if shape != wanted:
        raise ConfigError(
            "RUN_DIR",
            str(run_dir),
            f"networks.pt (runs, agents, inputs, hidden, actions) {shape} does not match "
            f"config.yaml's {wanted}",
        )
    try:
        summary = json.loads((run_dir / "summary.json").read_text())
        summary["greedy"]["outcome"]
    except (ValueError, KeyError, TypeError) as err:
        raise ConfigError(
            "RUN_DIR", str(run_dir), f"summary.json is not a sosrl summary ({type(err).__name__})"
        ) from None
    return cfg, networks, summary


def greedy_row(cfg: ExperimentConfig, summary: dict) -> dict[str, Any]:
    """The quality-of-knowledge score: % of runs whose greedy test succeeded (box-pushing)."""
    greedy = summary["greedy"]
    if "score_per_run" in greedy:
        x = torch.tensor(greedy["score_per_run"], dtype=torch.float32)
    else:  # box-pushing's score from the outcomes alone
        x = 100.0 * (torch.tensor(greedy["outcome"]) == 1).float()
    sem = standard_error(x)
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


def evaluate_run(
    run_dir: Path, spec: EvalConfig, seed: int = 0, device: str = "cpu", progress=None
) -> list[dict[str, Any]]:
    """All table rows for ``run_dir`` under ``spec`` (see the module docstring)."""
    spec.validate()
    cfg, networks, summary = read_run(run_dir)
    success = torch.tensor(summary["greedy"]["outcome"]) == 1
    gen = torch.Generator().manual_seed(seed)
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
                seed=seed,
                device=device,
            )
            rows.append({"test": "transfer", **result.row()})
            if progress is not None:
                progress(rows[-1])
    return rows


def score_name(task: str) -> str:
    return get_task(task).score_name
