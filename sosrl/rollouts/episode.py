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
    greedy: torch.Tensor,
    noise: float,
    n_actions: int,
    generator: torch.Generator,
    rows: torch.Tensor | None = None,
    worlds: int | None = None,
) -> torch.Tensor:
    """Each entry of ``greedy`` replaced, with probability ``noise``, by a uniform random action
    (which may equal the greedy one). Draws on the CPU generator, so results do not depend on
    the device.

    ``rows`` (``[K]``, with ``worlds``): ``greedy`` ``[K, ...]`` are those rows of a batch of
    ``worlds`` rows; the draws are made for the whole batch and these rows taken, so that each
    row gets what it would get in the whole batch (a test that stops stepping its finished
    worlds draws as one that steps them all)."""
    shape = greedy.shape if rows is None else (worlds, *greedy.shape[1:])
    flip = torch.rand(shape, generator=generator) < noise
    random = torch.randint(n_actions, shape, generator=generator)
    if rows is not None:
        flip, random = flip[rows], random[rows]
    return torch.where(flip.to(greedy.device), random.to(greedy.device), greedy)


COMPACT_FROM = 64
"""Worlds an env must hold for :func:`play` to copy its open worlds into a smaller one."""


@torch.no_grad()
def play(
    env: EnvBase,
    net: BatchedDuelingQNet,
    max_steps: int,
    noise: float = 0.0,
    generator: torch.Generator | None = None,
    on_step: Callable[[EnvBase, int, TensorDictBase], None] | None = None,
    compact: bool = True,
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
        compact: stop stepping the worlds whose episode has ended (below).

    With ``compact``, once at most half of the worlds stepped are still in their episode, the
    open ones are copied into an env of their own
    (:meth:`~sosrl.envs.worlds.WorldsEnv.select_worlds`, with their networks) and the finished
    ones no longer stepped: every world's episode is the same as if all were stepped to the
    end, noise included (its draws are made for all ``W`` worlds). Not with ``on_step`` (a
    recorder draws worlds of ``env``), an env of fewer than :data:`COMPACT_FROM` worlds, or one
    whose worlds cannot be copied exactly (pymunk's).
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
    tally = _Tally.start(td.get(("info", "box_pose")).cpu())
    if on_step is not None:
        on_step(env, 0, td)
    compacting = compact and on_step is None and getattr(env, "selectable", False)
    stepped = torch.arange(w)  # which of the W worlds each world of `env` is
    head = net.folded_head()  # the networks do not change during a test: folded once
    for step in range(1, max_steps + 1):
        action = greedy_actions(net, td.get(("agents", "observation")), head)
        if noise > 0:
            action = noisy_actions(action, noise, n_actions, generator, stepped, w)
        td.set(("agents", "action"), action)
        nxt = env.step(td).get("next")
        still = tally.add(stepped, nxt)
        if on_step is not None:
            on_step(env, step, nxt)
        if not tally.open.any():
            break
        td = nxt
        if compacting and len(stepped) >= COMPACT_FROM and 2 * int(still.sum()) <= len(stepped):
            keep = still.nonzero().reshape(-1)  # the open worlds, as rows of `env`
            env = env.select_worlds(keep)
            net = net.select(keep[:, None] * n + torch.arange(n))
            head, td, stepped = net.folded_head(), td[keep.to(td.device)], stepped[keep]
    return tally.result()


@dataclass
class _Tally:
    """What :func:`play` records of every world's first episode, ``[W]`` each (CPU)."""

    outcome: torch.Tensor
    returns: torch.Tensor
    goal: torch.Tensor
    length: torch.Tensor
    open: torch.Tensor
    poses: list[torch.Tensor]

    @classmethod
    def start(cls, pose: torch.Tensor) -> _Tally:
        w = pose.shape[0]
        zeros, counts = torch.zeros(w), torch.zeros(w, dtype=torch.long)
        every = torch.ones(w, dtype=torch.bool)
        return cls(counts, zeros, zeros.clone(), counts.clone(), every, [pose])

    def add(self, stepped: torch.Tensor, nxt: TensorDictBase) -> torch.Tensor:
        """Count the step ``nxt`` of the worlds ``stepped`` ``[K]`` (those whose episode
        ended before are not counted); returns which of them are still open ``[K]``."""
        done = nxt.get("done")[:, 0].cpu()
        reward = nxt.get(("agents", "reward"))[:, 0, 0].float().cpu()
        was_open = self.open[stepped]
        self.returns[stepped] += torch.where(was_open, reward, 0.0)
        self.length[stepped] += was_open.long()
        ended = was_open & done
        self.outcome[stepped[ended]] = nxt.get(("info", "outcome")).cpu()[ended]
        self.goal[stepped[ended]] = nxt.get(("info", "reward_goal")).float().cpu()[ended]
        pose = self.poses[-1].clone()  # a finished world's last pose, repeated
        now = nxt.get(("info", "box_pose")).cpu()
        pose[stepped] = torch.where(was_open[:, None], now, pose[stepped])
        self.poses.append(pose)
        still = was_open & ~done
        self.open[stepped] = still
        return still

    def result(self) -> EpisodeResult:
        poses = torch.stack(self.poses, 1)
        return EpisodeResult(self.outcome, self.returns, self.goal, self.length, poses)


def greedy_test(env: EnvBase, net: BatchedDuelingQNet, max_steps: int) -> EpisodeResult:
    """The greedy test (SPEC §4, quality of knowledge): :func:`play` without noise."""
    return play(env, net, max_steps)
