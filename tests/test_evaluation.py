"""Evaluation (SPEC §4): deployment rule, noise, scores, determinism, sosrl eval."""

import dataclasses
import json

import numpy as np
import pytest
import torch
from helpers import EASY_LAYOUT

from sosrl.cli import main
from sosrl.envs import BoxPushingEnv, Outcome
from sosrl.experiment import load_config
from sosrl.modules import BatchedDuelingQNet
from sosrl.rollouts import draw_teams, play
from sosrl.rollouts.episode import EpisodeResult, noisy_actions
from sosrl.rollouts.transfer import TransferResult, network_sets, transfer_test
from sosrl.rundir import greedy_row


def gen(seed=0):
    return torch.Generator().manual_seed(seed)


def test_larger_test_teams_use_every_trained_network():
    teams = draw_teams(3, 7, 500, gen())
    assert teams.shape == (500, 7) and teams.min() >= 0 and teams.max() < 3
    for team in teams:
        assert set(team.tolist()) == {0, 1, 2}
    # The extra copies are drawn at random: their counts vary.
    counts = torch.stack([(teams == k).sum(1) for k in range(3)], 1)
    assert len({tuple(c) for c in counts.tolist()}) > 3


def test_smaller_test_teams_have_no_duplicates():
    teams = draw_teams(8, 3, 500, gen())
    for team in teams:
        assert len(set(team.tolist())) == 3
    assert set(teams.flatten().tolist()) == set(range(8))  # every network gets picked sometimes


def test_the_draw_changes_between_episodes_and_is_seeded():
    a, b = draw_teams(5, 5, 200, gen(1)), draw_teams(5, 5, 200, gen(1))
    assert torch.equal(a, b)
    assert len({tuple(t) for t in a.tolist()}) > 50  # shuffled anew for each world (episode)


def test_noise_level_is_measured_empirically():
    greedy = torch.zeros(200_000, dtype=torch.long)
    for p in (0.0, 0.1, 0.5):
        out = noisy_actions(greedy, p, 6, gen())
        changed = (out != greedy).double().mean().item()
        assert changed == pytest.approx(p * 5 / 6, abs=0.005)  # a random action may be greedy
    out = noisy_actions(greedy, 1.0, 6, gen())
    assert torch.bincount(out, minlength=6).min() > 30_000  # uniform over the six pushes


def test_scores_on_hand_made_outcomes():
    from sosrl.envs.registry import get_task

    result = EpisodeResult(
        outcome=torch.tensor(
            [Outcome.SUCCESS, Outcome.COLLISION, Outcome.SUCCESS, Outcome.TIME_LIMIT]
        ),
        returns=torch.zeros(4),
        goal_reward=torch.zeros(4),
        length=torch.ones(4, dtype=torch.long),
        poses=torch.zeros(4, 2, 3),
    )
    assert get_task("box_pushing").score(result).tolist() == [100.0, 0.0, 100.0, 0.0]
    t = TransferResult("box_pushing", 4, 6, 0.1, 100, [0, 3, 5], [50.0, 70.0, 90.0])
    assert t.mean == pytest.approx(70.0) and t.sem == pytest.approx(20.0 / 3**0.5)
    row = t.row()
    assert row["sets"] == 3 and row["runs"] == "0 3 5" and row["score_mean"] == pytest.approx(70)
    cfg = load_config("box_pushing", ["n_agents=3", "train.runs=4"])
    g = greedy_row(cfg, {"greedy": {"outcome": [1, 2, 1, 1]}})
    assert g["score_mean"] == pytest.approx(75.0) and g["sets"] == 4
    assert g["score_sem"] == pytest.approx(50.0 / 2)


def test_network_sets_come_from_successful_runs():
    success = torch.tensor([True, False, True, True, False])
    assert network_sets("box_pushing", success, 50, gen()) == [0, 2, 3]
    picked = network_sets("box_pushing", success, 2, gen())
    assert len(picked) == 2 and set(picked) <= {0, 2, 3}


