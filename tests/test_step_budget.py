"""An env-step budget per run (``train.env_steps``): training ends at that step or at
``train.episodes``, whichever comes first; alone, packed and resumed alike."""

import json

import numpy as np
import pytest
import torch
import yaml
from helpers import EASY_LAYOUT, EASY_STUDY_LAYOUT, assert_packed_as_alone
from tensordict import TensorDict

from sosrl.cli import main
from sosrl.config import ConfigError
from sosrl.experiment import load_config
from sosrl.statistics import curve_over_steps, curve_with_sem, final_mean
from sosrl.studies.status import done_share, format_status
from sosrl.trainers.episodes import EpisodeLog
from sosrl.trainers.loop import train

SMALL = [*EASY_LAYOUT, "train.runs=3", "train.batch_size=8", "train.checkpoint_every=0"]


def _step(done, steps, reward=1.0):
    """One collector step ``[2, 1]`` of two worlds: ``done`` and each world's episode length."""
    return TensorDict(
        {
            "next": {
                "agents": {"reward": torch.full((2, 1, 1, 1), reward)},
                "done": torch.tensor(done).reshape(2, 1, 1),
                "info": {
                    "step_count": torch.tensor(steps).reshape(2, 1),
                    "outcome": torch.ones(2, 1, dtype=torch.long),
                },
            }
        },
        batch_size=(2, 1),
    )


def test_the_episode_log_stops_the_unfinished_runs_at_the_step_budget():
    log = EpisodeLog(2, 3, (), step_budget=4)
    # Run 0 plays three one-step episodes; run 1 one episode that is still open at step 4.
    for step in (1, 2, 3):
        just = log.record(_step([True, False], [1, step])) | log.stop(step)
        assert not log.stop(step).any()  # before the budget nobody is stopped
    assert just.tolist() == [True, False] and log.finished.tolist() == [True, False]
    assert log.progress(3) == 3 + 2  # run 0 all of its 3; run 1 3/4 of the steps, of 3 episodes
    log.record(_step([False, False], [1, 4]))
    assert log.stop(4).tolist() == [False, True]  # only the unfinished run is stopped now
    assert log.finished.all() and log.progress(4) == 6
    log.record(_step([True, True], [1, 5]))  # past the budget: recorded for nobody
    assert log.count.tolist() == [3, 0] and log.lengths.tolist() == [[1, 1, 1], [0, 0, 0]]
    # The flag travels with the log's state; a state of an older checkpoint has none.
    state = log.state_dict()
    again = EpisodeLog(2, 3, (), step_budget=4)
    again.load_state_dict(state)
    assert again.stopped.tolist() == [False, True]
    older = EpisodeLog(2, 3, (), step_budget=4)
    older.load_state_dict({k: v for k, v in state.items() if k != "stopped"})
    assert older.stopped.tolist() == [False, False] and older.finished.tolist() == [True, False]


@pytest.mark.slow  # trainings of several cells, 10-30 s
def test_a_step_budget_ends_training_at_that_step_with_the_episodes_an_unbudgeted_one_plays():
    budgeted = train(
        load_config("box_pushing", [*SMALL, "train.episodes=1000", "train.env_steps=150"])
    )
    log = budgeted.episodes
    assert budgeted.env_steps == 150 and log.stopped.all()
    assert (log.count < 1000).all() and (log.count > 0).all()
    played = [int(log.lengths[r, : log.count[r]].sum()) for r in range(3)]
    assert all(150 - 60 < n <= 150 for n in played)  # the open episode (≤ 60 steps) is dropped
    # The same seeds without a step budget, for one episode more than any budgeted run played:
    # the budgeted runs' episodes are its first ones.
    more = int(log.count.max()) + 1
    longer = train(load_config("box_pushing", [*SMALL, f"train.episodes={more}"]))
    assert longer.env_steps > 150
    for r in range(3):
        n = int(log.count[r])
        assert torch.equal(log.returns[r, :n], longer.episodes.returns[r, :n])
        assert torch.equal(log.lengths[r, :n], longer.episodes.lengths[r, :n])
    # A step budget the episodes end before changes nothing.
    few = [*SMALL, "train.episodes=4"]
    plain, roomy = (
        train(load_config("box_pushing", [*few, f"train.env_steps={s}"])) for s in (0, 10**6)
    )
    assert plain.env_steps == roomy.env_steps and not roomy.episodes.stopped.any()
    assert torch.equal(plain.episodes.returns, roomy.episodes.returns)
    for p, q in zip(plain.networks.parameters(), roomy.networks.parameters(), strict=True):
        assert torch.equal(p, q)


