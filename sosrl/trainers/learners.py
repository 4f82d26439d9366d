"""The learner registry: one :class:`LearnerSpec` per learner of SPEC §1 "Learners"
(``train.learner``), saying what it trains and how.

Every learner runs R independent runs in one training, on the same collector, exploration and
per-(run, agent) replay memories; they differ in what each spec chooses (its traits, which the
config's validation reads too, are :data:`sosrl.experiment.learners.LEARNERS`):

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
from sosrl.experiment.learners import LEARNERS, LearnerTraits, learner_traits
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.modules.mixers import PerRunQMixer
from sosrl.modules.policy import CHOSEN_ACTION_VALUE, q_net_for_env
from sosrl.modules.shared import SharedDuelingQNet
from sosrl.trainers.components import batch_mean, loss_value_network, make_loss
from sosrl.trainers.replay import unpack_transitions
from sosrl.trainers.team_loss import STATE, TeamQLoss, unpack_team


@dataclass
class Networks:
    """A training's Q-networks: the parameters and the module the team acts through."""

    params: BatchedDuelingQNet
    """``R × N`` networks, or ``R × 1`` for ``shared``."""
    team: nn.Module
    """Q-values ``[..., R, N, A]`` of the team's observations ``[..., R, N, F]``: ``params``
    itself, or a :class:`~sosrl.modules.shared.SharedDuelingQNet` around it."""


def agent_networks(net: BatchedDuelingQNet, tc: TrainConfig, seeds: Sequence[int]) -> Networks:
    """One network per agent: the env's ``R × N`` networks, trained as they act."""
    return Networks(net, net)