def test_greedy_and_noisy_play_are_deterministic():
    net = BatchedDuelingQNet(6, 3, 9, (16,), seeds=range(6))
    runs = []
    for _ in range(2):
        env = BoxPushingEnv(6, 3, seed=0)
        greedy = play(env, net, 100)
        noisy = play(BoxPushingEnv(6, 3, seed=0), net, 100, noise=0.2, generator=gen(4))
        runs.append((greedy, noisy))
    (g1, n1), (g2, n2) = runs
    assert torch.equal(g1.poses, g2.poses) and torch.equal(g1.outcome, g2.outcome)
    assert torch.equal(n1.poses, n2.poses)
    assert not torch.equal(g1.poses, n1.poses)
    with pytest.raises(ValueError, match="generator"):
        play(BoxPushingEnv(6, 3), net, 10, noise=0.1)


def test_transfer_batches_respect_the_memory_cap(monkeypatch):
    import sosrl.rollouts.transfer as transfer

    net = BatchedDuelingQNet(4, 3, 9, (16,), seeds=range(4))
    per_network = 9 * 16 + 16 + 16 * 7 + 7
    assert transfer.sets_per_batch_for(net, 5, 10) == max(
        1, transfer.MAX_DEPLOYED_PARAMETERS // (5 * per_network * 10)
    )
    monkeypatch.setattr(transfer, "MAX_DEPLOYED_PARAMETERS", 5 * per_network * 10 * 2)
    assert transfer.sets_per_batch_for(net, 5, 10) == 2
    result = transfer.transfer_test(
        "box_pushing", load_config("box_pushing").env, net, [0, 1, 2], 5, 10, 0.1, 30
    )
    assert len(result.set_scores) == 3  # played in two batches


def test_hooks_test_copies_and_leave_the_training_networks_alone():
    from sosrl.rollouts.protocol import cpu_copy

    net = BatchedDuelingQNet(2, 2, 9, (16,), dtype=torch.float64)
    copy = cpu_copy(net)
    assert copy is not net and copy.weights[0].data_ptr() != net.weights[0].data_ptr()
    assert net.weights[0].dtype == torch.float64 and torch.equal(copy.weights[0], net.weights[0])


def test_the_sem_is_undefined_for_a_single_value():
    from sosrl.statistics import standard_error

    assert standard_error(torch.tensor([0.0, 2.0])) == pytest.approx(1.0)  # std √2, over √2
    assert standard_error([1.0, 2.0, 3.0, 4.0]) == pytest.approx((5 / 3) ** 0.5 / 2)
    assert np.isnan(standard_error([75.0])) and np.isnan(standard_error([]))
    one_set = TransferResult("box_pushing", 2, 4, 0.1, 5, [0], [80.0])
    assert one_set.mean == 80.0 and np.isnan(one_set.sem)  # not "80 ± 0"


def test_transfer_is_batched_and_seeded():
    net = BatchedDuelingQNet(3, 2, 9, (16,), seeds=range(3))
    cfg = load_config("box_pushing").env
    a = transfer_test("box_pushing", cfg, net, [0, 2], 4, 5, 0.1, 50, seed=3)
    b = transfer_test("box_pushing", cfg, net, [0, 2], 4, 5, 0.1, 50, seed=3)
    assert a.set_scores == b.set_scores and len(a.set_scores) == 2
    assert (a.trained, a.tested, a.episodes) == (2, 4, 5)


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    argv = [
        "train",
        *EASY_LAYOUT,
        "train.runs=4",
        "train.episodes=60",
        f"train.out_dir={out}",
        "train.name=r",
        "--no-progress",
    ]
    assert main(argv) == 0
    return out / "r"


