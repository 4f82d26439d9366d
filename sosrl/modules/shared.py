"""One dueling Q-network per run, used by every agent of its team (SPEC §1, ``shared``).

:class:`SharedDuelingQNet` maps a team's observations ``[..., R, N, F]`` to Q-values
``[..., R, N, A]`` as :class:`~sosrl.modules.dueling.BatchedDuelingQNet` does, but with one set
of weights per run (its ``core``, ``R × 1`` networks) evaluated on all N agents' observations:
a gradient step on the N agents' transitions moves the one network. Runs still share nothing.

In box-pushing every agent observes the same state (the box's sensor), so N agents of one
shared network choose the same greedy action; with ``agent_ids = M`` each agent's observation is
followed by its index one-hot in M columns (:func:`~sosrl.modules.dueling.with_agent_ids`), and
the agents may learn different pushes. :meth:`SharedDuelingQNet.deployed` gives the trained
team as ``R × N`` networks (N copies of the run's network, each fed its own index), the form
every greedy, noise and transfer test, ``networks.pt`` and ``sosrl play`` use.
"""

from __future__ import annotations

import torch
from torch import nn

from sosrl.modules.dueling import BatchedDuelingQNet, with_agent_ids


class SharedDuelingQNet(nn.Module):
    """The networks of ``core`` (``R`` runs × 1) shared by the ``n_agents`` agents of each run:
    ``[..., R, N, F]`` → ``[..., R, N, A]``.

    Args:
        core: one network per run (``n_agents == 1``); its ``agent_ids`` (M) is the width of
            the agent-index inputs, 0 for none. Its parameters are this module's.
        n_agents: N, the team that uses each network (at most M when M > 0).

    Example:
        >>> core = BatchedDuelingQNet(n_runs=4, n_agents=1, in_features=9, agent_ids=10)
        >>> shared = SharedDuelingQNet(core, n_agents=3)
        >>> shared(torch.zeros(32, 4, 3, 9)).shape
        torch.Size([32, 4, 3, 6])
        >>> shared.deployed().n_agents  # 4 × 3 networks, three copies per run
        3
    """

    def __init__(self, core: BatchedDuelingQNet, n_agents: int):
        super().__init__()
        if core.n_agents != 1:
            raise ValueError(f"a shared core holds one network per run, got {core.n_agents}")
        if n_agents < 1 or (core.agent_ids and n_agents > core.agent_ids):
            raise ValueError(
                f"n_agents must lie in [1, {core.agent_ids or 'any'}] for these networks, "
                f"got {n_agents}"
            )
        self.core = core
        self.n_agents = n_agents

    @property
    def n_runs(self) -> int:
        return self.core.n_runs

    @property
    def in_features(self) -> int:
        return self.core.in_features

    @property
    def n_actions(self) -> int:
        return self.core.n_actions

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        """Q-values ``[..., R, N, A]`` of observations ``[..., R, N, F]``, each run's N agents
        through its one network."""
        r, n, f = self.n_runs, self.n_agents, self.in_features
        if observation.shape[-3:] != (r, n, f):
            raise ValueError(
                f"expected observations [..., {r}, {n}, {f}] (runs, agents, features), "
                f"got {tuple(observation.shape)}"
            )
        inputs = with_agent_ids(observation, self.core.agent_ids)  # [..., R, N, F + M]
        # The agents become samples of their run's network: [N, ..., R, 1, F + M]. With one
        # agent this is the input an agent's own network reads, so shared trains as iql.
        q = self.core.q_values(inputs.movedim(-2, 0).unsqueeze(-2))
        return q.squeeze(-2).movedim(0, -2)

    def deployed(self) -> BatchedDuelingQNet:
        """The trained team as ``R × N`` networks, agent ``n`` of run ``r`` a copy of run
        ``r``'s network (fed index ``n`` when the network reads agent indices)."""
        runs = torch.arange(self.n_runs)
        return self.core.select(runs[:, None].expand(self.n_runs, self.n_agents))

    def extra_repr(self) -> str:
        return f"agents={self.n_agents}"