def test_a_step_budgets_final_networks_are_those_of_its_last_step():
    def nets(steps):
        cfg = load_config(
            "box_pushing", [*SMALL, "train.episodes=1000", f"train.env_steps={steps}"]
        )
        return [p.detach().clone() for p in train(cfg).networks.parameters()]

    # Updates begin once a mini-batch is stored (8 steps): each step past that moves them.
    a, b, again = nets(40), nets(41), nets(40)
    assert all(torch.equal(p, q) for p, q in zip(a, again, strict=True))
    assert any(not torch.equal(p, q) for p, q in zip(a, b, strict=True))


def test_cells_packed_under_a_step_budget_each_give_what_they_give_alone(tmp_path):
    argv = [
        "train",
        *SMALL,
        "train.runs=2",
        "train.episodes=1000",
        "train.env_steps=120",
        f"train.out_dir={tmp_path}",
        "--no-progress",
    ]
    for alone in assert_packed_as_alone(argv, "env.push_threshold", (0, 2), tmp_path):
        summary = json.loads((alone / "summary.json").read_text())
        assert summary["env_steps"] == 120 and summary["env_steps_per_run"] == 120
        counts = np.load(alone / "episodes.npz")["count"]
        assert summary["episodes_done"] == counts.tolist() and (counts < 1000).all()


def test_a_step_budgeted_training_stopped_after_a_checkpoint_resumes_to_the_same_end(tmp_path):
    overrides = [
        *SMALL,
        "train.episodes=1000",
        "train.env_steps=150",
        "train.checkpoint_every=40",
        "train.eval_every=1",
    ]
    cfg = load_config("box_pushing", overrides)
    whole = train(cfg)

    class Stop(Exception):
        pass

    def stop_late(ctx):  # after the checkpoint at step 80
        if ctx.env_steps > 90:
            raise Stop
        return {}

    checkpoint = tmp_path / "checkpoint.pt"
    with pytest.raises(Stop):
        train(cfg, checkpoint=checkpoint, hooks=[stop_late])
    assert torch.load(checkpoint, weights_only=True)["env_steps"] == 80
    resumed = train(cfg, checkpoint=checkpoint, resume=True)
    assert resumed.env_steps == whole.env_steps == 150
    for name, value in whole.episodes.state_dict().items():
        if isinstance(value, dict):
            assert all(
                torch.equal(v, resumed.episodes.state_dict()[name][k]) for k, v in value.items()
            )
        else:
            assert torch.equal(value, resumed.episodes.state_dict()[name]), name
    for p, q in zip(whole.networks.parameters(), resumed.networks.parameters(), strict=True):
        assert torch.equal(p, q)
    assert resumed.evaluations == whole.evaluations


def test_a_negative_step_budget_is_refused_naming_the_field():
    with pytest.raises(ConfigError, match=r"train\.env_steps.*-5"):
        load_config("box_pushing", ["train.env_steps=-5"])


