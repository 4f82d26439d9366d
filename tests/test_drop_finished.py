"""Finished runs dropped from a training (``train.drop_finished``, :mod:`sosrl.trainers.compact`):
the runs left train on exactly as they would have, every learner (compiled: to float rounding);
a resumed training picks up the smaller learner; the state is cut along each tensor's run
axis."""

import pytest
import torch
from helpers import EASY_LAYOUT, assert_same_training, needs_compiler

from sosrl.experiment import load_config
from sosrl.trainers import compact, loop
from sosrl.trainers.checkpoint import checkpoint_runs, save_checkpoint
from sosrl.trainers.compact import compacted, should_drop, take_runs
from sosrl.trainers.learner import build_learner
from sosrl.trainers.loop import step_learner, train

# Four runs whose episodes end at different steps, so that they finish one by one.
SMALL = [
    *EASY_LAYOUT,
    "env.max_steps=30",
    "train.runs=4",
    "train.episodes=5",
    "train.batch_size=8",
]
EAGER = "train.drop_finished=0.9"  # drop as soon as one run of those stepped has finished


@pytest.fixture(autouse=True)
def look_every_step(monkeypatch):
    """These trainings last a few hundred env steps: look for finished runs after every one."""
    monkeypatch.setattr(compact, "CHECK_EVERY", 1)


def _config(*overrides: str):
    return load_config("box_pushing", [*SMALL, *overrides])


def _train_counting_drops(monkeypatch, cfg, at: list | None = None) -> tuple:
    """``train(cfg)``, and the number of runs each learner it dropped to steps (and, in
    ``at``, the env steps of the drops)."""
    sizes = []

    def counted(learner):
        smaller = compacted(learner)
        sizes.append(len(smaller.runs))
        if at is not None:
            at.append(learner.env_steps)
        return smaller

    monkeypatch.setattr(loop, "compacted", counted)
    return train(cfg), sizes


@pytest.mark.parametrize(
    "learner",
    [
        "iql",
        "qmix",
        pytest.param("vdn", marks=pytest.mark.slow),
        pytest.param("shared", marks=pytest.mark.slow),
    ],
)
def test_dropping_finished_runs_changes_no_result(learner, monkeypatch):
    hooks = ["train.eval_every=2"] if learner == "iql" else []  # the hooks test `current()`
    every = train(_config(f"train.learner={learner}", "train.drop_finished=0", *hooks))
    dropped, sizes = _train_counting_drops(
        monkeypatch, _config(f"train.learner={learner}", EAGER, *hooks)
    )
    assert len(sizes) >= 2 and sizes == sorted(sizes, reverse=True) and sizes[-1] >= 1, sizes
    assert_same_training(every, dropped)
    if hooks:
        assert len(every.evaluations) >= 2


def test_dropping_finished_self_assembly_runs_changes_no_result(monkeypatch):
    # The torch twin's worlds, whose state has more parts than box-pushing's.
    small = ["n_agents=2", "env.max_steps=60", "train.runs=4", "train.episodes=3"]
    small += ["train.batch_size=4", "train.hidden=[8]"]
    every = train(load_config("self_assembly", [*small, "train.drop_finished=0"]))
    dropped, sizes = _train_counting_drops(
        monkeypatch, load_config("self_assembly", [*small, EAGER])
    )
    assert sizes, "no run was dropped"
    assert_same_training(every, dropped)


@needs_compiler
@pytest.mark.slow
def test_dropping_finished_runs_changes_a_compiled_result_by_float_rounding_at_most(monkeypatch):
    # Compiled kernels of another size may round otherwise (docs/performance.md, "Finished runs
    # dropped"): the same episodes here, and networks equal to float rounding.
    every = train(_config("train.compile=true", "train.drop_finished=0"))
    dropped, sizes = _train_counting_drops(monkeypatch, _config("train.compile=true", EAGER))
    assert len(sizes) >= 2, sizes
    for name in ("lengths", "outcomes", "count"):
        assert torch.equal(getattr(every.episodes, name), getattr(dropped.episodes, name))
    for x, y in zip(every.networks.parameters(), dropped.networks.parameters(), strict=True):
        assert torch.allclose(x, y, rtol=0, atol=1e-5)
    assert torch.equal(every.greedy.outcome, dropped.greedy.outcome)


def test_finished_runs_are_looked_for_every_check_every_steps(monkeypatch):
    monkeypatch.setattr(compact, "CHECK_EVERY", 7)
    at: list[int] = []
    dropped, sizes = _train_counting_drops(monkeypatch, _config(EAGER), at)
    assert sizes and all(step % 7 == 0 for step in at), at
    assert_same_training(train(_config("train.drop_finished=0")), dropped)


def test_a_dropped_learner_holds_the_unfinished_runs_alone():
    learner = build_learner(_config(EAGER))
    while not should_drop(learner):
        step_learner(learner)
    unfinished = (~learner.log.finished).nonzero().squeeze(-1)
    smaller = compacted(learner)
    agents = learner.pack.base.n_agents
    assert torch.equal(smaller.runs, unfinished) and len(unfinished) < 4
    assert tuple(smaller.env.batch_size) == (len(unfinished),)
    assert smaller.net.n_networks == len(unfinished) * agents
    assert smaller.buffer.stored.shape[1] == len(unfinished) * agents
    assert smaller.buffer.filled == learner.buffer.filled
    # What covers every run stays whole: the episode log and the final networks.
    assert smaller.log.runs == 4 and smaller.final.n_networks == 4 * agents
    assert torch.equal(smaller.log.count, learner.log.count)
    smaller.collector.shutdown()


