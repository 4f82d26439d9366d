"""IQL trainer: TD targets, schedules, target copies, independence of runs, learning."""

import json

import numpy as np
import pytest
import torch
from helpers import EASY_LAYOUT, needs_compiler
from tensordict import TensorDict

from sosrl.config import ConfigError
from sosrl.envs import BoxPushingEnv
from sosrl.experiment import TrainConfig, load_config
from sosrl.modules import exploration, load_networks, q_actor, q_net_for_env
from sosrl.streams import run_seeds
from sosrl.trainers.components import (
    make_loss,
    make_optimizer,
    make_target_updater,
    make_update,
)
from sosrl.trainers.loop import train
from sosrl.trainers.replay import transition_width

EASY = EASY_LAYOUT


def pieces(runs=3, agents=2, **train_kw):
    env = BoxPushingEnv(runs, agents, seed=0, dtype=torch.float64)
    net = q_net_for_env(env, (16,), seeds=run_seeds(0, runs))
    actor = q_actor(net, env.full_action_spec)
    return net, make_loss(actor, TrainConfig(runs=runs, **train_kw))


def sample(runs, agents, batch, *, terminated, truncated, seed=0):
    g = torch.Generator().manual_seed(seed)
    shape = (batch, runs, agents)
    done = terminated | truncated
    return TensorDict(
        {
            "agents": {
                "observation": torch.rand(*shape, 9, generator=g, dtype=torch.float64),
                "action": torch.randint(6, shape, generator=g),
            },
            "next": {
                "agents": {
                    "observation": torch.rand(*shape, 9, generator=g, dtype=torch.float64),
                    "reward": torch.randn(*shape, 1, generator=g, dtype=torch.float64),
                    "done": done.expand(*shape, 1).clone(),
                    "terminated": terminated.expand(*shape, 1).clone(),
                }
            },
        },
        batch_size=shape,
    )


@pytest.mark.parametrize(
    ("terminated", "truncated"), [(True, False), (False, True), (False, False)]
)
def test_td_target_bootstraps_through_truncation_only(terminated, truncated):
    net, loss = pieces()
    td = sample(3, 2, 4, terminated=torch.tensor(terminated), truncated=torch.tensor(truncated))
    out = loss(td.clone())["loss"].reshape(4, 3, 2)
    with torch.no_grad():
        q = net(td["agents", "observation"]).gather(-1, td["agents", "action"][..., None])[..., 0]
        next_max = net(td["next", "agents", "observation"]).max(-1).values  # target == online
        r = td["next", "agents", "reward"][..., 0]
        y = r if terminated else r + 0.99 * next_max
    assert torch.allclose(out, (q - y) ** 2)


def test_epsilon_anneals_linearly_per_env_step():
    env = BoxPushingEnv(2, 2)
    explore = exploration(env.full_action_spec, 1.0, 0.005, 100)
    seen = []
    for _ in range(120):
        seen.append(float(explore.eps))
        explore.step(1)
    assert seen[0] == pytest.approx(1.0)
    assert seen[50] == pytest.approx(1.0 - 0.995 * 0.5, abs=1e-6)
    assert seen[100] == pytest.approx(0.005, abs=1e-6) and seen[119] == pytest.approx(
        0.005, abs=1e-6
    )


def test_target_networks_copy_every_200_steps():
    net, loss = pieces()
    updater = make_target_updater(loss, 200)
    copies = []
    for step in range(1, 1001):
        with torch.no_grad():
            net.weights[0].add_(1.0)  # the online networks move every step
        before = loss.target_value_network_params.clone()
        updater.step()
        after = loss.target_value_network_params
        if not (before == after).all():
            copies.append(step)
            assert torch.equal(after["module", "0", "module", "weights", "0"], net.weights[0])
    assert copies == [200, 400, 600, 800, 1000]


