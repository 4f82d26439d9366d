"""Evaluate a finished training's run directory: greedy test, noise-injected transfer tests.

:func:`evaluate_run` reads ``config.yaml``, ``networks.pt`` and ``summary.json`` (the greedy test
made at the end of training), then for every noise level and test team size plays the transfer
test (SPEC §4) and returns one table row per setting, with the greedy score first.

Two options reproduce the authors' public implementation instead of the paper's text:
``max_steps`` (their noise test stops each episode after 201 steps, while training allows 501)
and ``select="best"`` (they report the best half of the seeds, ranked per test team size on
the reported scores themselves; see docs/evaluation.md for the bias this brings).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, get_args

import torch

from sosrl.config import check
from sosrl.experiment import ExperimentConfig
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.rollouts.protocol import transfer_tests
from sosrl.rollouts.transfer import best_runs, network_sets
from sosrl.rundir.read import greedy_scores, greedy_success, read_run
from sosrl.statistics import standard_error

Selection = Literal["successful", "best"]
SELECTIONS: tuple[str, ...] = get_args(Selection)
"""The values of :attr:`EvalConfig.select`."""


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
    max_steps: int = 0
    """Step cap of every transfer-test episode, in env steps of the test team (the env
    truncates there too). 0: the trained config's own episode limit for a team of #Ts
    (``episode_env``: with ``train.step_unit=agent`` that limit is converted to env steps;
    this cap is not converted). The authors' noise test: 201."""
    select: Selection = "successful"
    """Which runs are the network sets. ``successful``: up to ``sets`` drawn at random among
    the runs whose greedy test succeeded (box-pushing; self-assembly: among all runs), the same
    sets for every setting (SPEC §4). ``best``: the authors' choice: every run is tested, then
    for each test team size the ``min(sets, R)`` runs of the highest score at the first noise
    level are kept (ties by the later levels in order, then the lower run index), and every
    noise level of that size is reported over them. It ranks on the reported scores, so it
    favours high ones (docs/evaluation.md)."""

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
        check(
            isinstance(self.max_steps, int)
            and not isinstance(self.max_steps, bool)
            and self.max_steps >= 0,
            f"{p}max_steps",
            self.max_steps,
            "must be an integer >= 0 (0: the trained episode limit)",
        )
        check(
            self.select in SELECTIONS,
            f"{p}select",
            self.select,
            f"must be one of {list(SELECTIONS)}",
        )

    def check_team_sizes(self, cfg: ExperimentConfig, field: str = "team_sizes") -> None:
        """Refuse test team sizes that the trained run ``cfg`` cannot field, before any test
        is played: more agents than its layout holds (see ``largest_team``), or than its
        networks' agent-index inputs are padded to (``train.agent_ids``, SPEC §1)."""
        largest = cfg.env.largest_team()
        too_big = [n for n in self.team_sizes if largest is not None and n > largest]
        check(not too_big, field, self.team_sizes, f"this layout holds at most {largest} agents")
        ids = cfg.train.agent_ids
        too_big = [n for n in self.team_sizes if ids and n > ids]
        check(
            not too_big,
            field,
            self.team_sizes,
            f"the networks' agent-index inputs are padded to {ids} agents (train.agent_ids)",
        )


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


def sets_to_test(spec: EvalConfig, runs: int) -> int:
    """The most network sets :func:`evaluate_run` tests of ``runs`` runs: every run with
    ``select="best"`` (it ranks them all), else ``min(spec.sets, runs)`` (box-pushing tests
    only the runs that passed their greedy test, so often fewer)."""
    return runs if spec.select == "best" else min(spec.sets, runs)


Progress = Callable[[dict[str, Any]], None]
"""Called with each transfer row as soon as it is known (with ``select="best"``, the rows of a
test team size come together, once all its noise levels are played)."""


def evaluate_run(
    run_dir: Path,
    spec: EvalConfig,
    seed: int = 0,
    device: str = "cpu",
    progress: Progress | None = None,
    known: Sequence[dict[str, Any]] = (),
) -> list[dict[str, Any]]:
    """All table rows for ``run_dir`` under ``spec`` (see the module docstring): the greedy row,
    then one transfer row per (noise level, test team size), noise levels outer.

    ``known``: transfer rows an interrupted evaluation of the same run, ``spec`` and ``seed``
    gave (what ``progress`` was called with). Their settings are not played again (with
    ``select="best"``, a test team size whose every noise level is known); each setting draws
    from ``seed`` alone, so the rows are the same as those of an uninterrupted evaluation."""
    spec.validate()
    cfg, networks, summary = read_run(run_dir)
    spec.check_team_sizes(cfg)
    rows = [greedy_row(cfg, summary)]
    sizes: Sequence[int] = spec.team_sizes or (cfg.n_agents,)
    done = {_setting(r): r for r in known if r.get("test") == "transfer"}
    if spec.select == "best":
        return rows + _best_rows(cfg, networks, spec, sizes, seed, device, progress, done)
    success = torch.from_numpy(greedy_success(summary))
    gen = torch.Generator().manual_seed(seed)
    runs = network_sets(cfg.task, success, spec.sets, gen)
    if not runs:
        return rows  # no successful run to transfer from
    for p in spec.noise:
        for n_test in sizes:
            if (float(p), n_test) in done:
                rows.append(done[float(p), n_test])
                continue
            (result,) = transfer_tests(
                cfg, networks, runs, [n_test], [p], spec.episodes, spec.max_steps, seed, device
            )
            rows.append({"test": "transfer", **result.row()})
            if progress is not None:
                progress(rows[-1])
    return rows


def _setting(row: dict[str, Any]) -> tuple[float, int]:
    """A transfer row's setting: (noise level, test team size)."""
    return float(row["noise"]), int(row["tested"])


def _best_rows(
    cfg: ExperimentConfig,
    networks: BatchedDuelingQNet,
    spec: EvalConfig,
    sizes: Sequence[int],
    seed: int,
    device: str,
    progress: Progress | None,
    done: dict[tuple[float, int], dict[str, Any]],
) -> list[dict[str, Any]]:
    """``select="best"``: every run tested once per (noise level, #Ts); per #Ts the best
    ``min(sets, R)`` runs by :func:`~sosrl.rollouts.transfer.best_runs` on those scores; the
    rows over the kept runs, noise levels outer. The authors' code, not SPEC §4's draw. A #Ts
    whose rows at every noise level are ``done`` is not played again."""
    every_run = list(range(sets_to_test(spec, networks.n_runs)))
    kept: dict[tuple[int, int], dict[str, Any]] = {}  # rows by (noise index, size index)
    for j, n_test in enumerate(sizes):
        if all((float(p), n_test) in done for p in spec.noise):
            kept |= {(i, j): done[float(p), n_test] for i, p in enumerate(spec.noise)}
            continue
        results = list(
            transfer_tests(
                cfg,
                networks,
                every_run,
                [n_test],
                spec.noise,
                spec.episodes,
                spec.max_steps,
                seed,
                device,
            )
        )
        best = best_runs([r.set_scores for r in results], spec.sets)
        for i, result in enumerate(results):
            kept[i, j] = {"test": "transfer", **result.subset(best).row()}
            if progress is not None:
                progress(kept[i, j])
    return [kept[i, j] for i in range(len(spec.noise)) for j in range(len(sizes))]
