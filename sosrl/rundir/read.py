"""Reading a finished run directory back: its config, networks and summary, checked to agree.

Every problem is an :class:`~sosrl.errors.InputError` naming the directory or file: a missing
file, a file that is not what its name says, networks whose sizes differ from what the run's
config makes.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from sosrl.config import ConfigError
from sosrl.envs.registry import make_env
from sosrl.envs.step import Outcome
from sosrl.errors import ArtifactError
from sosrl.experiment import load_config
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.modules.policy import q_net_for_env
from sosrl.modules.saving import load_networks
from sosrl.rundir.layout import CONFIG, EVAL, EVAL_TABLE, NETWORKS, SUMMARY
from sosrl.trainers.config import ExperimentConfig


def read_run(run_dir: Path) -> tuple[ExperimentConfig, BatchedDuelingQNet, dict[str, Any]]:
    """Config, networks and summary of the finished run directory ``run_dir``."""
    for name in (CONFIG, NETWORKS, SUMMARY):
        if not (run_dir / name).is_file():
            raise ConfigError("RUN_DIR", str(run_dir), f"no {name}: not a finished training")
    cfg = load_config(str(run_dir / CONFIG))
    networks = load_networks(run_dir / NETWORKS)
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
    return cfg, networks, read_summary(run_dir / SUMMARY)


def read_summary(path: Path) -> dict[str, Any]:
    """A run's ``summary.json``, checked to hold a greedy test."""
    try:
        summary = json.loads(path.read_text())
        summary["greedy"]["outcome"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ArtifactError(path, f"not a sosrl summary ({type(err).__name__})") from None
    return summary


def read_eval_table(run_dir: Path) -> list[dict[str, Any]]:
    """A run's evaluation table (``eval/results.json``: one row per test), checked to be a
    list of rows; its first row is the greedy test."""
    table = run_dir / EVAL / f"{EVAL_TABLE}.json"
    try:
        rows = json.loads(table.read_text())
        if not isinstance(rows, list) or not rows or not all(isinstance(r, dict) for r in rows):
            raise TypeError("not a list of rows")
    except (OSError, ValueError, TypeError) as err:
        raise ArtifactError(table, f"not a sosrl evaluation table ({type(err).__name__})") from None
    return rows


def greedy_scores(summary: dict[str, Any]) -> np.ndarray:
    """Each run's greedy-test score ``[runs]``, 0–100 (SPEC §4: box-pushing 100 on success,
    self-assembly R_goal), from a run's summary."""
    greedy = summary["greedy"]
    if "score_per_run" in greedy:
        return np.asarray(greedy["score_per_run"], dtype=np.float64)
    return 100.0 * greedy_success(summary)  # box-pushing's score from the outcomes alone


def greedy_success(summary: dict[str, Any]) -> np.ndarray:
    """``[runs]`` bool: the runs whose greedy test succeeded."""
    return np.asarray(summary["greedy"]["outcome"]) == int(Outcome.SUCCESS)
