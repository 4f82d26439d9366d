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
from sosrl.experiment import ExperimentConfig, load_config
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.modules.policy import q_net_for_env
from sosrl.modules.saving import load_networks
from sosrl.rundir.layout import CONFIG, EVAL, EVAL_TABLE, NETWORKS, SUMMARY


def read_run(run_dir: Path) -> tuple[ExperimentConfig, BatchedDuelingQNet, dict[str, Any]]:
    """Config, networks and summary of the finished run directory ``run_dir``."""
    if not run_dir.is_dir():
        raise ConfigError("RUN_DIR", str(run_dir), "no such run directory")
    for name in (CONFIG, NETWORKS, SUMMARY):
        if not (run_dir / name).is_file():
            raise ConfigError("RUN_DIR", str(run_dir), f"no {name}: not a finished training")
    cfg = read_run_config(run_dir / CONFIG)
    networks = read_networks(run_dir / NETWORKS, cfg)
    return cfg, networks, read_summary(run_dir / SUMMARY, cfg)


def read_networks(path: Path, cfg: ExperimentConfig) -> BatchedDuelingQNet:
    """A run's ``networks.pt``, checked to hold the networks its config makes."""
    networks = load_networks(path)
    # What config.yaml's task and env make: one world is enough to read the sizes off its specs.
    expected = q_net_for_env(make_env(cfg.task, 1, cfg.n_agents, cfg.env), cfg.train.hidden)
    sizes = ("in_features", "hidden", "n_actions")
    shape = (
        networks.n_runs,
        networks.n_agents,
        *(getattr(networks, k) for k in sizes),
        networks.agent_ids,
    )
    wanted = (
        cfg.train.runs,
        cfg.n_agents,
        *(getattr(expected, k) for k in sizes),
        cfg.train.agent_ids,
    )
    if shape != wanted:
        raise ArtifactError(
            path,
            f"(runs, agents, inputs, hidden, actions, agent indices) {shape} does not match "
            f"config.yaml's {wanted}",
        )
    return networks


def read_run_config(path: Path) -> ExperimentConfig:
    """A run's ``config.yaml``; an error in it names the file as well as the field."""
    if not path.is_file():
        raise ArtifactError(path, "no such file: not a run directory")
    try:
        return load_config(str(path))
    except ConfigError as err:
        raise ArtifactError(path, str(err)) from None


_SUMMARY_FIELDS = {"task": str, "n_agents": int, "runs": int, "env_steps": int}
_GREEDY_LISTS = {"outcome": int, "length": int, "return": float, "score_per_run": float}


def read_summary(path: Path, cfg: ExperimentConfig | None = None) -> dict[str, Any]:
    """A run's ``summary.json``, checked to hold a greedy test of every run: its fields, their
    types, one value per run; with the run's ``cfg``, its task, team size and runs too."""
    try:
        summary = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise ArtifactError(path, f"not a sosrl summary ({type(err).__name__})") from None
    problem = _summary_problem(summary)
    if problem is None and cfg is not None:
        for key, want in (("task", cfg.task), ("n_agents", cfg.n_agents), ("runs", cfg.train.runs)):
            if summary[key] != want:
                problem = f"{key} is {summary[key]!r}, where config.yaml has {want!r}"
                break
    if problem is not None:
        raise ArtifactError(path, f"not a whole sosrl summary: {problem}")
    return summary


def _summary_problem(summary: Any) -> str | None:
    """What is wrong with a summary's structure (None: nothing)."""
    if not isinstance(summary, dict):
        return "not a JSON object"
    for key, kind in _SUMMARY_FIELDS.items():
        if not _is(summary.get(key), kind):
            return f"{key} is {summary.get(key)!r}, not a {kind.__name__}"
    greedy = summary.get("greedy")
    if not isinstance(greedy, dict):
        return "no greedy test"
    for key, kind in _GREEDY_LISTS.items():
        values = greedy.get(key)
        if key == "score_per_run" and values is None:
            continue  # summaries of box-pushing before scores were recorded per run
        if not isinstance(values, list) or not all(_is(v, kind) for v in values):
            return f"greedy.{key} is not a list of {kind.__name__}s"
        if len(values) != summary["runs"]:
            return f"greedy.{key} has {len(values)} values for {summary['runs']} runs"
    if not all(v in _OUTCOMES for v in greedy["outcome"]):
        return f"greedy.outcome holds values other than {sorted(_OUTCOMES)}"
    if not isinstance(summary.get("evaluations", []), list):
        return "evaluations is not a list"
    return None


_OUTCOMES = {int(o) for o in Outcome}


def _is(value: Any, kind: type) -> bool:
    if isinstance(value, bool):
        return False
    if kind is float:
        return isinstance(value, (int, float))
    return isinstance(value, kind)


_ROW_FIELDS = {"test": str, "score_mean": float, "score_sem": float}


def read_eval_table(run_dir: Path) -> list[dict[str, Any]]:
    """A run's evaluation table (``eval/results.json``: one row per test), checked to be a
    list of rows with a test name and a score; its first row is the greedy test."""
    table = run_dir / EVAL / f"{EVAL_TABLE}.json"
    try:
        rows = json.loads(table.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise ArtifactError(table, f"not a sosrl evaluation table ({type(err).__name__})") from None
    if not isinstance(rows, list) or not rows or not all(isinstance(r, dict) for r in rows):
        raise ArtifactError(table, "not a sosrl evaluation table: not a list of rows")
    for i, row in enumerate(rows):
        for key, kind in _ROW_FIELDS.items():
            if not _is(row.get(key), kind):
                raise ArtifactError(table, f"row {i}'s {key} is {row.get(key)!r}")
    if rows[0]["test"] != "greedy":
        raise ArtifactError(table, "its first row is not the greedy test")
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
