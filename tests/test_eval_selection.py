"""The evaluation options of the authors' implementation: ``max_steps`` and ``select="best"``.

Known answers come from a run directory whose networks are set by hand on the easy layout
(no obstacle; the box's front 87.5 px from the goal line): every network of runs 0 and 2
always pushes the box's back (+x, 5 px a push), every network of runs 1 and 3 always pushes
its front (−x, into the left wall). A team of two pushers reaches the line at step 9, a lone
pusher at step 18; the trained episode limit is 12 env steps, so a lone pusher needs a longer
test than training allowed.
"""

import dataclasses
import json
import math

import pytest
import torch
import yaml
from helpers import EASY_LAYOUT, EASY_STUDY_LAYOUT

from sosrl.cli import main
from sosrl.config import ConfigError, from_dict, load_yaml, to_dict
from sosrl.envs import Outcome
from sosrl.envs.registry import make_env
from sosrl.experiment import episode_env, load_config
from sosrl.files import write_json
from sosrl.modules import BatchedDuelingQNet, save_networks
from sosrl.rollouts import draw_teams, play
from sosrl.rollouts.protocol import greedy_test_of, transfer_env
from sosrl.rollouts.transfer import TransferResult, best_runs, network_sets, transfer_test
from sosrl.rundir import EvalConfig, evaluate_run
from sosrl.rundir.read import read_run
from sosrl.studies.config import StudyConfig, load_study
from sosrl.studies.layout import STUDY_RECORD
from sosrl.studies.runner import planned

PUSH_BACK, PUSH_FRONT = 5, 2
"""Region 6 pushes +x (towards the goal line), region 3 pushes −x (SPEC §2 push table)."""
ACTIONS = (PUSH_BACK, PUSH_FRONT, PUSH_BACK, PUSH_FRONT)
"""The one action of every network of each run."""
GAP = 330 - (130 + 225 / 2)
"""From the box's front to the goal line, px."""
STEPS_OF_TWO, STEPS_OF_ONE = math.ceil(GAP / 10), math.ceil(GAP / 5)
TRAINED_LIMIT = 12


def constant_networks(actions, n_agents: int, hidden=(16,)) -> BatchedDuelingQNet:
    """Networks whose greedy action is ``actions[r]`` for every network of run r, whatever
    they see: zero weights, and one advantage bias of 1."""
    net = BatchedDuelingQNet(len(actions), n_agents, 9, hidden, 6)
    with torch.no_grad():
        for w, b in zip(net.weights, net.biases, strict=True):
            w.zero_()
            b.zero_()
        for r, action in enumerate(actions):
            net.biases[-1][r * n_agents : (r + 1) * n_agents, 0, 1 + action] = 1.0
    return net


@pytest.fixture(scope="module")
def hand_set_run(tmp_path_factory):
    """A finished 4-run training of the easy layout (limit 12), its networks replaced by
    :data:`ACTIONS`' and its greedy test replayed with them, so that its files agree."""
    torch.set_num_threads(1)
    out = tmp_path_factory.mktemp("runs")
    overrides = [o for o in EASY_LAYOUT if not o.startswith("env.max_steps")]
    argv = ["train", *overrides, f"env.max_steps={TRAINED_LIMIT}", "train.runs=4"]
    argv += ["train.episodes=1", f"train.out_dir={out}", "train.name=r", "--no-progress"]
    assert main(argv) == 0
    run = out / "r"
    meta = torch.load(run / "networks.pt", weights_only=True)["meta"]
    cfg, _, summary = read_run(run)
    net = constant_networks(ACTIONS, cfg.n_agents, cfg.train.hidden)
    save_networks(net, run / "networks.pt", meta)
    g = greedy_test_of(cfg, net, seed=cfg.seed)
    per_run = 100.0 * g.success.float()
    summary["greedy"] = {
        "score": float(per_run.mean()),
        "score_per_run": per_run.tolist(),
        "success_percent": float(per_run.mean()),
        "outcome": g.outcome.tolist(),
        "return": g.returns.tolist(),
        "length": g.length.tolist(),
    }
    write_json(run / "summary.json", summary)
    assert g.success.tolist() == [True, False, True, False]  # runs 0 and 2 pass the greedy test
    return run


def transfer_rows(rows):
    return {(r["noise"], r["tested"]): r for r in rows if r["test"] == "transfer"}


# ------------------------------------------------------------------------------------------
# The ranking alone
# ------------------------------------------------------------------------------------------


