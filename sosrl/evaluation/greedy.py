"""The greedy test (SPEC §4, quality of knowledge): one episode per world, no exploration."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torchrl.envs import EnvBase

from sosrl.envs.outcome import Outcome
from sosrl.modules.dueling import BatchedDuelingQNet


@dataclass
class GreedyResult:
    """First episode of every world under the greedy policy."""

    outcome: torch.Tensor
    """``[W]`` :class:`~sosrl.envs.outcome.Outcome` codes."""
    returns: torch.Tensor
    """``[W]`` team return."""
    length: torch.Tensor
    """``[W]`` steps."""
    poses: torch.Tensor
    """``[W, T + 1, 3]`` box poses from the start; rows after a world's end repeat its last."""

    @property
    def success(self) -> torch.Tensor:
        return self.outcome == Outcome.SUCCESS


@torch.no_grad()
def greedy_test(env: EnvBase, net: BatchedDuelingQNet, max_steps: int) -> GreedyResult:
    """Run ``net`` greedily in every world of ``env`` until each world's first episode ends.

    ``env`` has one world per network set (``batch_size = [W]``, ``net.n_runs == W``) and
    ``net.n_agents`` agents; worlds that finished keep being stepped but are not counted.
    """
    w = env.batch_size[0]
    if net.n_runs != w or net.n_agents != env.full_action_spec["agents", "action"].shape[-1]:
        raise ValueError(
            f"networks for {net.n_runs} worlds × {net.n_agents} agents do not fit this env"
        )
    td = env.reset()
    outcome = torch.zeros(w, dtype=torch.long)
    returns = torch.zeros(w)
    length = torch.zeros(w, dtype=torch.long)
    open_ = torch.ones(w, dtype=torch.bool)
    poses = [td.get(("info", "box_pose")).cpu()]
    for _ in range(max_steps):
        td.set(("agents", "action"), net(td.get(("agents", "observation"))).argmax(-1))
        nxt = env.step(td).get("next")
        done = nxt.get("done")[:, 0].cpu()
        returns += torch.where(open_, nxt.get(("agents", "reward"))[:, 0, 0].float().cpu(), 0.0)
        length += open_.long()
        ended = open_ & done
        outcome[ended] = nxt.get(("info", "outcome")).cpu()[ended]
        pose = nxt.get(("info", "box_pose")).cpu()
        poses.append(torch.where(open_[:, None], pose, poses[-1]))
        open_ &= ~done
        if not open_.any():
            break
        td = nxt
    return GreedyResult(outcome, returns, length, torch.stack(poses, 1))