def test_a_training_resumed_after_dropping_runs_ends_as_the_uninterrupted_one(tmp_path):
    cfg = _config(EAGER)
    whole = train(cfg)
    # The loop's own order of a step: collect and learn, drop the finished, then save.
    learner, drops = build_learner(cfg), 0
    while drops < 2:
        step_learner(learner)
        if should_drop(learner):
            learner, drops = compacted(learner), drops + 1
    path = save_checkpoint(learner, tmp_path / "checkpoint.pt")
    learner.collector.shutdown()
    assert len(checkpoint_runs(path)) <= 2
    assert_same_training(whole, train(cfg, checkpoint=path, resume=True))


def test_a_checkpoint_of_the_previous_format_resumes_stepping_all_runs(tmp_path):
    cfg = _config("train.drop_finished=0")
    whole = train(cfg)
    learner = build_learner(cfg)
    for _ in range(40):
        step_learner(learner)
    path = save_checkpoint(learner, tmp_path / "checkpoint.pt")
    learner.collector.shutdown()
    state = torch.load(path, weights_only=True)
    state["format"] = "sosrl.checkpoint/5"  # as sosrl wrote it before runs could be dropped
    del state["runs"]
    torch.save(state, path)
    assert checkpoint_runs(path) is None
    assert_same_training(whole, train(cfg, checkpoint=path, resume=True))


def test_take_runs_keeps_each_kept_runs_rows_along_its_run_axis():
    keep = torch.tensor([0, 2])  # of 3 runs
    state = {
        "networks": torch.arange(12).reshape(6, 2),  # 2 rows a run, along axis 0
        "memories": torch.arange(12).reshape(4, 3, 1),  # 4 filled rows, a column a run
        "seeds": [10, 11, 12],
        "batch": 6,  # a size of 2 a run
        "count": 7,
        "shared": torch.tensor([5.0, 6.0]),
        "log": [{"a": 1}],
    }
    template = {
        "networks": torch.zeros(4, 2),
        "memories": torch.zeros(0, 2, 1),  # a new learner's memories hold nothing yet
        "seeds": [0, 0],
        "batch": 4,
        "count": 0,
        "shared": torch.zeros(2),
        "log": [],
    }
    out = take_runs(state, template, keep, runs=3)
    assert torch.equal(out["networks"], torch.arange(12).reshape(6, 2)[[0, 1, 4, 5]])
    assert torch.equal(out["memories"], torch.arange(12).reshape(4, 3, 1)[:, [0, 2]])
    assert out["seeds"] == [10, 12] and out["batch"] == 4 and out["count"] == 7
    assert torch.equal(out["shared"], state["shared"]) and out["log"] == [{"a": 1}]
    with pytest.raises(ValueError, match="two run axes"):
        take_runs(torch.zeros(3, 3), torch.zeros(2, 2), keep, runs=3)


def test_drop_finished_zero_never_drops_and_bad_values_are_refused():
    learner = build_learner(_config("train.drop_finished=0"))
    while not learner.log.finished.any():
        step_learner(learner)
        assert not should_drop(learner)
    assert not learner.log.finished.all()  # with any other share, a drop would be due now
    assert not should_drop(learner)
    learner.collector.shutdown()
    with pytest.raises(Exception, match="drop_finished"):
        _config("train.drop_finished=1")


def test_throughput_counts_the_runs_stepped_and_restarts_its_window(monkeypatch):
    from sosrl.trainers import scalars

    now = iter([0.0, 2.0, 5.0, 5.0])  # start, the first window's end, the second's, overall
    monkeypatch.setattr(scalars.time, "perf_counter", lambda: next(now))
    speed = scalars.Throughput()
    for runs in (4, 4, 4, 4):  # 4 env steps of 4 runs in 2 s
        speed.step(runs)
    assert speed.window() == {"run_steps_per_s": 8.0, "ms_per_env_step": 500.0}
    for runs in (2, 1, 1):  # dropped to 2, then 1: 4 run-steps in 3 s
        speed.step(runs)
    assert speed.window() == {"run_steps_per_s": 4.0 / 3.0, "ms_per_env_step": 1000.0}
    assert speed.overall() == 20.0 / 5.0


def test_a_training_logs_the_runs_it_steps_and_its_speed_after_dropping_runs(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from sosrl.cli import main

    argv = ["train", *SMALL, EAGER, "train.log_every=10", f"train.out_dir={tmp_path}"]
    assert main([*argv, "train.name=drop", "--no-progress"]) == 0
    events = EventAccumulator(str(tmp_path / "drop" / "tb"))
    events.Reload()
    stepped = [e.value for e in events.Scalars("perf/runs_stepped")]
    rate = [e.value for e in events.Scalars("perf/run_steps_per_s")]
    ms = [e.value for e in events.Scalars("perf/ms_per_env_step")]
    assert stepped[0] == 4 and stepped[-1] < 4  # runs were dropped, and it says so
    assert sorted(stepped, reverse=True) == stepped
    for i, (r, m) in enumerate(zip(rate, ms, strict=True)):
        # run-steps/s × s an env step: the mean runs stepped over the window, between the
        # runs stepped at its start and at its end; never all 4 once runs have been dropped.
        mean = r * m / 1e3
        assert stepped[i] * (1 - 1e-4) <= mean <= stepped[max(i - 1, 0)] * (1 + 1e-4), i