@pytest.mark.parametrize(
    "compiled", [False, pytest.param(True, marks=[pytest.mark.slow, needs_compiler])]
)
def test_one_runs_data_never_moves_another_runs_parameters(compiled):
    """The trainer's own update (``make_update``, eager and compiled), on packed storage."""
    runs, agents, batch = 3, 2, 4
    g = torch.Generator().manual_seed(0)
    stored = torch.rand(10, runs * agents, transition_width(9), generator=g, dtype=torch.float64)
    stored[..., 9] = torch.randint(6, (10, runs * agents), generator=g)  # actions
    stored[..., -2:] = 0.0  # not done, not terminated
    rows = torch.randint(10, (runs * agents * batch,), generator=g)
    cols = torch.arange(runs * agents).repeat_interleave(batch)

    def updated(data):
        net, loss = pieces(runs, agents)
        optim = make_optimizer(net, 1e-3)
        update = make_update(loss, optim, batch, runs, agents, compile=compiled)
        for _ in range(3):
            update(data, rows, cols)
        return [p.detach().clone() for p in net.parameters()]

    other = stored.clone()
    other[:, 2:4, 19] += 5.0  # run 1's rewards change (its agents are columns 2 and 3)
    other[:, 2:4, :9] += 0.3  # and its observations
    for a, b in zip(updated(stored), updated(other), strict=True):
        assert torch.equal(a[:2], b[:2]) and torch.equal(a[4:], b[4:])  # runs 0 and 2: bit-equal
        assert not torch.equal(a[2:4], b[2:4])


def test_run_seeds_depend_on_the_seed_and_index_only():
    assert run_seeds(3, 5)[:2] == run_seeds(3, 2)
    assert len(set(run_seeds(3, 100))) == 100
    assert run_seeds(3, 2) != run_seeds(4, 2)


def test_train_config_errors():
    for override, field in [
        ("train.runs=0", "train.runs"),
        ("train.batch_size=2000", "train.batch_size"),
        ("train.gamma=1.5", "train.gamma"),
        ("train.loss=huber", "train.loss"),
        ("train.hidden=[]", "train.hidden"),
        ("train.device=tpu", "train.device"),
        ("train.optimiser=sgd", "train.optimiser"),
    ]:
        with pytest.raises(ConfigError) as err:
            load_config("box_pushing", [override])
        assert str(err.value).startswith(field), override


@pytest.mark.slow
def test_learning_is_real_on_an_easy_layout():
    """The paper's quality-of-knowledge test: greedy success in most runs after training."""
    cfg = load_config("box_pushing", [*EASY, "train.runs=8", "train.episodes=150"])
    result = train(cfg)
    assert result.greedy.success.sum() >= 6
    returns = result.episodes.returns
    assert returns[:, -20:].mean() > returns[:, :20].mean() + 100
    # Different seeds give different runs.
    assert not torch.equal(returns[0], returns[1])
    assert (result.episodes.count == 150).all()


def test_same_config_same_result_and_outputs(tmp_path):
    from sosrl.rundir import create_run_dir, train_run

    overrides = [*EASY, "train.runs=2", "train.episodes=6", f"train.out_dir={tmp_path}"]
    results = []
    for name in ("a", "b"):
        cfg = load_config("box_pushing", [*overrides, f"train.name={name}"])
        results.append(train_run(cfg, create_run_dir(cfg, name)))
    a, b = results
    assert torch.equal(a.episodes.returns, b.episodes.returns)
    for p, q in zip(a.networks.parameters(), b.networks.parameters(), strict=True):
        assert torch.equal(p, q)
    run = tmp_path / "a"
    for name in ("config.yaml", "episodes.npz", "networks.pt", "summary.json", "trajectory.png"):
        assert (run / name).stat().st_size > 0, name
    data = np.load(run / "episodes.npz")
    assert data["returns"].shape == (2, 6) and set(data["outcomes"].ravel()) <= {1, 2, 3}
    summary = json.loads((run / "summary.json").read_text())
    assert len(summary["greedy"]["outcome"]) == 2
    net = load_networks(run / "networks.pt")
    for p, q in zip(net.parameters(), a.networks.parameters(), strict=True):
        assert torch.equal(p, q)
    cfg = load_config("box_pushing", [*overrides, "train.name=a"])
    with pytest.raises(ConfigError, match="not empty"):
        create_run_dir(cfg, "a")


def test_load_networks_rejects_foreign_files(tmp_path):
    bad = tmp_path / "x.pt"
    torch.save({"format": "other"}, bad)
    with pytest.raises(ValueError, match="not a sosrl networks file"):
        load_networks(bad)
    bad.write_bytes(b"garbage")
    with pytest.raises(ValueError, match="not a sosrl networks file"):
        load_networks(bad)