def test_best_runs_rank_by_the_first_level_then_the_later_ones_then_the_index():
    scores = [
        [50.0, 80.0, 80.0, 10.0, 80.0, 80.0],  # p = 0.1
        [0.0, 20.0, 30.0, 90.0, 30.0, 30.0],  # p = 0.3: breaks the tie of 1, 2, 4, 5
        [5.0, 5.0, 1.0, 5.0, 2.0, 2.0],  # p = 0.5: breaks the tie of 2, 4, 5; 4 = 5 by index
    ]
    ranked = [4, 5, 2, 1, 0, 3]
    for k in range(1, 7):
        assert best_runs(scores, k) == sorted(ranked[:k]), k
    assert best_runs(scores, 50) == [0, 1, 2, 3, 4, 5]  # k > R keeps every run
    assert best_runs(torch.tensor([[7.0, 7.0, 7.0]]), 2) == [0, 1]  # a full tie: lower indices
    assert best_runs([[0.0, 100.0, 0.0, 100.0]], 2) == [1, 3]  # one level
    # self-assembly's R_goal scores rank alike (any reals)
    assert best_runs([[12.5, 3.25, 99.0], [0.0, 0.0, 0.0]], 1) == [2]


@pytest.mark.parametrize(
    "scores, k, message",
    [
        ([1.0, 2.0], 1, "levels"),
        ([[1.0, 2.0]], 0, "k must be"),
        ([[1.0, float("nan")]], 1, "NaN"),
    ],
)
def test_best_runs_refuse_what_does_not_rank(scores, k, message):
    with pytest.raises(ValueError, match=message):
        best_runs(scores, k)


def test_a_subset_keeps_each_sets_own_score():
    result = TransferResult("box_pushing", 2, 3, 0.1, 10, [0, 1, 2, 3], [10.0, 40.0, 20.0, 30.0])
    kept = result.subset([1, 3])
    assert kept.runs == [1, 3] and kept.set_scores == [40.0, 30.0] and kept.mean == 35.0
    assert result.runs == [0, 1, 2, 3]  # the whole result is left alone
    row = kept.row()
    assert row["runs"] == "1 3" and row["sets"] == 2 and row["score_sem"] == pytest.approx(5.0)
    with pytest.raises(ValueError, match="not tested"):
        result.subset([4])


# ------------------------------------------------------------------------------------------
# The options
# ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "changes, field",
    [
        ({"max_steps": -1}, "eval.max_steps"),
        ({"select": "all"}, "eval.select"),
        ({"select": "Best"}, "eval.select"),
    ],
)
def test_the_new_fields_are_checked_by_name(changes, field):
    with pytest.raises(ConfigError) as err:
        dataclasses.replace(EvalConfig(), **changes).validate("eval")
    assert str(err.value).startswith(f"{field}: ") and "\n" not in str(err.value)
    with pytest.raises(ConfigError, match=f"^{field}: "):
        from_dict(EvalConfig, changes, prefix="eval")
    spec = from_dict(EvalConfig, {"select": "best", "max_steps": 201}, prefix="eval")
    assert (spec.select, spec.max_steps) == ("best", 201)
    assert (EvalConfig().select, EvalConfig().max_steps) == ("successful", 0)


def test_the_cap_is_in_env_steps_of_the_test_whatever_the_step_unit():
    cfg = load_config("box_pushing", ["train.step_unit=agent", "n_agents=4", "env.max_steps=100"])
    assert transfer_env(cfg, 4) == episode_env(cfg, 4)  # 0: the trained limit, converted
    assert episode_env(cfg, 4).max_steps == 25 and episode_env(cfg, 3).max_steps == 34
    for n_test in (1, 3, 4, 8):
        env = transfer_env(cfg, n_test, 201)  # not converted: 201 env steps for every team
        assert env == dataclasses.replace(episode_env(cfg, n_test), max_steps=201)
    plain = load_config("box_pushing", ["env.max_steps=100"])
    assert transfer_env(plain, 2) is plain.env and transfer_env(plain, 2, 7).max_steps == 7


def test_max_steps_caps_every_test_episode(hand_set_run):
    """The env the test plays truncates at the cap: a team still going ends there, at
    exactly ``max_steps`` steps, with a time-limit outcome."""
    cfg, networks, _ = read_run(hand_set_run)
    gen = torch.Generator().manual_seed(0)
    for n_test, cap in ((2, STEPS_OF_TWO - 1), (1, STEPS_OF_ONE - 1), (1, 15)):
        env_cfg = transfer_env(cfg, n_test, cap)
        teams = draw_teams(cfg.n_agents, n_test, 3, gen)  # run 0: pushers, none in time
        env = make_env(cfg.task, 3, n_test, env_cfg, seed=0)
        result = play(env, networks.select(teams), 1000)  # play itself would go on
        assert result.length.tolist() == [cap] * 3
        assert result.outcome.tolist() == [int(Outcome.TIME_LIMIT)] * 3
    # The untrained networks of a fresh run: those that time out end at the cap exactly.
    fresh = BatchedDuelingQNet(8, 1, 9, (16,), 6)
    env_cfg = transfer_env(cfg, 1, 5)
    result = play(make_env(cfg.task, 8, 1, env_cfg, seed=1), fresh, 1000)
    timed_out = result.outcome == Outcome.TIME_LIMIT
    assert (result.length <= 5).all() and (result.length[timed_out] == 5).all()


