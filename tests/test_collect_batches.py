"""The collector's batches of the env steps between two updates (sosrl.trainers.batches): a
training is the same, to the bit, whether the collector collects one env step a batch or
``learn_every``."""

from __future__ import annotations

import pytest
from helpers import EASY_LAYOUT, assert_same_training

from sosrl.experiment import load_config
from sosrl.trainers import compact
from sosrl.trainers.batches import steps_per_batch
from sosrl.trainers.checkpoint import save_checkpoint
from sosrl.trainers.learner import build_learner
from sosrl.trainers.loop import step_learner, train

SMALL = [
    *EASY_LAYOUT,
    "env.max_steps=30",
    "train.runs=3",
    "train.batch_size=8",
    "train.learning_starts=12",
    "train.eps_steps=60",
    "train.target_update=2",
]
"""The authors' schedule (an update every 5th env step, the target copied every 2nd update),
scaled down to a training of a few hundred env steps."""

ONE_A_BATCH = "train.log_every=7"
"""A TensorBoard period that 5 does not divide: the collector collects one env step a batch
(``log_every`` changes nothing a training computes)."""


def _config(*overrides: str):
    return load_config("box_pushing_authors", [*SMALL, *overrides])


def test_the_authors_schedule_collects_the_env_steps_between_two_updates_in_one_batch():
    assert steps_per_batch(_config().train) == 5
    assert steps_per_batch(_config(ONE_A_BATCH).train) == 1
    assert steps_per_batch(load_config("box_pushing").train) == 1  # an update every env step
    learner = build_learner(_config())
    step_learner(learner)
    assert learner.pending.batch.shape == (3, 5) and learner.pending.applied == 1
    learner.collector.shutdown()
    with pytest.raises(ValueError, match=r"collect=3.*train\.learn_every \(5\)"):
        build_learner(_config(), collect=3)


def test_the_collector_acts_steps_and_batches_on_the_envs_device_without_a_cast():
    # Were the policy's device left unnamed, TorchRL's collector would copy its carrier to
    # the env's device before every env step, everything already being there.
    learner = build_learner(_config())
    step_learner(learner)
    collector, device = learner.collector, learner.collector.env.device
    assert collector.policy_device == collector.env_device == collector.storing_device == device
    assert learner.pending.batch.device == device
    # It acts with the learner's own policy, not a copy moved to the device: the trainer
    # anneals, counts and checkpoints that policy's exploration.
    assert collector.policy is learner.policy
    tensors = [*learner.policy.parameters(), *learner.policy.buffers()]
    assert tensors and all(t.device == device for t in tensors)
    learner.collector.shutdown()


@pytest.mark.parametrize(
    "budget",
    [
        # An env-step budget that ends inside a batch.
        ["train.episodes=1000", "train.env_steps=123"],
        # 8 episodes a run; the finished runs dropped at a look every 5 env steps (at 140, 170).
        pytest.param(["train.episodes=8", "train.drop_finished=0.9"], marks=pytest.mark.slow),
        # The same with evaluation hooks every 3 episodes, called between a batch's steps.
        pytest.param(
            ["train.episodes=8", "train.drop_finished=0.9", "train.eval_every=3"],
            marks=pytest.mark.slow,
        ),
    ],
    ids=["env-steps", "episodes-and-drops", "hooks"],
)
def test_a_training_is_the_same_with_one_env_step_a_batch_or_five(monkeypatch, budget):
    monkeypatch.setattr(compact, "CHECK_EVERY", 5)
    five, one = train(_config(*budget)), train(_config(*budget, ONE_A_BATCH))
    assert_same_training(five, one)
    assert five.episodes.count.sum() > 0


def test_kill_and_resume_between_two_batches_gives_the_uninterrupted_result(tmp_path):
    cfg = _config("train.episodes=1000", "train.env_steps=90")
    whole = train(cfg)
    learner = build_learner(cfg)
    for _ in range(40):  # a checkpoint at env step 40, between two batches of 5
        step_learner(learner)
    assert learner.pending.done and learner.explore.calls == 1 + 40  # the collector's probe
    path = save_checkpoint(learner, tmp_path / "checkpoint.pt")
    learner.collector.shutdown()
    resumed = train(cfg, checkpoint=path, resume=True)
    assert_same_training(whole, resumed)


def test_epsilon_anneals_once_an_env_step_past_the_warm_up_inside_a_batch():
    cfg = _config("train.episodes=1000")
    learner = build_learner(cfg)
    seen = []
    for _ in range(20):
        step_learner(learner)
        seen.append(float(learner.explore.eps))
    learner.collector.shutdown()
    # After each batch's last step, ε has annealed once for each env step t > 12 so far.
    delta = (1.0 - cfg.train.eps_end) / 60
    for t in (5, 10, 15, 20):
        assert seen[t - 1] == pytest.approx(1.0 - delta * max(0, t - 12), abs=1e-6), t