def backdate_event_files(folder, seconds=10):
    """Move the TensorBoard event files under ``folder`` ``seconds`` back by the second their
    names record (``events.out.tfevents.<second>.<host>.<pid>.<n>``). TensorBoard reads a run's
    files in name order, the second first: a resumed writer's file then comes after the killed
    writer's, as it does where the resume starts a second or more after the kill."""
    import re
    from pathlib import Path

    files = sorted(Path(folder).rglob("events.out.tfevents.*"))
    assert files, f"no event files under {folder}"
    for path in files:
        named = re.fullmatch(r"events\.out\.tfevents\.(\d+)\.(.+)", path.name)
        assert named, path.name
        path.rename(
            path.with_name(f"events.out.tfevents.{int(named[1]) - seconds:010d}.{named[2]}")
        )


@pytest.mark.slow
def test_kill_and_resume_gives_the_uninterrupted_result(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    from sosrl.cli import main

    overrides = [
        *EASY,
        "train.runs=3",
        "train.episodes=60",
        "train.checkpoint_every=25",
        "train.eval_every=10",
        "train.log_every=10",
        f"train.out_dir={tmp_path}",
    ]
    assert main(["train", *overrides, "train.name=whole", "--no-progress"]) == 0

    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "sosrl", "train", *overrides, "train.name=killed", "--no-progress"],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    killed = tmp_path / "killed"
    deadline = time.time() + 120
    while not (killed / "checkpoint.pt").exists() and proc.poll() is None:
        assert time.time() < deadline, "no checkpoint appeared"
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (killed / "summary.json").exists(), "the run finished before it was killed"
    at = torch.load(killed / "checkpoint.pt", weights_only=True)["env_steps"]
    total = json.loads((tmp_path / "whole" / "summary.json").read_text())["env_steps"]
    assert 0 < at < total

    # TensorBoard orders event files by the second their name records: the killed run's
    # files are made a few seconds older, as after any real pause, so the resume's come later.
    backdate_event_files(killed / "tb")
    assert main(["train", "--resume", str(killed), "--no-progress"]) == 0
    whole = np.load(tmp_path / "whole" / "episodes.npz")
    resumed = np.load(killed / "episodes.npz")
    for key in whole.files:
        assert np.array_equal(whole[key], resumed[key]), key
    a = load_networks(tmp_path / "whole" / "networks.pt")
    b = load_networks(killed / "networks.pt")
    for p, q in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(p, q)
    summary = json.loads((killed / "summary.json").read_text())
    assert summary == json.loads((tmp_path / "whole" / "summary.json").read_text())
    assert len(summary["evaluations"]) == 6  # at 10, 20, …, 50 episodes and the final one
    # TensorBoard: the steps logged after the checkpoint and again after the resume count once.
    from tensorboard.backend.event_processing.plugin_event_multiplexer import EventMultiplexer

    def steps(run):  # as TensorBoard's own reader sees them
        events = EventMultiplexer()
        events.AddRunsFromDirectory(str(run / "tb"))
        events.Reload()
        return [e.step for e in events.Tensors(".", "train/epsilon")]

    assert steps(killed) == steps(tmp_path / "whole")
    assert len(steps(killed)) > 3
    # Resuming a finished run does nothing; resuming with overrides is refused.
    assert main(["train", "--resume", str(killed)]) == 0
    assert main(["train", "n_agents=3", "--resume", str(killed)]) == 2


def test_a_resumed_runs_tensorboard_drops_what_was_logged_after_its_checkpoint(tmp_path):
    from tensorboard.backend.event_processing.plugin_event_multiplexer import EventMultiplexer
    from torch.utils.tensorboard import SummaryWriter

    from sosrl.rundir import tensorboard_start
    from sosrl.trainers.checkpoint import FORMAT, KEYS

    checkpoint = tmp_path / "checkpoint.pt"
    torch.save({**dict.fromkeys(KEYS, 0), "format": FORMAT, "env_steps": 25}, checkpoint)
    # The killed run logged steps 10-30 past its checkpoint at 25; the resumed one logs 30-40.
    for steps, resume in (((10, 20, 30), False), ((30, 40), True)):
        if resume:  # event files are read in the order of the second in their names
            backdate_event_files(tmp_path / "tb")  # the killed run's: a few seconds before
        purge = tensorboard_start(checkpoint, resume)
        with SummaryWriter(str(tmp_path / "tb"), purge_step=purge) as writer:
            for step in steps:
                writer.add_scalar("train/epsilon", float(step), step)
    events = EventMultiplexer()  # the reader TensorBoard's UI uses
    events.AddRunsFromDirectory(str(tmp_path / "tb"))
    events.Reload()
    assert [e.step for e in events.Tensors(".", "train/epsilon")] == [10, 20, 30, 40]


