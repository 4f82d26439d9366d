"""Test episodes of trained teams, all worlds at once (SPEC §4).

:func:`play` runs one episode in every world of a batched env with a deployed team: greedy
actions, except that with ``noise = p`` each agent at every step takes a uniform random action
instead with probability ``p`` (the paper's noise-injected test). The greedy test is ``p = 0``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase

from sosrl.envs.step import Outcome
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.modules.policy import greedy_actions


@dataclass
class EpisodeResult:
    """The first episode of every world."""

    outcome: torch.Tensor
    """``[W]`` :class:`~sosrl.envs.step.Outcome` codes."""
    returns: torch.Tensor
    """``[W]`` team return."""
    goal_reward: torch.Tensor
    """``[W]`` the goal term received at the episode's end (weighted, as in the reward)."""
    length: torch.Tensor
    """``[W]`` steps."""
    poses: torch.Tensor
    """``[W, T + 1, 3]`` box poses from the start; rows after a world's end repeat its last."""

    @property
    def success(self) -> torch.Tensor:
        return self.outcome == Outcome.SUCCESS


def noisy_actions(
    greedy: torch.Tensor, noise: float, n_actions: int, generator: torch.Generator
) -> torch.Tensor:
    """Each entry of ``greedy`` replaced, with probability ``noise``, by a uniform random action
    (which may equal the greedy one). Draws on the CPU generator, so results do not depend on
    the device."""
    flip = torch.rand(greedy.shape, generator=generator) < noise
    random = torch.randint(n_actions, greedy.shape, generator=generator)
    return torch.where(flip.to(greedy.device), random.to(greedy.device), greedy)


@torch.no_grad()
def play(
    env: EnvBase,
    net: BatchedDuelingQNet,
    max_steps: int,
    noise: float = 0.0,
    generator: torch.Generator | None = None,
    on_step: Callable[[EnvBase, int, TensorDictBase], None] | None = None,
) -> EpisodeResult:
    """Run ``net`` in every world of ``env`` until each world's first episode ends.

    Args:
        env: ``W`` worlds (``batch_size = [W]``) of ``net.n_agents`` agents.
        net: one network per (world, agent), ``net.n_runs == W`` (see
            :meth:`~sosrl.modules.BatchedDuelingQNet.select` to deploy trained networks).
        max_steps: an upper bound on the episode length (the env truncates before).
        noise: probability p that an agent takes a uniform random action instead of its greedy
            one, independently per agent and step.
        generator: draws the noise (CPU); required when ``noise > 0``.
        on_step: called with the env, the step count and the step's data (``next``: its
            reward terms and outcome under ``info``) after the reset (0, the reset's data) and
            after every step while some world's episode is open (a recorder draws there).

    Worlds that finished keep being stepped but are no longer counted.
    """
    w = env.batch_size[0]
    n = env.full_action_spec["agents", "action"].shape[-1]
    n_actions = int(env.full_action_spec["agents", "action"].space.n)
    if net.n_runs != w or net.n_agents != n:
        raise ValueError(
            f"networks for {net.n_runs} worlds × {net.n_agents} agents do not fit "
            f"an env of {w} worlds × {n} agents"
        )
    if not 0.0 <= noise <= 1.0:
        raise ValueError(f"noise must lie in [0, 1], got {noise}")
    if noise > 0 and generator is None:
        raise ValueError("noise > 0 needs a generator")
    td = env.reset()
    outcome = torch.zeros(w, dtype=torch.long)
    returns, goal = torch.zeros(w), torch.zeros(w)
    length = torch.zeros(w, dtype=torch.long)
    open_ = torch.ones(w, dtype=torch.bool)
    poses = [td.get(("info", "box_pose")).cpu()]
    if on_step is not None:
        on_step(env, 0, td)
    for step in range(1, max_steps + 1):
        action = greedy_actions(net, td.get(("agents", "observation")))
        if noise > 0:
            action = noisy_actions(action, noise, n_actions, generator)
        td.set(("agents", "action"), action)
        nxt = env.step(td).get("next")
        done = nxt.get("done")[:, 0].cpu()
        reward = nxt.get(("agents", "reward"))[:, 0, 0].float().cpu()
        returns += torch.where(open_, reward, 0.0)
        length += open_.long()
        ended = open_ & done
        outcome[ended] = nxt.get(("info", "outcome")).cpu()[ended]
        goal[ended] = nxt.get(("info", "reward_goal")).float().cpu()[ended]
        pose = nxt.get(("info", "box_pose")).cpu()
        poses.append(torch.where(open_[:, None], pose, poses[-1]))
        open_ &= ~done
        if on_step is not None:
            on_step(env, step, nxt)
        if not open_.any():
            break
        td = nxt
    return EpisodeResult(outcome, returns, goal, length, torch.stack(poses, 1))


def greedy_test(env: EnvBase, net: BatchedDuelingQNet, max_steps: int) -> EpisodeResult:
    """The greedy test (SPEC §4, quality of knowledge): :func:`play` without noise."""
    return play(env, net, max_steps)