def test_learning_curves_of_ragged_runs_end_where_the_shortest_run_ends():
    series = np.arange(24, dtype=np.float64).reshape(2, 12)
    series[0, 10:] = np.nan  # run 0 stopped after 10 episodes
    x, mean, sem = curve_with_sem(series)
    x10, mean10, sem10 = curve_with_sem(series[:, :10])
    assert np.array_equal(x, x10) and np.array_equal(mean, mean10) and np.array_equal(sem, sem10)
    assert not np.isnan(mean).any()
    # The final return: each run's own last tenth (one episode of 10; one of 12).
    assert final_mean(series) == pytest.approx((9.0 + 23.0) / 2)


def test_a_curve_over_env_steps_counts_each_episode_where_it_ended():
    # Run 0 plays four 5-step episodes; run 1 two 10-step ones and one it did not play.
    series = np.array([[1.0, 2.0, 3.0, 4.0], [10.0, 20.0, np.nan, np.nan]])
    lengths = np.array([[5, 5, 5, 5], [10, 10, 0, 0]])
    x, mean, sem = curve_over_steps(series, lengths, budget=20, bins=2)
    assert x.tolist() == [5.0, 15.0]
    assert mean.tolist() == [(1.5 + 10.0) / 2, (3.5 + 20.0) / 2]
    assert sem[0] == pytest.approx(np.std([1.5, 10.0], ddof=1) / np.sqrt(2))
    # A span where no run ended an episode has no point.
    x, mean, sem = curve_over_steps(series, lengths, budget=40, bins=4)
    assert np.isnan(mean[2:]).all() and not np.isnan(mean[:2]).any()


def test_status_counts_a_step_budgeted_cell_by_its_steps_when_they_are_further_on():
    row = {"cell": "n_agents=2", "state": "resumable", "episodes": 10, "budget": 1000}
    row |= {"env_steps": 3000, "step_budget": 4000, "score": None, "seconds": 5.0, "cost": 8}
    assert done_share(row) == 0.75
    assert done_share({**row, "step_budget": 0}) == 0.01
    done = {**row, "cell": "n_agents=3", "state": "done", "env_steps": 4000, "score": 50.0}
    text = format_status([row, done], {"n_agents=2": "%", "n_agents=3": "%"})
    assert "env steps" in text and "3,000/4,000" in text and "4,000/4,000" in text
    assert "about 1 s of training left" in text  # 5 s for a cost of 8, a quarter of 8 left


@pytest.mark.slow  # trainings of several cells, 10-30 s
def test_a_step_budgeted_study_reports_its_ragged_runs_and_its_curves_over_env_steps(
    tmp_path, capsys
):
    study = {
        "name": "steps",
        "base": "box_pushing",
        "grid": {"n_agents": [1, 3]},
        "overrides": {
            **EASY_STUDY_LAYOUT,
            "train.eps_steps": 100,
            "train.runs": 2,
            "train.episodes": 1000,
            "train.env_steps": 200,
        },
        "eval": {"noise": [0.1], "team_sizes": [], "sets": 2, "episodes": 2},
    }
    path = tmp_path / "steps.yaml"
    path.write_text(yaml.safe_dump(study))
    assert main(["study", str(path), "--out", str(tmp_path), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["study", str(path), "--out", str(tmp_path), "--status"]) == 0
    status = capsys.readouterr().out
    assert "env steps" in status and status.count("200/200") == 2
    assert "nothing left to train" in status
    out = tmp_path / "steps-quick"
    assert main(["report", str(out)]) == 0
    report = (out / "report" / "report.md").read_text()
    assert (
        "learning_curves_steps.png" in report
        and (out / "report" / "learning_curves_steps.png").is_file()
    )
    # Each cell's final return is the mean of its runs' own last episodes: a number.
    cells = json.loads((out / "report" / "cells.json").read_text())
    assert all(np.isfinite(c["final_return"]) for c in cells)
    counts = [
        np.load(out / "cells" / c / "episodes.npz")["count"] for c in ("n_agents=1", "n_agents=3")
    ]
    assert all((n < 1000).all() for n in counts)
