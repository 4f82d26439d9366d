"""The lists of test batches (``transfer_batches``, ``greedy_batch``, each stock hook's
``batches``) are what the tests play, batch by batch: the estimate prices tests from them."""

from __future__ import annotations

import pytest

import sosrl.rollouts.protocol as protocol
import sosrl.rollouts.transfer as transfer
from sosrl.envs.registry import make_env
from sosrl.experiment import load_config
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.rollouts.protocol import greedy_batch, transfer_batches, transfer_tests
from sosrl.rundir.evaluate import EvalConfig, sets_to_test
from sosrl.trainers.hooks import GreedyScoreHook, HookContext, TransferHook

FEATURES = 9  # box-pushing's observation width


@pytest.fixture
def played(monkeypatch):
    """Every batch played from now on: its worlds, agents, time limit, step cap and noise."""
    calls: list[list] = []
    make_env, play, greedy_test = transfer.make_env, transfer.play, protocol.greedy_test

    def make(task, worlds, agents, env_cfg, **kwargs):
        calls.append([worlds, agents, env_cfg.max_steps])
        return make_env(task, worlds, agents, env_cfg, **kwargs)

    def playing(env, net, max_steps, noise=0.0, *args, **kwargs):
        calls[-1] += [max_steps, float(noise)]
        return play(env, net, max_steps, noise, *args, **kwargs)

    def greedy(env, net, max_steps):
        calls[-1] += [max_steps, 0.0]
        return greedy_test(env, net, max_steps)

    monkeypatch.setattr(transfer, "make_env", make)
    monkeypatch.setattr(protocol, "make_env", make)
    monkeypatch.setattr(transfer, "play", playing)
    monkeypatch.setattr(protocol, "greedy_test", greedy)
    return calls


def rows(batches) -> list[list]:
    return [[b.worlds, b.n_test, b.env_config.max_steps, b.max_steps, b.noise] for b in batches]


def test_transfer_tests_play_the_batches_listed_in_order(monkeypatch, played):
    cfg = load_config("box_pushing", ["n_agents=2", "train.runs=3", "env.max_steps=20"])
    net = BatchedDuelingQNet(3, 2, FEATURES, (16,), seeds=range(3))
    per_network = sum(p[0].numel() for p in net.parameters())
    # Two sets a batch at #Ts = 2 with 4 episodes: three sets split into batches of 2 and 1.
    monkeypatch.setattr(transfer, "MAX_DEPLOYED_PARAMETERS", per_network * 2 * 4 * 2)
    listed = list(transfer_batches(cfg, net, 3, [1, 2], [0.0, 0.3], 4, max_steps=12))
    results = list(transfer_tests(cfg, net, [0, 1, 2], [1, 2], [0.0, 0.3], 4, max_steps=12))
    assert played == rows(listed)
    assert [(b.noise, b.n_test, b.first, b.stop) for b in listed if b.n_test == 2] == [
        (0.0, 2, 0, 2), (0.0, 2, 2, 3), (0.3, 2, 0, 2), (0.3, 2, 2, 3),
    ]  # fmt: skip
    assert [(r.noise, r.tested, len(r.set_scores)) for r in results] == [
        (0.0, 1, 3), (0.0, 2, 3), (0.3, 1, 3), (0.3, 2, 3),
    ]  # fmt: skip


def test_a_setting_plays_the_same_alone_or_among_others():
    cfg = load_config("box_pushing", ["n_agents=2", "train.runs=3", "env.max_steps=20"])
    net = BatchedDuelingQNet(3, 2, FEATURES, (16,), seeds=range(3))
    whole = list(transfer_tests(cfg, net, [0, 1, 2], [2], [0.3], 4, seed=5))
    alone = transfer.transfer_test("box_pushing", cfg.env, net, [0, 1, 2], 2, 4, 0.3, 20, seed=5)
    assert whole[0].set_scores == alone.set_scores


def test_the_greedy_test_and_the_stock_hooks_play_their_batches(played):
    cfg = load_config(
        "self_assembly",  # every run's networks are tested (no greedy success needed)
        ["n_agents=2", "train.runs=2", "env.max_steps=6", "train.greedy_max_steps=5"],
    )
    net = BatchedDuelingQNet(2, 2, _features(cfg), cfg.train.hidden, seeds=range(2))
    (greedy,) = GreedyScoreHook().batches(cfg, net)
    assert rows([greedy]) == [[2, 2, 5, 5, 0.0]] and greedy == greedy_batch(cfg)
    ctx = HookContext(cfg, net, env_steps=0, episodes=0, final=False)
    GreedyScoreHook()(ctx)
    assert played == rows([greedy])
    played.clear()
    hook = TransferHook([1, 3], noise=0.2, sets=1, episodes=3)
    hook(ctx)
    assert played == rows(hook.batches(cfg, net))
    assert [b.n_test for b in hook.batches(cfg, net)] == [2, 1, 3]


def test_an_evaluation_tests_at_most_its_sets():
    assert sets_to_test(EvalConfig(sets=10), 48) == 10
    assert sets_to_test(EvalConfig(sets=10), 4) == 4
    assert sets_to_test(EvalConfig(sets=10, select="best"), 48) == 48  # all ranked


def _features(cfg) -> int:
    env = make_env(cfg.task, 1, cfg.n_agents, cfg.env)
    return int(env.observation_spec["agents", "observation"].shape[-1])


def test_a_batch_counts_its_worlds():
    b = transfer.TransferBatch(0.1, 3, None, 10, first=2, stop=5, episodes=4)
    assert b.worlds == 12 and b.setting == (0.1, 3)
    with pytest.raises(ValueError, match="episodes and n_test"):
        transfer.setting_batches(None, 10, BatchedDuelingQNet(1, 1, 4, (4,)), 2, 0, 4, 0.1)
