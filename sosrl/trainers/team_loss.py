"""The team TD loss of value decomposition (SPEC §1 "Learners": ``vdn`` and ``qmix``).

A run's agents are trained on one TD error of the team value: with the agents' chosen-action
values ``Q_i(s_i, a_i)`` mixed into ``Q_tot`` (VDN: their sum; QMIX: a monotonic mixer of the
state, :mod:`~sosrl.modules.mixers`), the target is ``y = r + γ(1 − terminated)·Q̄_tot(s')``,
where ``Q̄_tot`` mixes each agent's ``max_a Q̄_i(s'_i, a)`` with the target networks (the target
mixer for QMIX). ``r`` is the team reward itself, the one value every agent receives, not N
times it. The loss is ``(Q_tot − y)²`` (or Huber) per sample and run.

:class:`TeamQLoss` is TorchRL's ``QMixerLoss`` — its target copies of the agent networks and the
mixer, its TD(0) estimator, ``HardUpdate`` — with the loss left per sample rather than reduced to
one mean over every run (see :mod:`~sosrl.modules.mixers` for why). :func:`unpack_team`
reads a mini-batch whose rows are the same env steps for all agents of a run (the sampler's
``same_rows``) as the TensorDict it reads.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictModuleBase
from torchrl.objectives import QMixerLoss, ValueEstimators
from torchrl.objectives.utils import distance_loss

from sosrl.torchrl_compat import tensordict_unchecked
from sosrl.trainers.replay import unpack_transitions

STATE = "state"
"""The key of a team transition's global state ``[..., R, S]`` (and ``("next", "state")``)."""


class TeamQLoss(QMixerLoss):
    """``QMixerLoss`` whose ``"loss"`` is ``[B, R]``, one squared team TD error per sample and
    run, unreduced: the trainer averages it over each run's own mini-batch.

    Args:
        local_value_network: writes ``("agents", "action_value")`` ``[B, R, N, A]`` and
            ``("agents", "chosen_action_value")`` ``[B, R, N, 1]`` (``max_a Q``) from
            ``("agents", "observation")``.
        mixer: a TensorDict module from ``("agents", "chosen_action_value")`` (and ``"state"``)
            to ``"chosen_action_value"`` ``[B, R, 1]``.
        gamma: the discount of the TD(0) target.
        loss_function: ``"l2"`` or ``"smooth_l1"``.
    """

    def __init__(
        self,
        local_value_network: TensorDictModuleBase,
        mixer: TensorDictModule,
        *,
        gamma: float,
        loss_function: str = "l2",
    ):
        super().__init__(
            local_value_network,
            mixer,
            loss_function=loss_function,
            delay_value=True,
            action_space="categorical",
        )
        self.make_value_estimator(ValueEstimators.TD0, gamma=gamma)

    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        td = tensordict.clone(False)
        with self.local_value_network_params.to_module(
            self.local_value_network, preserve_module_state=False
        ):
            self.local_value_network(td)
        action = tensordict.get(self.tensor_keys.action)  # [B, R, N]
        values = td.get(self.tensor_keys.action_value)  # [B, R, N, A]
        chosen = torch.gather(values, -1, index=action.unsqueeze(-1))  # [B, R, N, 1]
        td.set(self.tensor_keys.local_value, chosen)
        with self.mixer_network_params.to_module(self.mixer_network, preserve_module_state=False):
            self.mixer_network(td)
        team = td.get(self.tensor_keys.global_value).squeeze(-1)  # [B, R]
        target = self.value_estimator.value_estimate(
            td, target_params=self._cached_target_params
        ).squeeze(-1)
        loss = distance_loss(team, target, self.loss_function)
        return tensordict_unchecked({"loss": loss}, loss.shape, loss.device)


def unpack_team(rows: torch.Tensor) -> TensorDict:
    """A team mini-batch ``[B, R, N, 2F + 4]`` (every agent of a run at the same env steps) as
    the TensorDict of batch ``[B, R]`` that :class:`TeamQLoss` reads.

    The agents' entries are those of :func:`~sosrl.trainers.replay.unpack_transitions` under
    ``"agents"`` ``[B, R, N]``; the team's reward, done and terminated flags ``[B, R, 1]`` and its
    state ``[B, R, F]`` (the observation every agent shares: agent 0's, SPEC §1) are read from
    agent 0's row, as are those of ``"next"``.
    """
    per_agent = unpack_transitions(rows)  # batch [B, R, N]
    first = unpack_transitions(rows[..., 0, :])  # agent 0's transitions, batch [B, R]
    new = tensordict_unchecked
    batch, device = rows.shape[:-2], rows.device
    next_first = first.get(("next", "agents"))
    team_next = {
        "agents": per_agent.get(("next", "agents")),
        STATE: next_first.get("observation"),
        **{k: next_first.get(k) for k in ("reward", "done", "terminated")},
    }
    agents = per_agent.get("agents")
    state = first.get(("agents", "observation"))
    return new(
        {"agents": agents, STATE: state, "next": new(team_next, batch, device)}, batch, device
    )
