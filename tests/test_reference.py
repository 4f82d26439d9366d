"""Goal fractions per episode window beside a reference table (sosrl compare)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from sosrl.cli import main
from sosrl.config import ConfigError
from sosrl.envs.step import Outcome
from sosrl.errors import ArtifactError
from sosrl.experiment import load_config
from sosrl.rundir.layout import EPISODES, write_config
from sosrl.studies.reference import (
    compare,
    ends,
    goal_fractions,
    read_windows,
    summarise,
    windows_of,
    write_windows,
)
from sosrl.trainers.episodes import EpisodeLog

REFERENCE = Path(__file__).resolve().parent.parent / "docs/data/authors_dqn_pytorch_n5_windows.csv"


def test_windows_are_the_whole_windows_of_a_budget():
    assert windows_of(10, 4).tolist() == [[0, 4], [4, 8]]
    assert windows_of(8000, 250).shape == (32, 2)


def test_goal_fractions_count_the_goals_of_each_whole_window_a_run_played():
    goal = np.array([[1, 0, 1, 1, 0, 0], [0, 0, 0, 1, 1, 1]], dtype=bool)
    played = np.array([6, 4])  # run 1 stopped after 4 episodes: its second window is unplayed
    fractions = goal_fractions(goal, played, np.array([[0, 2], [2, 4], [4, 6]]))
    assert fractions[0].tolist() == [0.5, 1.0, 0.0]
    assert fractions[1, :2].tolist() == [0.0, 0.5] and math.isnan(fractions[1, 2])


def test_a_run_ends_stuck_at_half_its_last_episodes_timed_out_and_converged_at_80_percent():
    goal, limit, hit = int(Outcome.SUCCESS), int(Outcome.TIME_LIMIT), int(Outcome.COLLISION)
    outcomes = np.array(
        [
            [hit] * 6 + [limit] * 2 + [goal] * 2,  # last 4: half at the limit
            [limit] * 6 + [goal] * 4,  # last 4: all goals
            [goal] * 10,  # played 6 of them: 2 of its last 4 at the limit... none
            [hit, limit, limit, goal] + [goal] * 6,
        ]
    )
    outcomes[2, :] = [hit, hit, goal, goal, goal, goal, limit, limit, limit, limit]
    played = np.array([10, 10, 6, 3])
    end = ends(outcomes, played, last=4)
    assert end["stuck"].tolist() == [True, False, False, True]  # run 3: 2 of its 3 episodes
    assert end["converged"].tolist() == [False, True, True, False]


def test_a_summary_holds_each_windows_spread_over_the_runs_that_played_it():
    fractions = np.array([[0.0, 0.2], [0.5, 0.6], [1.0, np.nan], [0.5, 0.4]])
    first, second = summarise(fractions, np.array([[0, 5], [5, 10]]))
    assert first == {
        "window_start": 0,
        "window_end": 5,
        "runs": 4,
        "mean": 50.0,
        "sem": round(np.std([0, 50, 100, 50], ddof=1) / 2, 2),
        "min": 0.0,
        "q25": 37.5,
        "median": 50.0,
        "q75": 62.5,
        "max": 100.0,
        "runs_ge_50": 3,
    }
    assert second["runs"] == 3 and second["mean"] == 40.0 and second["runs_ge_50"] == 1


def test_a_window_table_reads_back_as_written(tmp_path):
    windows = np.array([[0, 250], [250, 500]])
    fractions = np.array([[0.004, 0.5], [1.0, np.nan]])
    write_windows(tmp_path / "t.csv", windows, fractions, ["seed1", "seed2"])
    assert (tmp_path / "t.csv").read_text().splitlines() == [
        "window_start,window_end,seed1,seed2",
        "0,250,0.004,1",
        "250,500,0.5,",
    ]
    back, values, names = read_windows(tmp_path / "t.csv")
    assert back.tolist() == windows.tolist() and names == ["seed1", "seed2"]
    np.testing.assert_array_equal(values, fractions)


@pytest.mark.parametrize(
    "text, problem",
    [
        ("start,end,a\n0,1,0.5\n", "the header must be window_start, window_end"),
        ("window_start,window_end,a\n", "without windows"),
        ("window_start,window_end,a\n0,10,1.5\n", "outside \\[0, 1\\]"),
        ("window_start,window_end,a\n0,10,x\n", "line 2 holds a value that is not a number"),
        ("window_start,window_end,a,b\n0,10,0.5\n", "line 2 has 3 values, the header 4"),
        ("window_start,window_end,a\n0,10,0.5\n5,15,0.5\n", "must be non-empty, in order"),
    ],
)
def test_a_bad_window_table_is_refused_naming_the_file(tmp_path, text, problem):
    path = tmp_path / "ref.csv"
    path.write_text(text)
    with pytest.raises(ArtifactError, match=problem) as err:
        read_windows(path)
    assert str(path) in str(err.value)


def test_the_shipped_reference_holds_the_authors_seeds_over_8000_episodes():
    windows, fractions, names = read_windows(REFERENCE)
    assert windows.tolist() == windows_of(8000, 250).tolist()
    assert len(names) >= 20 and not np.isnan(fractions).any()
    # Their training converges: every seed at >= 80 % goals over the last 250 episodes.
    assert (fractions[:, -1] >= 0.8).all()


def fake_run(folder, goals: list[list[int]], played: list[int]):
    """A run directory of box_pushing_quick whose episodes reached the goal where ``goals``
    [runs, episodes] is 1 (a collision elsewhere), each run having played ``played``."""
    runs, episodes = len(goals), len(goals[0])
    cfg = load_config("box_pushing_quick", [f"train.runs={runs}"])
    folder.mkdir()
    write_config(cfg, folder)
    log = EpisodeLog(runs, episodes, ())
    success, collision = int(Outcome.SUCCESS), int(Outcome.COLLISION)
    log.outcomes[:] = torch.where(torch.tensor(goals) == 1, success, collision).to(torch.int8)
    log.count[:] = torch.tensor(played)
    log.save(folder / EPISODES)
    return folder


def test_sosrl_compare_sets_each_windows_runs_beside_the_references(tmp_path, capsys):
    ref = tmp_path / "ref.csv"
    write_windows(ref, np.array([[0, 2], [2, 4]]), np.array([[0.0, 0.5], [0.5, 1.0]]), ["a", "b"])
    run = fake_run(tmp_path / "mine", [[1, 1, 0, 0], [0, 1, 1, 1], [0, 0, 1, 1]], [4, 4, 3])
    out = tmp_path / "cmp"
    assert main(["compare", str(run), "--reference", str(ref), "--out", str(out)]) == 0
    with open(out / "goal_windows.csv") as f:
        rows = list(csv.DictReader(f))
    assert [(r["source"], r["window_start"], r["runs"], r["mean"]) for r in rows] == [
        ("reference", "0", "2", "25.0"),
        ("reference", "2", "2", "75.0"),
        ("mine", "0", "3", "50.0"),  # goals 2/2, 1/2, 0/2
        ("mine", "2", "2", "50.0"),  # 0/2, 2/2; the third run played 3 of the 4 episodes
    ]
    assert [r["within_range"] for r in rows[2:]] == ["True", "True"]
    assert (out / "goal_windows.png").stat().st_size > 0
    with open(out / "runs.csv") as f:
        (facts,) = list(csv.DictReader(f))
    assert facts == {
        "source": "mine",
        "runs": "3",
        "stuck": "0",
        "converged": "0",
        "episodes_min": "3",
        "episodes_max": "4",
    }
    assert (out / "mine_windows.csv").read_text().splitlines()[1] == "0,2,1,0.5,0"
    assert "mine  episodes     0-2" in capsys.readouterr().out
    # Nothing already written is overwritten without --force.
    assert main(["compare", str(run), "--reference", str(ref), "--out", str(out)]) == 2
    assert "--out" in capsys.readouterr().err


@pytest.mark.parametrize(
    "labels, problem",
    [(["a", "a"], "must differ"), (["reference"], "must differ"), (["x/y"], "no '/'")],
)
def test_compare_refuses_labels_that_cannot_name_its_files(tmp_path, labels, problem):
    ref = tmp_path / "ref.csv"
    write_windows(ref, np.array([[0, 2]]), np.array([[0.5]]), ["a"])
    run = fake_run(tmp_path / "mine", [[1, 1]], [2])
    dirs = [run] * len(labels)
    with pytest.raises(ConfigError, match=problem):
        compare(dirs, ref, tmp_path / "out", labels)
    assert not (tmp_path / "out").exists()  # refused before anything is written