def test_max_steps_decides_whether_a_team_arrives(hand_set_run):
    """Pushers reach the goal line in 9 steps as two, 18 alone: a cap below that fails them, a
    cap at it, even beyond the trained limit of 12, lets them succeed."""

    def score(n_test: int, cap: int) -> float:
        spec = EvalConfig(noise=(0.0,), team_sizes=(n_test,), episodes=3, max_steps=cap)
        rows = evaluate_run(hand_set_run, spec)
        assert rows[1]["runs"] == "0 2"  # the runs that passed their greedy test
        assert rows[1]["score_sem"] == 0.0
        return rows[1]["score_mean"]

    assert score(2, 0) == 100.0  # the trained limit, 12 steps, is enough for two
    assert score(2, STEPS_OF_TWO - 1) == 0.0 and score(2, STEPS_OF_TWO) == 100.0
    assert score(1, 0) == 0.0  # but not for one
    assert score(1, STEPS_OF_ONE - 1) == 0.0 and score(1, STEPS_OF_ONE) == 100.0


def test_best_tests_every_run_and_keeps_the_top_ones_per_test_size(hand_set_run):
    noise, sizes, episodes, cap = (0.0, 0.4), (1, 3), 4, STEPS_OF_ONE
    base = EvalConfig(noise, sizes, episodes=episodes, max_steps=cap, select="best")
    cfg, networks, _ = read_run(hand_set_run)
    full = {  # every run's score in every setting, as "best" tests them
        (p, n): transfer_test(
            cfg.task, transfer_env(cfg, n, cap), networks, [0, 1, 2, 3], n, episodes, p, cap
        ).set_scores
        for p in noise
        for n in sizes
    }
    for n in sizes:  # greedy, pushers always arrive and the others never do
        assert full[0.0, n] == [100.0, 0.0, 100.0, 0.0]
    for k in (1, 2, 10):
        seen = []
        rows = evaluate_run(hand_set_run, dataclasses.replace(base, sets=k), progress=seen.append)
        settings = [(r["noise"], r["tested"]) for r in rows[1:]]
        assert settings == [(p, n) for p in noise for n in sizes]  # noise levels outer
        assert sorted(seen, key=lambda r: (r["noise"], r["tested"])) == rows[1:]
        for n in sizes:
            kept = best_runs([full[p, n] for p in noise], k)
            assert len(kept) == min(k, 4)  # k > R: every run
            if k == 2:
                assert kept == [0, 2]  # the two pushers, ranked first at p = 0
            for p in noise:
                row = transfer_rows(rows)[p, n]
                assert row["runs"] == " ".join(map(str, kept)) and row["sets"] == len(kept)
                scores = torch.tensor([full[p, n][r] for r in kept])
                assert row["score_mean"] == float(scores.mean())
    # With no run that passed its greedy test, "successful" has no set; "best" tests them all.
    failing = dataclasses.replace(base, noise=(0.0,), team_sizes=(2,), max_steps=1, sets=4)
    rows = evaluate_run(hand_set_run, failing)
    assert rows[1]["runs"] == "0 1 2 3" and rows[1]["score_mean"] == 0.0


def test_the_defaults_play_the_tests_of_before(hand_set_run):
    """A default ``EvalConfig`` and one with ``select="successful", max_steps=0`` spelled out
    give the rows of the protocol as it was: the sets drawn once among the successful runs,
    each team's trained episode limit."""
    spec = EvalConfig(noise=(0.3, 0.6), team_sizes=(1, 3), sets=1, episodes=4)
    explicit = dataclasses.replace(spec, select="successful", max_steps=0)
    rows = evaluate_run(hand_set_run, spec, seed=4)
    same = json.dumps  # exact floats, and a NaN SEM (one set) equal to itself
    assert same(evaluate_run(hand_set_run, explicit, seed=4)) == same(rows)
    cfg, networks, summary = read_run(hand_set_run)
    success = torch.tensor(summary["greedy"]["outcome"]) == int(Outcome.SUCCESS)
    runs = network_sets(cfg.task, success, 1, torch.Generator().manual_seed(4))
    before = []
    for p in spec.noise:
        for n in spec.team_sizes:
            env_cfg = episode_env(cfg, n)
            result = transfer_test(
                cfg.task, env_cfg, networks, runs, n, 4, p, env_cfg.max_steps, seed=4
            )
            before.append({"test": "transfer", **result.row()})
    assert same(rows[1:]) == same(before) and len(runs) == 1 and runs[0] in (0, 2)