def test_episode_log_records_budgeted_episodes_and_windows():
    from tensordict import TensorDict as TD

    from sosrl.trainers.episodes import EpisodeLog

    log = EpisodeLog(2, 2, ("goal",))

    def step(done, reward, outcome, steps):
        return TD(
            {
                "next": {
                    "agents": {"reward": torch.tensor(reward).reshape(2, 1, 1, 1)},
                    "done": torch.tensor(done).reshape(2, 1, 1),
                    "info": {
                        "reward_goal": torch.tensor(reward).reshape(2, 1),
                        "step_count": torch.tensor(steps).reshape(2, 1),
                        "outcome": torch.tensor(outcome).reshape(2, 1),
                    },
                }
            },
            batch_size=(2, 1),
        )

    assert not log.record(step([False, False], [1.0, 2.0], [0, 0], [1, 1])).any()
    log.record(step([True, False], [3.0, 2.0], [1, 0], [2, 2]))  # run 0: return 4, success
    log.record(step([True, True], [5.0, 1.0], [2, 3], [1, 3]))  # run 0: 5 (coll.), run 1: 5
    assert log.returns.tolist() == [[4.0, 5.0], [5.0, 0.0]]
    assert log.outcomes.tolist() == [[1, 2], [3, 0]]
    assert log.lengths.tolist() == [[2, 1], [3, 0]]
    assert log.finished.tolist() == [True, False]
    just = log.record(step([True, True], [7.0, 9.0], [1, 1], [1, 1]))
    assert just.tolist() == [False, True]  # run 0's third episode is past its budget
    assert log.returns.tolist() == [[4.0, 5.0], [5.0, 9.0]]
    w = log.window(torch.tensor([0, 1]))
    mean, sem, n = w["return"]
    assert (mean, n) == (6.75, 2) and sem == pytest.approx(abs(4.5 - 9.0) / 2**0.5 / 2**0.5)
    assert w["success_rate"][0] == pytest.approx(0.75)


@pytest.mark.slow
@needs_compiler
def test_compiled_update_follows_the_eager_one():
    from torch._dynamo.utils import counters

    from sosrl.trainers.learner import build_learner
    from sosrl.trainers.loop import step_learner

    counters.clear()
    nets = []
    for compiled in (False, True):
        cfg = load_config(
            "box_pushing", [*EASY, "train.runs=3", "n_agents=2", f"train.compile={compiled}"]
        )
        learner = build_learner(cfg)
        losses = [step_learner(learner)[2] for _ in range(60)]
        learner.collector.shutdown()
        nets.append((learner.net, losses[-1]))
    (eager, eager_loss), (compiled, compiled_loss) = nets
    # Unpacking, loss and backward pass compile into one graph: no break at `backward()`.
    assert not counters["graph_break"], dict(counters["graph_break"])
    assert compiled_loss.shape == (6,)
    assert torch.allclose(eager_loss, compiled_loss, rtol=1e-4, atol=1e-6)
    for p, q in zip(eager.parameters(), compiled.parameters(), strict=True):
        assert torch.allclose(p, q, rtol=1e-4, atol=1e-5)
    start = q_net_for_env(BoxPushingEnv(3, 2), (16,), seeds=run_seeds(cfg.seed, 3))
    assert not torch.allclose(start.weights[0], compiled.weights[0])  # it did train


