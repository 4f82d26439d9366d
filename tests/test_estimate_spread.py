"""A cell priced run by run (sosrl.studies.estimate.spread): each run's steps to the budget from a
smaller scale's episode log, the stretches of a training whose finished runs are dropped, the
step's cost between one run's and all runs', and an estimate that uses them."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
import yaml
from helpers import EASY_STUDY_LAYOUT

from sosrl.bench.calibration import TestTiming, TrainingTiming
from sosrl.experiment import load_config
from sosrl.studies.config import load_study
from sosrl.studies.estimate import Calibrator, StudyEstimate, estimate_study
from sosrl.studies.estimate.spread import (
    at_runs,
    per_step_at,
    smaller_scale_log,
    steps_to_budget,
    stretches,
)
from sosrl.studies.estimate.table import format_estimate
from sosrl.trainers.episodes import EpisodeLog
from sosrl.trainers.loop import updates_between


def _log(path, lengths: list[list[int]], budget: int):
    """An episode log of runs that played the episodes of ``lengths``."""
    log = EpisodeLog(len(lengths), budget, ())
    for r, row in enumerate(lengths):
        log.lengths[r, : len(row)] = torch.tensor(row, dtype=torch.int32)
        log.count[r] = len(row)
    path.parent.mkdir(parents=True, exist_ok=True)
    return log.save(path)


def test_a_runs_steps_are_exact_where_it_played_the_budget_and_extended_where_not(tmp_path):
    path = _log(tmp_path / "episodes.npz", [[2, 2, 2, 2, 2], [4, 6, 8]], budget=5)
    # Run 0 played 5 episodes: its first 4 take 8 steps. Run 1 played 3 (18 steps): 2 more at
    # the mean length of its last ones (6) make 30.
    assert steps_to_budget(path, 4).tolist() == [8.0, 4 + 6 + 8 + 6.0]
    assert steps_to_budget(path, 5).tolist() == [10.0, 18 + 2 * 6.0]


def test_finished_runs_are_dropped_as_the_trainer_drops_them():
    steps = np.array([10.0, 20.0, 30.0, 40.0])
    # A look every 5 steps: at 20 two of four are unfinished (a half): two stepped from there;
    # at 30 one of two: one stepped to the end.
    assert stretches(steps, 0.5, every=5) == [(20.0, 4), (10.0, 2), (10.0, 1)]
    assert stretches(steps, 0.0, every=5) == [(40.0, 4)]  # never dropped
    # A look every 25 steps: at 25 two of four are unfinished, two stepped to the end.
    assert stretches(steps, 0.5, every=25) == [(25.0, 4), (15.0, 2)]
    assert sum(length for length, _ in stretches(steps, 0.5, every=7)) == 40.0


def test_a_steps_cost_lies_between_one_runs_and_all_runs_linearly():
    assert per_step_at(100, 100, 5.0, 2.4) == 5.0
    assert per_step_at(1, 100, 5.0, 2.4) == 2.4
    assert per_step_at(50, 100, 5.0, 2.4) == pytest.approx(2.4 + 2.6 * 49 / 99)
    assert per_step_at(1, 1, 3.0, 2.0) == 3.0


def test_runs_of_another_count_are_drawn_as_their_quantiles():
    steps = np.array([3.0, 1.0, 4.0, 2.0])
    assert at_runs(steps, 8).tolist() == [1.0, 1.0, 2.0, 2.0, 3.0, 3.0, 4.0, 4.0]
    assert at_runs(steps, 4).tolist() == [1.0, 2.0, 3.0, 4.0]  # the runs themselves
    assert at_runs(steps, 2).tolist() == [1.0, 3.0]  # the quartiles' values


def test_the_smaller_scale_with_the_most_episodes_is_the_one_read(tmp_path):
    paper = tmp_path / "study-paper"
    paper.mkdir()
    for scale, played in (("quick", 3), ("medium", 6), ("other", 9)):
        run = tmp_path / f"study-{scale}" / "cells" / "n_agents=5"
        _log(run / "episodes.npz", [[5] * played], budget=played)
        if scale != "other":  # "other" has not finished its training: not read
            (run / "summary.json").write_text(json.dumps({}))
    found = smaller_scale_log(paper, "n_agents=5")
    assert found == tmp_path / "study-medium" / "cells" / "n_agents=5" / "episodes.npz"
    assert smaller_scale_log(paper, "n_agents=3") is None
    assert smaller_scale_log(tmp_path / "elsewhere-paper", "n_agents=5") is None


class FixedTimings(Calibrator):
    """Calibrations of known seconds: an env step of R runs acts in 1 ms + 0.1 ms · R and
    updates in 0.2 ms · R; a training builds in 1 s; every calibration episode lasts 20 steps;
    a test step takes 1 ms. What the estimate makes of them is then known exactly."""

    def _train(self, configs, compile=False):
        runs = sum(c.train.runs for c in configs)
        lengths, endings = (20.0,) * len(configs), ({"collision": 1.0},) * len(configs)
        return TrainingTiming(1e-3 + 1e-4 * runs, 2e-4 * runs, 1.0, 0.0, lengths, endings)

    def test(self, task, env_cfg, worlds, agents, hidden, noise, device):
        return TestTiming(1e-3, 0.0, 0.0, torch.zeros(2, 3))


def _spread_study(tmp_path, *overrides: str):
    source = tmp_path / "spread.yaml"
    study = {
        "name": "spread",
        "base": "box_pushing",
        "grid": {"n_agents": [2]},
        "overrides": {
            **EASY_STUDY_LAYOUT,
            "env.max_steps": 1000,
            "train.runs": 4,
            "train.episodes": 100,
            **{k: yaml.safe_load(v) for k, v in (o.split("=") for o in overrides)},
        },
        "eval": {"noise": [0.1], "team_sizes": [2], "sets": 2, "episodes": 4},
    }
    source.write_text(yaml.safe_dump(study))
    return load_study(str(source))


def test_a_cell_is_priced_run_by_run_from_its_smaller_scale_with_finished_runs_dropped(tmp_path):
    out = tmp_path / "out"

    def estimate(*overrides: str) -> StudyEstimate:
        study = _spread_study(tmp_path, *overrides)
        return estimate_study(study, "quick", [], out, calibrator=FixedTimings())

    mean_run = estimate()
    # The same cell at medium: three runs of 10-step episodes, one of 600-step ones.
    medium = out / "spread-medium" / "cells" / "n_agents=2"
    log = _log(medium / "episodes.npz", [[10] * 100] * 3 + [[600] * 100], budget=100)
    (medium / "summary.json").write_text(json.dumps({}))
    dropped, stepped = estimate(), estimate("train.drop_finished=0")

    (cell,) = dropped.trainings[0].cells
    assert cell.spread == log and cell.steps == 60_000 and cell.mark == "~"
    (mean,) = mean_run.trainings[0].cells
    assert mean.spread is None and mean.steps == 100 * 20  # the mean calibration episode
    schedule = load_config("box_pushing").train  # the study keeps its update schedule

    def seconds(first: int, last: int, runs: int) -> float:
        acting, update = 1e-3 + 1e-4 * runs, 2e-4 * runs
        return (last - first) * acting + updates_between(first, last, schedule) * update

    # 3 of 4 runs finish by the first look (5,000 steps): one run from there to 60,000.
    assert dropped.trainings[0].train_s == pytest.approx(
        1.0 + seconds(0, 5_000, 4) + seconds(5_000, 60_000, 1)
    )
    assert stepped.trainings[0].train_s == pytest.approx(1.0 + seconds(0, 60_000, 4))
    assert mean_run.trainings[0].train_s == pytest.approx(1.0 + seconds(0, 2_000, 4))
    assert str(log) in format_estimate(dropped)