def test_sosrl_eval_writes_tables(trained_run, tmp_path, capsys):
    import shutil

    trained_run = shutil.copytree(trained_run, tmp_path / "r")  # the shared run stays as it was
    argv = ["eval", str(trained_run), "--team-sizes", "1-3", "--noise", "0,0.2", "--episodes", "10"]
    assert main(argv) == 0
    rows = json.loads((trained_run / "eval" / "results.json").read_text())
    assert rows[0]["test"] == "greedy"
    transfer = [(r["tested"], r["noise"]) for r in rows[1:]]
    assert rows[0]["score_mean"] > 0  # the easy layout is learned: there are sets to transfer
    assert transfer == [(1, 0.0), (2, 0.0), (3, 0.0), (1, 0.2), (2, 0.2), (3, 0.2)]
    for r in rows[1:]:
        assert 0 <= r["score_mean"] <= 100 and r["episodes"] == 10 and r["sets"] >= 1
    header = (trained_run / "eval" / "results.csv").read_text().splitlines()[0]
    assert "score_mean" in header and "score_sem" in header and "sets" in header
    assert "greedy test" in capsys.readouterr().out
    # Results are never overwritten; bad arguments are named.
    assert main(["eval", str(trained_run)]) == 2
    assert main(["eval", str(trained_run), "--noise", "2", "--out", "x"]) == 2
    assert main(["eval", str(trained_run), "--team-sizes", "a-b", "--out", "x"]) == 2
    assert main(["eval", str(trained_run.parent / "missing")]) == 2
    capsys.readouterr()
    assert main(["eval", str(trained_run), "--team-sizes", "5-3", "--out", "x"]) == 2
    assert "--team-sizes: the range 5-3 is empty" in capsys.readouterr().err
    assert main(["eval", str(trained_run), "--device", "gpu", "--out", "x"]) == 2
    assert "--device: must be cpu, cuda or cuda:<index>" in capsys.readouterr().err
    assert not (trained_run / "x").exists()


@pytest.mark.parametrize("select", ["successful", "best"])
def test_an_interrupted_evaluation_goes_on_from_its_known_rows_to_the_same_rows(
    trained_run, monkeypatch, select
):
    from sosrl.rundir import evaluate

    spec = evaluate.EvalConfig(
        noise=(0.0, 0.3), team_sizes=(1, 2, 3), sets=2, episodes=4, max_steps=40
    )
    spec = dataclasses.replace(spec, select=select)
    whole = evaluate.evaluate_run(trained_run, spec, seed=5)
    recorded = []

    def stop_after_two(row):
        recorded.append(row)
        if len(recorded) == 2:
            raise KeyboardInterrupt  # killed mid-way

    with pytest.raises(KeyboardInterrupt):
        evaluate.evaluate_run(trained_run, spec, seed=5, progress=stop_after_two)
    played, real = [], evaluate.transfer_tests

    def counted(cfg, networks, runs, sizes, noise, *args):
        played.extend((p, n) for p in noise for n in sizes)
        return real(cfg, networks, runs, sizes, noise, *args)

    monkeypatch.setattr(evaluate, "transfer_tests", counted)
    again = evaluate.evaluate_run(trained_run, spec, seed=5, known=json.loads(json.dumps(recorded)))
    assert again == whole
    if select == "successful":  # the two settings recorded are not played again
        assert played == [(0.0, 3), (0.3, 1), (0.3, 2), (0.3, 3)]
    else:  # a size's rows come together: #Ts = 1 (both levels) is known, 2 and 3 are played
        assert sorted(played) == [(0.0, 2), (0.0, 3), (0.3, 2), (0.3, 3)]


def test_sosrl_eval_refuses_a_run_directory_whose_files_disagree(trained_run, tmp_path, capsys):
    import shutil

    from sosrl.modules import save_networks

    run = tmp_path / "r"
    shutil.copytree(trained_run, run, ignore=shutil.ignore_patterns("eval"))
    cfg = load_config(str(run / "config.yaml"))
    foreign = BatchedDuelingQNet(cfg.train.runs, cfg.n_agents, 29, (64, 128))  # self-assembly's
    save_networks(foreign, run / "networks.pt", {"task": "self_assembly"})
    assert main(["eval", str(run)]) == 2
    assert "networks.pt: (runs, agents, inputs, hidden, actions, agent indices)" in (
        capsys.readouterr().err
    )
    wider = BatchedDuelingQNet(
        cfg.train.runs, cfg.n_agents, 10, cfg.train.hidden
    )  # 10 inputs, not 9
    save_networks(wider, run / "networks.pt", {"task": "box_pushing"})
    assert main(["eval", str(run)]) == 2
    assert "10, (16,), 6, 0) does not match config.yaml's (4, 2, 9, (16,), 6, 0)" in (
        capsys.readouterr().err
    )
    # networks reading agent indices (train.agent_ids) for a run trained without them
    indexed = BatchedDuelingQNet(cfg.train.runs, cfg.n_agents, 9, cfg.train.hidden, agent_ids=4)
    save_networks(indexed, run / "networks.pt", {"task": "box_pushing"})
    assert main(["eval", str(run)]) == 2
    assert "9, (16,), 6, 4) does not match config.yaml's (4, 2, 9, (16,), 6, 0)" in (
        capsys.readouterr().err
    )
    shutil.copy(trained_run / "networks.pt", run / "networks.pt")
    (run / "summary.json").write_text("{not json")
    assert main(["eval", str(run)]) == 2
    assert "summary.json: not a sosrl summary" in capsys.readouterr().err
    assert not (run / "eval").exists()


