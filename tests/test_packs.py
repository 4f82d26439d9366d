"""Packed cells: several configs that differ only in reward parameters, time limit or seed train
as one, each giving what it gives alone."""

import dataclasses
import json

import numpy as np
import pytest
import torch
import yaml
from helpers import EASY_LAYOUT, assert_packed_as_alone, needs_compiler

from sosrl.cli import main
from sosrl.config import ConfigError
from sosrl.envs import BoxPushingConfig, BoxPushingEnv, SelfAssemblyConfig, SelfAssemblyEnv
from sosrl.experiment import load_config, load_configs
from sosrl.modules import load_networks
from sosrl.rundir import create_run_dir, train_runs
from sosrl.trainers.memory import bytes_per_run, runs_that_fit
from sosrl.trainers.pack import Pack, difference, group_into_packs

SMALL = [*EASY_LAYOUT, "train.runs=2", "train.episodes=6", "train.batch_size=8"]


def test_cells_pack_only_when_they_differ_in_what_worlds_may_differ_in():
    a = load_config("box_pushing", SMALL)
    for same in ("env.w_f=10", "env.goal_reward=5", "env.max_steps=50", "seed=3", "train.name=x"):
        assert difference(a, load_config("box_pushing", [*SMALL, same])) is None, same
    for other, key in (
        ("n_agents=3", "n_agents"),
        ("env.substeps=3", "env.substeps"),
        ("train.lr=0.01", "train.lr"),
        ("train.runs=3", "train.runs"),
    ):
        b = load_config("box_pushing", [*SMALL, other])
        assert difference(a, b) == key
        with pytest.raises(ValueError, match=key):
            Pack((a, b))
    cells = [load_config("box_pushing", [*SMALL, f"env.w_f={w}"]) for w in range(5)]
    cells.insert(2, load_config("box_pushing", [*SMALL, "n_agents=3"]))
    assert group_into_packs(cells, max_runs=4) == [[0, 1], [2], [3, 4], [5]]
    assert group_into_packs(cells, max_runs=100) == [[0, 1, 3, 4, 5], [2]]
    assert group_into_packs(cells, max_runs=1) == [[i] for i in range(6)]  # each alone


def test_cells_on_the_pymunk_backend_never_pack():
    # Its worlds round by where they lie, so a world would not step alike at another index.
    cells = [
        load_config("self_assembly", ["env.backend=pymunk", f"env.w_f={w}"]) for w in (0, 1, 10)
    ]
    assert group_into_packs(cells, max_runs=10_000) == [[0], [1], [2]]
    with pytest.raises(ValueError, match="pymunk"):
        Pack(tuple(cells[:2]))
    Pack((cells[0],))  # alone, it trains as ever
    torch_cells = [load_config("self_assembly", [f"env.w_f={w}"]) for w in (0, 1)]
    assert group_into_packs(torch_cells, max_runs=10_000) == [[0, 1]]


@pytest.mark.parametrize(
    ("make", "config"),
    [(BoxPushingEnv, BoxPushingConfig), (SelfAssemblyEnv, SelfAssemblyConfig)],
    ids=["box", "assembly"],
)
def test_the_worlds_of_one_env_take_their_own_reward_parameters(make, config):
    base = config()
    worlds = [base, config(w_f=0.0), config(w_f=10.0, max_steps=3)]
    env = make(3, 2, base, per_world=worlds, seed=0)
    td = env.reset()
    for _ in range(3):
        td.set(("agents", "action"), torch.zeros(3, 2, dtype=torch.long))
        out, td = env.step_and_maybe_reset(td)
    rotation = out["next", "info", "reward_rotation"]
    assert (
        rotation[1] == 0.0 and rotation[0] != 0.0 and rotation[2] == pytest.approx(10 * rotation[0])
    )
    assert out["next", "truncated"][:, 0].tolist() == [False, False, True]  # its own time limit
    with pytest.raises(ValueError, match=r"env\.substeps may not differ"):
        make(2, 2, base, per_world=[base, config(substeps=3)])
    with pytest.raises(ValueError, match="one config per world"):
        make(2, 2, base, per_world=[base])