def shared_networks(net: BatchedDuelingQNet, tc: TrainConfig, seeds: Sequence[int]) -> Networks:
    """One network per run, of the env's networks' sizes, acting for all N agents. A run's one
    network is drawn from its seed as a one-agent ``iql`` run's is, so with one agent and no
    agent indices the two start alike."""
    core = BatchedDuelingQNet(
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


def agent_loss(
    actor: QValueActor, networks: Networks, tc: TrainConfig, seeds: Sequence[int]
) -> LossModule:
    """TorchRL's ``DQNLoss``, each agent's (or each shared network's sample's) own TD error."""
    return make_loss(actor, tc)


def vdn_loss(
    actor: QValueActor, networks: Networks, tc: TrainConfig, seeds: Sequence[int]
) -> LossModule:
    """The team's TD error of Σ_i Q_i: :class:`~sosrl.trainers.team_loss.TeamQLoss` with
    TorchRL's ``VDNMixer``."""
    net = networks.params
    mixer = VDNMixer(net.n_agents, net.weights[0].device)
    return _team_loss(actor, TensorDictModule(mixer, [CHOSEN_ACTION_VALUE], [TEAM_VALUE]), tc)


def qmix_loss(
    actor: QValueActor, networks: Networks, tc: TrainConfig, seeds: Sequence[int]
) -> LossModule:
    """The team's TD error of the agents' values mixed by a
    :class:`~sosrl.modules.mixers.PerRunQMixer` of the state, the observation every agent
    shares (SPEC §1), its weights drawn from each run's seed."""
    net = networks.params
    qmixer = PerRunQMixer(
        net.n_runs,
        net.n_agents,
        net.in_features,
        tc.mixing_embed,
        seeds=seeds,
        device=net.weights[0].device,
        dtype=net.weights[0].dtype,
    )
    mixer = TensorDictModule(qmixer, [CHOSEN_ACTION_VALUE, STATE], [TEAM_VALUE])
    return _team_loss(actor, mixer, tc)


TEAM_VALUE = "chosen_action_value"


def _team_loss(actor: QValueActor, mixer: TensorDictModule, tc: TrainConfig) -> LossModule:
    local = loss_value_network(actor, double_dqn=False)
    return TeamQLoss(local, mixer, gamma=tc.gamma, loss_function=tc.loss)


def per_agent(td_loss: torch.Tensor, batch_size: int, runs: int) -> torch.Tensor:
    """``[R·N]``: each agent network's mean loss over its own mini-batch, or ``[R]`` each team
    TD error's (``td_loss`` ``[B, R]``)."""
    return batch_mean(td_loss.reshape(batch_size, -1))


def per_shared_network(td_loss: torch.Tensor, batch_size: int, runs: int) -> torch.Tensor:
    """``[R]``: each shared network's mean loss over its N agents' ``[B, R, N]`` samples, ``B·N``
    of them."""
    return batch_mean(td_loss.reshape(batch_size, runs, -1).movedim(2, 0).reshape(-1, runs))


def as_trained(params: BatchedDuelingQNet, n_agents: int) -> BatchedDuelingQNet:
    """The trained agent networks themselves (a mixer, if any, stays behind: decentralised
    execution)."""
    return params


def shared_copies(params: BatchedDuelingQNet, n_agents: int) -> BatchedDuelingQNet:
    """A shared network's N copies, one per agent."""
    return SharedDuelingQNet(params, n_agents).deployed()


@dataclass(frozen=True)
class LearnerSpec:
    """How the trainer builds and scores one learner."""

    traits: LearnerTraits
    """What it trains and allows (:mod:`sosrl.experiment.learners`)."""
    networks: Callable[[BatchedDuelingQNet, TrainConfig, Sequence[int]], Networks]
    """Its trained networks, from the env's ``R × N`` agent networks (sizes, seeds)."""
    loss: Callable[[QValueActor, Networks, TrainConfig, Sequence[int]], LossModule]
    """Its loss module (with its targets)."""
    losses: Callable[[torch.Tensor, int, int], torch.Tensor]
    """The loss per sample ``[B·…]`` → each trained network's mean loss (``td_loss``,
    ``batch_size``, ``runs``)."""
    deploy: Callable[[BatchedDuelingQNet, int], BatchedDuelingQNet]
    """Trained parameters → the ``R × N`` agent networks every test and ``networks.pt`` use."""

    @property
    def unpack(self) -> Callable[[torch.Tensor], TensorDict]:
        """How a mini-batch ``[B, R, N, W]`` of packed transitions becomes the loss's input."""
        return unpack_team if self.traits.team_target else unpack_transitions


SPECS: dict[str, LearnerSpec] = {
    "iql": LearnerSpec(LEARNERS["iql"], agent_networks, agent_loss, per_agent, as_trained),
    "vdn": LearnerSpec(LEARNERS["vdn"], agent_networks, vdn_loss, per_agent, as_trained),
    "qmix": LearnerSpec(LEARNERS["qmix"], agent_networks, qmix_loss, per_agent, as_trained),
    "shared": LearnerSpec(
        LEARNERS["shared"], shared_networks, agent_loss, per_shared_network, shared_copies
    ),
}
"""Every learner's spec, by name: the keys are :data:`~sosrl.experiment.learners.LEARNERS`'
(a test holds them equal)."""


def spec_of(name: str) -> LearnerSpec:
    """The spec of learner ``name`` (refused naming ``train.learner`` if unknown)."""
    return SPECS[learner_traits(name).name]


def make_networks(env: EnvBase, tc: TrainConfig, seeds: Sequence[int]) -> Networks:
    """The networks of ``tc.learner`` for ``env`` (sizes from its specs), run ``r``'s from
    ``seeds[r]``."""
    net = q_net_for_env(env, tc.hidden, seeds=seeds, init=tc.init)
    return spec_of(tc.learner).networks(net, tc, seeds)


def make_learner_loss(
    actor: QValueActor, networks: Networks, tc: TrainConfig, seeds: Sequence[int]
) -> LossModule:
    """The loss of ``tc.learner``: ``DQNLoss`` per agent (``iql``, ``shared``), or the team's
    :class:`~sosrl.trainers.team_loss.TeamQLoss` with TorchRL's ``VDNMixer`` (``vdn``) or a
    :class:`~sosrl.modules.mixers.PerRunQMixer` of the shared observation (``qmix``)."""
    return spec_of(tc.learner).loss(actor, networks, tc, seeds)


def trained_parameters(networks: Networks, loss: LossModule) -> list[nn.Parameter]:
    """Everything the optimizer steps: the networks' parameters and a QMIX mixer's."""
    params = [*networks.params.parameters()]
    mixer = getattr(loss, "mixer_network", None)
    if mixer is not None:
        params += [*mixer.parameters()]
    return params


def unpacker(learner: str) -> Callable[[torch.Tensor], TensorDict]:
    """How a mini-batch ``[B, R, N, W]`` of packed transitions becomes the loss's input."""
    return spec_of(learner).unpack


def per_network_losses(
    td_loss: torch.Tensor, batch_size: int, runs: int, learner: str
) -> torch.Tensor:
    """Each trained network's mean loss over its own mini-batch: ``[R·N]`` for ``iql``, ``[R]``
    for the others (a team's TD errors ``[B, R]``; a shared network's over its N agents'
    ``[B, R, N]`` samples, ``B·N`` of them)."""
    return spec_of(learner).losses(td_loss, batch_size, runs)


def deployed(params: BatchedDuelingQNet, learner: str, n_agents: int) -> BatchedDuelingQNet:
    """The ``R × N`` agent networks of trained ``params`` (the agent networks themselves, or
    a shared network's N copies)."""
    return spec_of(learner).deploy(params, n_agents)
