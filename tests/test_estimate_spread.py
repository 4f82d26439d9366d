"""A cell priced run by run (sosrl.studies.estimate.spread): each run's steps to the budget from a
smaller scale's episode log, the stretches of a training whose finished runs are dropped, the
step's cost between one run's and all runs', and an estimate that uses them."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from sosrl.studies.estimate.spread import (
    at_runs,
    per_step_at,
    smaller_scale_log,
    steps_to_budget,
    stretches,
)
from sosrl.trainers.episodes import EpisodeLog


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
    out = at_runs(np.array([1.0, 2.0, 3.0, 4.0]), 8)
    assert len(out) == 8 and out.min() >= 1.0 and out.max() <= 4.0
    assert np.all(np.diff(out) >= 0)
    assert at_runs(np.array([7.0, 7.0]), 3).tolist() == [7.0, 7.0, 7.0]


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
