"""What each learner of SPEC §1 "Learners" (``train.learner``) trains, and how it is scored.

Every learner runs R independent runs in one training, on the same collector, exploration and
per-(run, agent) replay memories; they differ in four things, each chosen here:

=========  ===============================  ===================  ==================  ==========
learner    networks trained                 loss                 mini-batch rows     loss kept
=========  ===============================  ===================  ==================  ==========
``iql``    one per agent (``R × N``)        each agent's own TD  each agent's own    per agent
``vdn``    one per agent                    team TD of Σ_i Q_i   the same for a run  per run
``qmix``   one per agent, a mixer per run   team TD of mixed Q   the same for a run  per run
``shared`` one per run (``R × 1``)          every agent's TD     each agent's own    per run
=========  ===============================  ===================  ==================  ==========

A training holds the parameters in :attr:`Networks.params` (what the optimizer steps, the final
networks are copied from and a checkpoint saves) and acts and learns through
:attr:`Networks.team` (``[..., R, N, F]`` → ``[..., R, N, A]``). :func:`deployed` turns trained
parameters into the ``R × N`` agent networks that every test, ``networks.pt`` and ``sosrl play``
use: for ``vdn`` and ``qmix`` the agent networks without the mixer (decentralised execution),
for ``shared`` N copies of the run's network.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.envs import EnvBase
from torchrl.modules import QValueActor
from torchrl.modules.models.multiagent import VDNMixer
from torchrl.objectives import LossModule

from sosrl.experiment import TrainConfig
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.modules.mixers import PerRunQMixer
from sosrl.modules.policy import CHOSEN_ACTION_VALUE, q_net_for_env
from sosrl.modules.shared import SharedDuelingQNet
from sosrl.trainers.components import batch_mean, loss_value_network, make_loss
from sosrl.trainers.replay import unpack_transitions
from sosrl.trainers.team_loss import STATE, TeamQLoss, unpack_team

TEAM_LEARNERS = ("vdn", "qmix")
"""The learners trained on one team TD error per run (value decomposition)."""


@dataclass
class Networks:
    """A training's Q-networks: the parameters and the module the team acts through."""

    params: BatchedDuelingQNet
    """``R × N`` networks, or ``R × 1`` for ``shared``."""
    team: nn.Module
    """Q-values ``[..., R, N, A]`` of the team's observations ``[..., R, N, F]``: ``params``
    itself, or a :class:`~sosrl.modules.shared.SharedDuelingQNet` around it."""


def make_networks(env: EnvBase, tc: TrainConfig, seeds: Sequence[int]) -> Networks:
    """The learner's networks for ``env`` (sizes from its specs), run ``r``'s from ``seeds[r]``.

    A ``shared`` run's one network is drawn from its seed as a one-agent ``iql`` run's is, so
    with one agent and no agent indices the two start alike.
    """
    net = q_net_for_env(env, tc.hidden, seeds=seeds, init=tc.init)
    if tc.learner != "shared":
        return Networks(net, net)
    core = BatchedDuelingQNet(  # the sizes of the env's networks, one per run
        net.n_runs,
        1,
        net.in_features,
        net.hidden,
        net.n_actions,
        seeds=seeds,
        device=net.weights[0].device,
        dtype=net.weights[0].dtype,
        init=tc.init,
        agent_ids=tc.agent_ids,
    )
    return Networks(core, SharedDuelingQNet(core, net.n_agents))


def make_learner_loss(
    actor: QValueActor, networks: Networks, tc: TrainConfig, seeds: Sequence[int]
) -> LossModule:
    """The loss of ``tc.learner``: ``DQNLoss`` per agent (``iql``, ``shared``), or the team's
    :class:`~sosrl.trainers.team_loss.TeamQLoss` with TorchRL's ``VDNMixer`` (``vdn``) or a
    :class:`~sosrl.modules.mixers.PerRunQMixer` of the shared observation (``qmix``)."""
    if tc.learner not in TEAM_LEARNERS:
        return make_loss(actor, tc)
    net = networks.params
    team_value = "chosen_action_value"
    if tc.learner == "vdn":
        mixer = TensorDictModule(
            VDNMixer(net.n_agents, net.weights[0].device),
            in_keys=[CHOSEN_ACTION_VALUE],
            out_keys=[team_value],
        )
    else:
        qmixer = PerRunQMixer(
            net.n_runs,
            net.n_agents,
            net.in_features,  # the state: the observation every agent shares (SPEC §1)
            tc.mixing_embed,
            seeds=seeds,
            device=net.weights[0].device,
            dtype=net.weights[0].dtype,
        )
        mixer = TensorDictModule(
            qmixer, in_keys=[CHOSEN_ACTION_VALUE, STATE], out_keys=[team_value]
        )
    local = loss_value_network(actor, double_dqn=False)
    return TeamQLoss(local, mixer, gamma=tc.gamma, loss_function=tc.loss)


def trained_parameters(networks: Networks, loss: LossModule) -> list[nn.Parameter]:
    """Everything the optimizer steps: the networks' parameters and a QMIX mixer's."""
    params = [*networks.params.parameters()]
    mixer = getattr(loss, "mixer_network", None)
    if mixer is not None:
        params += [*mixer.parameters()]
    return params


def unpacker(learner: str) -> Callable[[torch.Tensor], TensorDict]:
    """How a mini-batch ``[B, R, N, W]`` of packed transitions becomes the loss's input."""
    return unpack_team if learner in TEAM_LEARNERS else unpack_transitions


def per_network_losses(
    td_loss: torch.Tensor, batch_size: int, runs: int, learner: str
) -> torch.Tensor:
    """Each trained network's mean loss over its own mini-batch: ``[R·N]`` for ``iql``, ``[R]``
    for the others (a team's TD errors ``[B, R]``; a shared network's over its N agents'
    ``[B, R, N]`` samples, ``B·N`` of them)."""
    if learner == "shared":  # [B, R, N] → [N·B, R]: a run's samples in one column
        return batch_mean(td_loss.reshape(batch_size, runs, -1).movedim(2, 0).reshape(-1, runs))
    return batch_mean(td_loss.reshape(batch_size, -1))


def deployed(params: BatchedDuelingQNet, learner: str, n_agents: int) -> BatchedDuelingQNet:
    """The ``R × N`` agent networks of trained ``params`` (the agent networks themselves, or
    a shared network's N copies)."""
    if learner == "shared":
        return SharedDuelingQNet(params, n_agents).deployed()
    return params