# ------------------------------------------------------------------------------------------
# sosrl eval and studies
# ------------------------------------------------------------------------------------------


def test_sosrl_eval_takes_the_options(hand_set_run, tmp_path, capsys):
    out = tmp_path / "tables"
    argv = ["eval", str(hand_set_run), "--noise", "0,0.2", "--team-sizes", "1-2", "--out"]
    argv += [str(out), "--episodes", "2", "--sets", "2", "--no-progress"]
    assert main([*argv, "--select", "best", "--max-steps", str(STEPS_OF_ONE)]) == 0
    text = capsys.readouterr().out
    assert "the best 2 of 4 runs per test team size" in text and "favours high scores" in text
    rows = json.loads((out / "results.json").read_text())
    assert [r["runs"] for r in rows[1:]] == ["0 2"] * 4
    assert transfer_rows(rows)[0.0, 1]["score_mean"] == 100.0  # 18 steps allowed
    assert main([*argv, "--force"]) == 0
    rows = json.loads((out / "results.json").read_text())
    assert transfer_rows(rows)[0.0, 1]["score_mean"] == 0.0  # the trained 12 steps
    assert "the best" not in capsys.readouterr().out
    for bad, option in (("--max-steps=-1", "--max-steps"), ("--select=top", "--select")):
        assert main([*argv, "--force", bad]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"error: {option}: " in err


def test_a_study_passes_its_eval_section_through(tmp_path):
    eval_section = {"noise": [0.1], "team_sizes": [2], "sets": 2, "episodes": 2}
    study = {
        "name": "best",
        "base": "box_pushing",
        "grid": {"n_agents": [2]},
        "overrides": {
            **EASY_STUDY_LAYOUT,
            "train.eps_steps": 200,
            "train.runs": 3,
            "train.episodes": 2,
        },
        "eval": {**eval_section, "select": "best", "max_steps": 20},
    }
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(study))
    assert load_study(str(path)).at("quick")[2] == EvalConfig(
        (0.1,), (2,), 2, 2, max_steps=20, select="best"
    )
    out = tmp_path / "out"
    assert main(["study", str(path), "--out", str(out), "--no-progress"]) == 0
    study_dir = out / "best-quick"
    record = load_yaml(study_dir / STUDY_RECORD)
    assert record["study"]["eval"]["select"] == "best"
    assert record["study"]["eval"]["max_steps"] == 20
    cell = study_dir / "cells" / "n_agents=2"
    rows = json.loads((cell / "eval" / "results.json").read_text())
    spec = EvalConfig((0.1,), (2,), 2, 2, max_steps=20, select="best")
    assert rows == json.loads(json.dumps(evaluate_run(cell, spec)))
    assert rows[1]["sets"] == 2 and len(rows[1]["runs"].split()) == 2


def test_a_study_record_from_before_the_new_fields_still_resumes(tmp_path):
    """A ``study.yaml`` written before ``eval.max_steps`` and ``eval.select`` existed records
    the study with them at their defaults: the same study goes on in that directory."""
    data = {
        "name": "old",
        "grid": {"n_agents": [2, 3]},
        "overrides": {"train.runs": 2},
        "eval": {"noise": [0.1], "sets": 2, "episodes": 2},
        "scales": {"quick": {"eval": {"noise": [0.2]}}},
    }
    study = from_dict(StudyConfig, data)
    out = tmp_path / "out"
    study_dir, _ = planned(study, "quick", [], out)
    study_dir.mkdir(parents=True)
    old = to_dict(study)
    for spec in (old["eval"], old["scales"]["quick"]["eval"]):
        del spec["max_steps"], spec["select"]
    record = {"study": old, "scale": "quick", "overrides": []}
    (study_dir / STUDY_RECORD).write_text(yaml.safe_dump(record))
    planned(study, "quick", [], out)  # accepted
    for changed in ({"select": "best"}, {"max_steps": 201}):
        other = dataclasses.replace(study, eval=dataclasses.replace(study.eval, **changed))
        with pytest.raises(ConfigError, match="holds a different study"):
            planned(other, "quick", [], out)