def test_an_iterations_clock_sees_its_phases_in_order_and_changes_nothing():
    from sosrl.trainers.learner import build_learner
    from sosrl.trainers.loop import step_learner

    cfg = load_config("box_pushing", [*EASY, "train.runs=2", "n_agents=2", "train.batch_size=8"])
    nets, marks = [], []
    for clock in (None, marks.append):
        learner = build_learner(cfg)
        for _ in range(12):
            step_learner(learner, clock)
        learner.collector.shutdown()
        nets.append([p.detach().clone() for p in learner.net.parameters()])
    before = ["collector", "store", "bookkeeping", "target"]  # steps 1-7: no mini-batch of 8
    after = ["collector", "store", "bookkeeping", "draw", "update", "target"]
    assert marks == before * 7 + after * 5
    for p, q in zip(*nets, strict=True):
        assert torch.equal(p, q)


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
@pytest.mark.parametrize("compiled", [False, True], ids=["eager", "compiled"])
def test_the_trainer_trains_on_cuda(compiled):
    from sosrl.trainers.learner import build_learner
    from sosrl.trainers.loop import step_learner

    overrides = ["train.runs=3", "n_agents=2", "train.device=cuda", f"train.compile={compiled}"]
    cfg = load_config("box_pushing", [*EASY, *overrides])
    learner = build_learner(cfg)
    start = [p.detach().clone() for p in learner.net.parameters()]
    for _ in range(40):
        losses = step_learner(learner)[2]
    learner.collector.shutdown()
    assert losses.device.type == "cuda" and losses.shape == (6,) and losses.isfinite().all()
    for p, p0 in zip(learner.net.parameters(), start, strict=True):
        assert p.device.type == "cuda" and not torch.equal(p, p0)  # every layer trained
    # The collector acts with the learner's own policy (its ε, its count of calls), not a copy.
    assert learner.collector.policy is learner.policy
    assert all(b.device.type == "cuda" for b in learner.explore.buffers())


def test_checkpoints_keep_the_evaluation_history(tmp_path):
    from sosrl.trainers.checkpoint import (
        check_belongs,
        checkpoint_step,
        load_checkpoint,
        save_checkpoint,
    )
    from sosrl.trainers.learner import build_learner

    cfg = load_config("box_pushing", [*EASY, "train.runs=2", "n_agents=2"])
    learner = build_learner(cfg)
    learner.env_steps = 7
    learner.evaluations = [[{"env_steps": 5, "greedy/score": 50.0}]]  # one cell's history
    save_checkpoint(learner, tmp_path / "c.pt")
    fresh = build_learner(cfg)
    load_checkpoint(fresh, tmp_path / "c.pt")
    assert fresh.evaluations == learner.evaluations and fresh.env_steps == 7
    assert checkpoint_step(tmp_path / "c.pt") == 7
    (tmp_path / "bad.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match=r"bad\.pt: not a readable sosrl checkpoint"):
        checkpoint_step(tmp_path / "bad.pt")
    state = torch.load(tmp_path / "c.pt", weights_only=True)
    del state["optim"], state["configs"]
    torch.save(state, tmp_path / "part.pt")
    with pytest.raises(
        ValueError, match=r"part\.pt: not a whole sosrl checkpoint: it lacks configs, optim"
    ):
        load_checkpoint(fresh, tmp_path / "part.pt")
    with pytest.raises(
        ValueError, match=r"c\.pt: was trained under another config.*n_agents 2 -> 3"
    ):
        check_belongs(
            tmp_path / "c.pt", [load_config("box_pushing", [*EASY, "train.runs=2", "n_agents=3"])]
        )


def test_a_compiled_training_starts_from_fresh_compiler_caches(monkeypatch):
    """A process that trains many cells (a study's worker) must not carry dynamo's caches
    from one training into the next: past its recompile limit the later cells would train
    eagerly, and a cell's numbers would depend on the cells before it."""
    import sosrl.trainers.loop as loop

    calls = []
    monkeypatch.setattr(torch.compiler, "reset", lambda: calls.append("reset"))

    def stop(pack):
        calls.append("build")
        raise RuntimeError("stop before training")

    monkeypatch.setattr(loop, "build_learner", stop)
    for compiled in (False, True):
        cfg = load_config("box_pushing", [*EASY, f"train.compile={compiled}"])
        with pytest.raises(RuntimeError, match="stop before training"):
            loop.train(cfg)
    assert calls == ["build", "reset", "build"]  # eager: nothing reset; compiled: reset first