def test_a_list_of_values_makes_one_config_per_value():
    configs = load_configs("box_pushing", ["env.w_f=[0,1]", "env.max_steps=[50,60]"])
    assert [v for v, _ in configs] == [
        {"env.w_f": 0, "env.max_steps": 50},
        {"env.w_f": 0, "env.max_steps": 60},
        {"env.w_f": 1, "env.max_steps": 50},
        {"env.w_f": 1, "env.max_steps": 60},
    ]
    assert [(c.env.w_f, c.env.max_steps) for _, c in configs][1] == (0.0, 60)
    # A list is one value of a tuple field; a list of lists, several.
    assert len(load_configs("box_pushing", ["env.weights=[1,2,3,4]"])) == 1
    assert len(load_configs("box_pushing", ["env.weights=[[1,2,3,4],[4,3,2,1]]"])) == 2
    with pytest.raises(ValueError, match=r"env\.w_f=x: env\.w_f: expected a number"):
        load_configs("box_pushing", ["env.w_f=[0,x]"])
    with pytest.raises(ValueError, match="values must differ"):
        load_configs("box_pushing", ["env.w_f=[0.1,0.10]"])  # one run directory twice


def test_sosrl_train_with_a_list_trains_every_value_as_if_alone(tmp_path, capsys):
    argv = ["train", *SMALL, "train.episodes=3", "train.log_every=5", f"train.out_dir={tmp_path}"]
    assert main([*argv, "env.w_f=[0,10]", "train.name=both", "--no-progress"]) == 0
    assert "2 run directories trained as one" in capsys.readouterr().out
    both = tmp_path / "both"
    assert {p.name for p in both.iterdir()} == {
        "pack.yaml",
        "checkpoint.pt",
        "tb",
        "env.w_f=0",
        "env.w_f=10",
    }
    for w in (0, 10):
        assert main([*argv, f"env.w_f={w}", f"train.name=alone{w}", "--no-progress"]) == 0
        packed, alone = both / f"env.w_f={w}", tmp_path / f"alone{w}"
        summary = [json.loads((d / "summary.json").read_text()) for d in (packed, alone)]
        assert summary[0] == summary[1]
        a, b = np.load(packed / "episodes.npz"), np.load(alone / "episodes.npz")
        assert all(np.array_equal(a[k], b[k]) for k in a.files)
        nets = [load_networks(d / "networks.pt").parameters() for d in (packed, alone)]
        assert all(torch.equal(p, q) for p, q in zip(*nets, strict=True))
        # Its TensorBoard log too: the same values at the same steps, none after it finished
        # (the pack trains on until its slowest cell is done).
        logged = [_scalars(d / "tb") for d in (packed, alone)]
        assert logged[0] == logged[1] and "train/loss" in logged[0]
    assert main(["train", "--resume", str(both)]) == 0  # finished: nothing to do
    assert "nothing to do" in capsys.readouterr().out


@pytest.mark.slow  # trainings of several cells, 10-30 s
def test_heavy_boxes_of_several_thresholds_train_as_one_each_as_if_alone(tmp_path):
    argv = ["train", *SMALL, "train.episodes=3", f"train.out_dir={tmp_path}", "--no-progress"]
    assert_packed_as_alone(argv, "env.push_threshold", (0, 2), tmp_path)
    # The worlds of one env take their own threshold: two same pushes move only the light box.
    light, heavy = BoxPushingConfig(), BoxPushingConfig(push_threshold=2.0)
    env = BoxPushingEnv(2, 2, light, per_world=[light, heavy], seed=0)
    td = env.reset()
    start = td["info", "box_pose"].clone()
    td.set(("agents", "action"), torch.full((2, 2), 2))
    moved = env.step(td)["next", "info", "box_pose"] - start
    assert moved[0].abs().sum() > 9 and torch.equal(moved[1], torch.zeros(3))


