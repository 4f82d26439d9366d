"""The envs' own partial reset after a step equals TorchRL's generic one, on every task."""

import pytest
import torch
from torchrl.envs import EnvBase

from sosrl.envs import BoxPushingConfig, BoxPushingEnv
from sosrl.envs.self_assembly import SelfAssemblyConfig, SelfAssemblyEnv


def _stock_step_and_maybe_reset(env, td):
    out = env.step(td)
    return out, EnvBase.maybe_reset(env, env._step_mdp(out))


def _pair(make):
    return make(), make()


@pytest.mark.parametrize(
    "make",
    [
        lambda: BoxPushingEnv(16, 3, BoxPushingConfig(max_steps=7), seed=2),
        lambda: SelfAssemblyEnv(12, 2, SelfAssemblyConfig(max_steps=6), seed=4),
        lambda: SelfAssemblyEnv(6, 2, SelfAssemblyConfig(max_steps=5), backend="pymunk", seed=4),
    ],
    ids=["box_pushing", "self_assembly_twin", "self_assembly_pymunk"],
)
def test_maybe_reset_equals_torchrl_generic_partial_reset(make):
    ours, stock = _pair(make)
    td_ours, td_stock = ours.reset(), stock.reset()
    gen = torch.Generator().manual_seed(0)
    resets = 0
    for _ in range(40):
        action = torch.randint(6, td_ours["agents", "region"].shape, generator=gen)
        for td in (td_ours, td_stock):
            td["agents", "action"] = action.clone()
            td["policy_output"] = action.float()  # an entry the env does not produce
        out_ours, td_ours = ours.step_and_maybe_reset(td_ours)
        out_stock, td_stock = _stock_step_and_maybe_reset(stock, td_stock)
        resets += int(out_ours["next", "done"].sum())
        assert (out_ours == out_stock).all()
        assert set(td_ours.keys(True, True)) == set(td_stock.keys(True, True))
        assert (td_ours == td_stock).all()
        assert not td_ours["done"].any()  # every finished world starts afresh
    assert resets >= 10  # the comparison did cover partial resets
