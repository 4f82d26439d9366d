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

from sosrl.config import check
from sosrl.evaluation.transfer import network_sets, transfer_test
from sosrl.rundir.read import greedy_scores, greedy_success, read_run
from sosrl.statistics import standard_error
from sosrl.trainers.config import ExperimentConfig, episode_env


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

    def check_layout(self, env: Any, field: str = "team_sizes") -> None:
        """Refuse test team sizes that the layout of ``env`` (a task's env config) cannot
        hold (see ``largest_team``), before any test is played."""
        largest = env.largest_team()
        too_big = [n for n in self.team_sizes if largest is not None and n > largest]
        check(not too_big, field, self.team_sizes, f"this layout holds at most {largest} agents")


def greedy_row(cfg: ExperimentConfig, summary: dict) -> dict[str, Any]:
    """The quality-of-knowledge row: the mean ± SEM over runs of each run's greedy-test score
    (box-pushing: % of runs that succeed; self-assembly: R_goal)."""
    x = greedy_scores(summary)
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
        "score_sem": standard_error(x),
    }


def evaluate_run(
    run_dir: Path, spec: EvalConfig, seed: int = 0, device: str = "cpu", progress=None
) -> list[dict[str, Any]]:
    """All table rows for ``run_dir`` under ``spec`` (see the module docstring)."""
    spec.validate()
    cfg, networks, summary = read_run(run_dir)
    spec.check_layout(cfg.env)
    success = torch.from_numpy(greedy_success(summary))
    gen = torch.Generator().manual_seed(seed)
    runs = network_sets(cfg.task, success, spec.sets, gen)
    rows = [greedy_row(cfg, summary)]
    if not runs:
        return rows  # no successful run to transfer from
    sizes: Sequence[int] = spec.team_sizes or (cfg.n_agents,)
    for p in spec.noise:
        for n_test in sizes:
            env_cfg = episode_env(cfg, n_test)  # the time limit of a team of n_test
            result = transfer_test(
                cfg.task,
                env_cfg,
                networks,
                runs,
                n_test,
                spec.episodes,
                p,
                env_cfg.max_steps,
                seed=seed,
                device=device,
            )
            rows.append({"test": "transfer", **result.row()})
            if progress is not None:
                progress(rows[-1])
    return rows