@pytest.mark.slow  # three compiled trainings, about a minute
@needs_compiler
def test_compiled_cells_train_packed_as_they_do_alone_to_the_bit(tmp_path):
    # 5 runs alone, 10 packed: sizes that are no multiple of a vector's width either way, where
    # a kernel generated for one size could round otherwise than one for the other.
    argv = ["train", *SMALL, "train.runs=5", "train.episodes=10", "train.compile=true"]
    argv += [f"train.out_dir={tmp_path}", "--no-progress"]
    assert_packed_as_alone(argv, "env.w_f", (0, 10), tmp_path)


def _scalars(tb) -> dict[str, list[tuple[int, str]]]:
    """What a TensorBoard folder holds: each training scalar's (step, value) points (not the
    speed, which is the machine's)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tb))
    events.Reload()
    return {
        tag: [(e.step, repr(e.value)) for e in events.Scalars(tag)]  # NaN == NaN
        for tag in events.Tags()["scalars"]
        if not tag.startswith("perf/")
    }


@pytest.mark.slow
def test_a_pack_stopped_after_a_checkpoint_resumes_to_the_same_end(tmp_path):
    overrides = [*SMALL, "train.episodes=20", "train.checkpoint_every=40", "train.eval_every=5"]
    configs = [cfg for _, cfg in load_configs("box_pushing", [*overrides, "env.w_f=[0,10]"])]

    def runs(folder):
        out = []
        for i, cfg in enumerate(configs):
            train = dataclasses.replace(cfg.train, out_dir=str(folder), name=f"r{i}")
            placed = dataclasses.replace(cfg, train=train)
            out.append((placed, create_run_dir(placed, f"r{i}")))
        return out

    whole = runs(tmp_path / "whole")
    train_runs(whole, tmp_path / "whole")

    class Stop(Exception):
        pass

    def stop_late(ctx):  # after the first checkpoint has been written
        if ctx.env_steps > 60:
            raise Stop
        return {}

    stopped = runs(tmp_path / "stopped")
    with pytest.raises(Stop):
        train_runs(stopped, tmp_path / "stopped", hooks=[stop_late])
    assert (tmp_path / "stopped" / "checkpoint.pt").is_file()
    train_runs(stopped, tmp_path / "stopped", resume=True)
    for (_, a), (_, b) in zip(whole, stopped, strict=True):
        assert json.loads((a / "summary.json").read_text()) == json.loads(
            (b / "summary.json").read_text()
        )
        x, y = np.load(a / "episodes.npz"), np.load(b / "episodes.npz")
        assert all(np.array_equal(x[k], y[k]) for k in x.files)


def test_the_memory_estimate_grows_with_what_a_run_holds():
    small = load_config("box_pushing", ["train.buffer_size=1000"])
    big = load_config("box_pushing", ["train.buffer_size=100000"])
    assert 0 < bytes_per_run(small) < bytes_per_run(big)
    # The replay memories dominate a big buffer: N · buffer_size · (2F + 4) floats, counted
    # twice (the storage, and its copy while a checkpoint is written).
    assert bytes_per_run(big) - bytes_per_run(small) == 2 * 5 * 99_000 * 22 * 4
    assert runs_that_fit(small) >= 1 and runs_that_fit(big) <= runs_that_fit(small)


def test_a_training_larger_than_the_memory_is_refused_naming_the_largest_part(monkeypatch):
    import sosrl.trainers.memory as memory

    cfg = load_config("box_pushing", ["train.runs=10", "train.buffer_size=100000"])
    need = 10 * bytes_per_run(cfg)
    monkeypatch.setattr(memory, "available_bytes", lambda device="cpu": need)
    memory.check_fits([cfg])  # exactly what there is: accepted
    monkeypatch.setattr(memory, "available_bytes", lambda device="cpu": need - 1)
    with pytest.raises(ConfigError, match=r"^train\.buffer_size: a training of 10 runs needs"):
        memory.check_fits([cfg])
    wide = load_config("box_pushing", ["train.runs=10", "train.hidden=[4000,4000]"])
    with pytest.raises(ConfigError, match=r"^train\.hidden: .*more than the .* available on cpu"):
        memory.check_fits([wide])


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_a_pack_trains_on_cuda():
    from sosrl.trainers.learner import build_learner
    from sosrl.trainers.loop import step_learner

    cells = [
        cfg
        for _, cfg in load_configs("box_pushing", [*SMALL, "train.device=cuda", "env.w_f=[0,10]"])
    ]
    learner = build_learner(Pack(tuple(cells)))
    start = [p.detach().clone() for p in learner.net.parameters()]
    for _ in range(40):
        losses = step_learner(learner)[2]
    learner.collector.shutdown()
    assert losses.device.type == "cuda" and losses.shape == (4 * 2,) and losses.isfinite().all()
    assert all(
        not torch.equal(p, p0) for p, p0 in zip(learner.net.parameters(), start, strict=True)
    )
    assert learner.env.rewards.rotation.device.type == "cuda"


def test_a_study_packs_its_cells_and_splits_what_memory_cannot_hold(monkeypatch, tmp_path):
    from sosrl.studies import units as runner
    from sosrl.studies.config import StudyConfig, plan

    study = StudyConfig(
        name="w",
        grid={"env.w_f": (0.0, 1.0, 10.0), "n_agents": (2, 3)},
        overrides={"train.runs": 2},
    )
    cells = plan(study, "quick", [])
    units, message = runner.plan_trainings(tmp_path, cells, pack=True, pack_max=None)
    assert [[c.id for c in u] for u in units] == [  # the largest training first
        ["env.w_f=0.0,n_agents=3", "env.w_f=1.0,n_agents=3", "env.w_f=10.0,n_agents=3"],
        ["env.w_f=0.0,n_agents=2", "env.w_f=1.0,n_agents=2", "env.w_f=10.0,n_agents=2"],
    ]
    assert message is None
    monkeypatch.setattr(runner, "runs_that_fit", lambda cfg, share: 4)  # room for two cells a pack
    units, message = runner.plan_trainings(tmp_path, cells, pack=True, pack_max=None)
    assert [len(u) for u in units] == [2, 2, 1, 1]
    assert "split into 4 trainings of at most 4 runs" in message
    units, _ = runner.plan_trainings(tmp_path, cells, pack=False, pack_max=None)
    assert [len(u) for u in units] == [1] * 6
    # On a cluster: no slot idle while another trains everything; a worker's memory limit.
    monkeypatch.setattr(runner, "runs_that_fit", lambda cfg, share: 100)
    units, _ = runner.plan_trainings(tmp_path, cells, True, None, slots=4)
    assert len(units) == 6  # at most 12 / 4 = 3 runs a training: one cell of 2 runs each
    per_run = max(runner.bytes_per_run(c.config) for c in cells)
    units, _ = runner.plan_trainings(tmp_path, cells, True, None, slots=2, slot_bytes=8 * per_run)
    assert [len(u) for u in units] == [2, 2, 1, 1]  # 4 runs fit in half of 8 runs' memory
    assert runner.pack_id(units[0]) == runner.pack_id(list(units[0]))  # a name of its cells
    # A study run again keeps the packs it started, whatever memory says now; cells whose
    # training is done join no pack.
    first = cells[0::2][:2]  # two cells of N = 2 that once started as one pack
    record = tmp_path / "packs" / runner.pack_id(first)
    record.mkdir(parents=True)
    ids = [c.id for c in first]
    runs = {"runs": [f"../../cells/{i}" for i in ids]}
    (record / "pack.yaml").write_text(yaml.safe_dump(runs))
    (record / "checkpoint.pt").write_bytes(b"a checkpoint")
    done = tmp_path / "cells" / cells[4].id
    done.mkdir(parents=True)
    (done / "summary.json").write_text("{}")
    monkeypatch.setattr(runner, "runs_that_fit", lambda cfg, share: 100)
    units, _ = runner.plan_trainings(tmp_path, cells, pack=True, pack_max=None)
    assert [[c.id for c in u] for u in units] == [
        [cells[1].id, cells[3].id, cells[5].id],
        ids,
        [cells[4].id],
    ]
