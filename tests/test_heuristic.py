import pytest
import torch

from sosrl.envs import BoxPushingConfig, BoxPushingEnv, Outcome
from sosrl.envs.box_pushing.heuristic import HeuristicPolicy, heuristic_actions


@pytest.mark.parametrize("n_agents", range(2, 11))
def test_scripted_team_reaches_the_goal_within_500_steps(n_agents):
    env = BoxPushingEnv(2, n_agents, seed=0)
    td = env.rollout(500, HeuristicPolicy(env.config, n_agents))
    last = td[:, -1]
    assert (last["next", "info", "outcome"] == Outcome.SUCCESS).all()
    assert td.shape[1] < 500
    # Its pushes never touch a wall or the obstacle on the way.
    assert (td["next", "info", "reward_collision"] == 0).all()


def test_pairs_cancel_unwanted_motion():
    pose = torch.tensor([[130.0, 240.0, 1.5707963]])
    a = heuristic_actions(pose, torch.zeros(1, dtype=torch.long), 4, lane_y=355.0)
    assert sorted(a[0].tolist()) == [1, 1, 4, 4]  # two pairs turning clockwise in place


def test_needs_two_agents():
    with pytest.raises(ValueError, match="n_agents >= 2"):
        HeuristicPolicy(BoxPushingConfig(), 1)
