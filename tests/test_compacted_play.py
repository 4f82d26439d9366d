"""Test episodes that stop stepping their finished worlds: the same episodes as stepping all.

:func:`~sosrl.rollouts.episode.play` copies its open worlds into a smaller env once half have
finished (:meth:`~sosrl.envs.worlds.WorldsEnv.select_worlds`) and folds the networks' dueling
head once; neither may change any world's episode, noise draws included.
"""

from __future__ import annotations

import pytest
import torch

from sosrl.envs.registry import make_env
from sosrl.experiment import load_config
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.rollouts.episode import play

TASKS = [("box_pushing_authors", "box_pushing"), ("self_assembly", "self_assembly")]


def _env(preset: str, task: str, worlds: int, agents: int, **kw):
    return make_env(task, worlds, agents, load_config(preset).env, seed=3, **kw)


def _random_actions(generator: torch.Generator, worlds: int, agents: int) -> torch.Tensor:
    return torch.randint(6, (worlds, agents), generator=generator)


@pytest.mark.parametrize("preset, task", TASKS)
def test_selected_worlds_step_exactly_as_they_would_have_in_the_whole_env(preset, task):
    env = _env(preset, task, 6, 3)
    gen = torch.Generator().manual_seed(0)
    td = env.reset()
    for _ in range(5):  # some worlds past a reset, each at its own count of resets
        td.set(("agents", "action"), _random_actions(gen, 6, 3))
        td = env.step_and_maybe_reset(td)[1]
    rows = torch.tensor([4, 1, 5])
    copy, copy_td = env.select_worlds(rows), td[rows]
    assert copy.batch_size == torch.Size([3]) and copy.n_agents == 3
    keys = [("agents", "observation"), ("agents", "reward"), ("info", "box_pose"), "done"]
    for _ in range(40):  # resets included: their regions come from each world's own stream
        actions = _random_actions(gen, 6, 3)
        td.set(("agents", "action"), actions)
        copy_td.set(("agents", "action"), actions[rows])
        out, td = env.step_and_maybe_reset(td)
        copy_out, copy_td = copy.step_and_maybe_reset(copy_td)
        for key in keys:
            assert torch.equal(out["next", key][rows], copy_out["next", key]), key
        assert torch.equal(td["agents", "region"][rows], copy_td["agents", "region"])


def test_pymunk_worlds_are_not_copied():
    cfg = load_config("self_assembly").env
    env = make_env("self_assembly", 2, 2, cfg.__class__(**{**vars(cfg), "backend": "pymunk"}))
    assert not env.selectable
    with pytest.raises(ValueError, match="cannot be copied exactly"):
        env.select_worlds(torch.tensor([0]))


def test_a_folded_head_gives_the_networks_own_q_values():
    net = BatchedDuelingQNet(7, 3, 9, (16,), 6)
    head = net.folded_head()
    for shape in ((7, 3, 9), (5, 7, 3, 9)):  # one observation a network, and a batch
        obs = torch.rand(shape)
        with torch.no_grad():
            assert torch.equal(net(obs, head), net(obs))
    with pytest.raises(ValueError, match="no autograd graph"):
        net(torch.rand(7, 3, 9), head)  # the weights require grad here: the fold would not


@pytest.mark.parametrize("preset, task", TASKS)
@pytest.mark.parametrize("noise", [0.0, 0.3])
def test_dropping_finished_worlds_plays_the_same_episodes(preset, task, noise, monkeypatch):
    worlds, agents = 96, 3  # above COMPACT_FROM: the open half is copied once
    one = _env(preset, task, 1, 1)
    features = one.observation_spec["agents", "observation"].shape[-1]
    net = BatchedDuelingQNet(worlds, agents, features, (16,), 6)
    results, draws_after, copies = [], [], []
    select = type(one).select_worlds

    def counted(self, rows):
        copies.append(len(rows))
        return select(self, rows)

    monkeypatch.setattr(type(one), "select_worlds", counted)
    for compact in (True, False):  # compacting, and stepping every world to the end
        gen = torch.Generator().manual_seed(5)
        env = _env(preset, task, worlds, agents)
        results.append(play(env, net, 201, noise, gen, compact=compact))
        draws_after.append(torch.rand(3, generator=gen))
    assert copies and all(2 * c <= worlds for c in copies)  # it copied at most half
    compacted, whole = results
    for field in ("outcome", "returns", "goal_reward", "length", "poses"):
        assert torch.equal(getattr(compacted, field), getattr(whole, field)), field
    assert torch.equal(*draws_after)  # as many noise draws: the generator goes on alike