def test_sosrl_eval_draws_the_tasks_own_number_of_sets(trained_run, tmp_path, monkeypatch):
    import sosrl.cli.evaluate as evaluate

    sa = ["self_assembly_quick", "train.runs=2", "train.episodes=2", "env.max_steps=5"]
    argv = ["train", *sa, f"train.out_dir={tmp_path}", "train.name=sa", "--no-progress"]
    assert main(argv) == 0
    seen = []

    class Stop(Exception):
        pass

    def evaluate_run(run_dir, spec, *args, **kwargs):
        seen.append(spec.sets)
        raise Stop

    monkeypatch.setattr(evaluate, "evaluate_run", evaluate_run)
    for run, extra in (
        (tmp_path / "sa", []),
        (trained_run, []),
        (tmp_path / "sa", ["--sets", "7"]),
    ):
        with pytest.raises(Stop):
            main(["eval", str(run), "--out", str(tmp_path / "out"), *extra])
    assert seen == [100, 50, 7]  # SPEC §4: all 100 sets for self-assembly, 50 for box-pushing


def test_the_transfer_hook_reports_no_score_while_no_run_qualifies():
    from sosrl.trainers.hooks import HookContext, TransferHook

    # Untrained networks on the paper's layout: no run's greedy test succeeds.
    cfg = load_config("box_pushing", ["train.runs=3", "n_agents=2", "env.max_steps=30"])
    nets = BatchedDuelingQNet(3, 2, 9, (16,), 6)
    out = TransferHook([1, 3], episodes=2)(HookContext(cfg, nets, 0, 0, final=False))
    assert out == {"eval/transfer_p0.1/sets": 0.0}  # a count, not a measured score of 0 %


@pytest.mark.slow
def test_evaluation_hooks_watch_training_without_changing_it():
    from sosrl.trainers.loop import train

    base = [*EASY_LAYOUT, "train.runs=3", "train.episodes=45"]
    plain = train(load_config("box_pushing", base))
    calls = []

    def custom(ctx):
        calls.append((ctx.episodes, ctx.final, ctx.networks.n_runs))
        return {"custom/episodes": float(ctx.episodes)}

    cfg = load_config(
        "box_pushing",
        [*base, "train.eval_every=15", "train.eval_team_sizes=[1, 3]", "train.eval_episodes=4"],
    )
    watched = train(cfg, hooks=[custom])
    assert torch.equal(plain.episodes.returns, watched.episodes.returns)
    for p, q in zip(plain.networks.parameters(), watched.networks.parameters(), strict=True):
        assert torch.equal(p, q)
    # Every 15 episodes, and once at the end on the final networks (not twice at 45).
    assert [c[0] for c in calls] == [15, 30, 45] and [c[1] for c in calls] == [False, False, True]
    last = watched.evaluations[-1]
    assert set(last) >= {
        "env_steps",
        "eval/greedy_score",
        "eval/transfer_p0.1/sets",
        "eval/transfer_p0.1/ts01",
        "eval/transfer_p0.1/ts03",
        "custom/episodes",
    }
    assert last["eval/transfer_p0.1/sets"] >= 1
    # The last evaluation is of the final networks: its greedy score is the run's greedy test.
    assert last["eval/greedy_score"] == pytest.approx(100.0 * watched.greedy.success.float().mean())
