"""The rows of the authors' schedule (``sosrl bench --schedule``): what each one times."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch

from sosrl.bench.against import Child, time_trees
from sosrl.bench.schedule import (
    NEVER,
    PRESET,
    SCHEDULE_ROWS,
    ActingFloor,
    bench_schedule,
    collector_loop,
    schedule_config,
    schedule_row,
)
from sosrl.experiment import load_config
from sosrl.trainers.learner import build_learner
from sosrl.trainers.loop import step_learner


def test_the_schedule_rows_time_the_presets_schedule_and_acting_alone_takes_no_update():
    preset = load_config("box_pushing_authors").train
    full = schedule_config(3, 2, "cpu", compile=False)
    acting = schedule_config(3, 2, "cpu", compile=False, acting_only=True)
    # The preset's schedule, its warm-up cut to 0; acting alone never reaches an update.
    assert full.train.learn_every == preset.learn_every == 5
    assert full.train.target_update_unit == preset.target_update_unit
    assert full.train.learning_starts == acting.train.learning_starts == 0
    assert acting.train.learn_every == NEVER
    updates = {}
    for name, cfg in (("full", full), ("acting", acting)):
        learner = build_learner(cfg)
        done = []
        for _ in range(60):
            done.append(step_learner(learner)[2] is not None)
        learner.collector.shutdown()
        updates[name] = [t + 1 for t, d in enumerate(done) if d]
        # ε anneals in both: acting alone is the step a training takes between its updates.
        assert learner.explore.eps < preset.eps_init
    assert updates["acting"] == []
    # Every 5th env step once the memories hold a mini-batch (batch_size env steps).
    first = -(-preset.batch_size // 5) * 5
    assert updates["full"] == list(range(first, 61, 5))


def test_the_acting_floor_steps_its_worlds_and_writes_a_transition_row_a_step():
    floor = ActingFloor(4, 3, "cpu", compile=False)
    assert floor.loop().name == "authors_acting_floor"
    start = floor.pose.clone()
    for _ in range(3):
        floor.step()
    written = floor.storage.abs().sum(dim=(1, 2)) > 0
    assert written[:3].all() and not written[3:].any()
    assert floor.t == 3 and (floor.steps == 3).all() and not torch.equal(floor.pose, start)
    # Each row holds R·N transitions of W = 2F + 4, laid out as the trainer's: the agents of a
    # run share an observation, actions are pushes 0..5, the next observation is the worlds'.
    f = floor.features
    rows = floor.storage[:3].reshape(3, 4, 3, 2 * f + 4)
    obs, nxt = rows[..., :f], rows[..., f + 1 : 2 * f + 1]
    assert torch.equal(obs, obs[:, :, :1].expand_as(obs))
    assert ((rows[..., f] >= 0) & (rows[..., f] < 6)).all()
    assert torch.equal(nxt[2, :, 0], floor.obs) and torch.equal(obs[1:], nxt[:2])


def test_the_collector_row_steps_env_and_policy_alone_a_batch_of_learn_every_steps(monkeypatch):
    from torchrl.collectors import Collector

    from sosrl.envs.worlds import WorldsEnv

    batches, steps = [], []
    rollout, env_step = Collector.rollout, WorldsEnv.step
    monkeypatch.setattr(Collector, "rollout", lambda self: batches.append(1) or rollout(self))
    monkeypatch.setattr(WorldsEnv, "step", lambda self, td: steps.append(1) or env_step(self, td))
    loop = collector_loop(3, 2, "cpu", compile=False)
    assert loop.name == "authors_collector" and loop.runs == 3
    for _ in range(12):
        loop.step()
    loop.close()
    # One env step of every world a call, in batches of learn_every (5): 3 batches for 12 calls.
    assert len(batches) == 3 and len(steps) == 15


@pytest.mark.slow  # builds two trainers; the slow CLI test times the rows again
def test_bench_schedule_gives_its_four_rows_per_mode_in_order():
    rows = bench_schedule(2, 2, min_time=0.02)
    assert list(rows) == [schedule_row(kind, False) for kind in SCHEDULE_ROWS]
    assert all(r.kind == "schedule" and r.runs == 2 and r.ms_per_step > 0 for r in rows.values())


@pytest.mark.slow
def test_two_trees_are_timed_each_in_a_process_running_its_own_code(tmp_path):
    import shutil

    here = Path(__file__).resolve().parents[1]
    copy = tmp_path / "copy"
    for part in ("sosrl", "configs"):  # the presets are read from the tree's configs/
        shutil.copytree(here / part, copy / part, ignore=shutil.ignore_patterns("__pycache__"))
    child = Child(copy, PRESET, 2, 2, compile=False, threads=1)
    try:
        assert Path(child.module).resolve() == (copy / "sosrl" / "__init__.py").resolve()
        assert child.time(0.05) > 0
    finally:
        child.close()
    ms = time_trees({"a": here, "b": copy}, PRESET, 2, 2, False, min_time=0.1, rounds=2)
    assert set(ms) == {"a", "b"} and all(math.isfinite(v) and v > 0 for v in ms.values())


def test_two_trees_timing_renders_with_each_trees_commit_and_their_ratio():
    from sosrl.bench.tables import markdown

    against = {
        "compiled": True,
        "runs": 100,
        "this": "/a",
        "against": "/b",
        "this_commit": "abc1234",
        "against_commit": None,
        "this_ms": 2.0,
        "against_ms": 8.0,
        "speedup": 4.0,
    }
    text = markdown({"meta": {}, "results": [], "against": against})
    assert "R = 100, compiled, in turns" in text
    assert "| this: `/a` at abc1234 | 2.00 |" in text and "| against: `/b` | 8.00 |" in text
    assert "This tree is 4.00× as fast." in text
