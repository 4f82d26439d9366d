"""Everything a many-runs training holds, built from the config in one place.

:func:`build_learner` wires the env (one world per run), the Q-module (one network per (run,
agent), or per run for ``train.learner: shared``), the greedy actor and its ε-greedy
exploration, the learner's loss (:mod:`~sosrl.trainers.learners`), target updater, optimizer,
per-network replay buffer, the ``Collector`` and the episode log. :class:`Learner` is plain
data; the loop that drives it is :func:`sosrl.trainers.loop.train`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field

import torch
from tensordict.nn import TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from torchrl.objectives import HardUpdate, LossModule

from sosrl.envs.registry import make_env
from sosrl.experiment import ExperimentConfig, TrainConfig, episode_env, in_env_steps
from sosrl.modules.dueling import BatchedDuelingQNet, CompiledActing
from sosrl.modules.exploration import PerRunEGreedyModule
from sosrl.modules.policy import exploration, exploring_policy, q_actor
from sosrl.trainers.components import make_optimizer, make_target_updater, make_update
from sosrl.trainers.episodes import EpisodeLog
from sosrl.trainers.learners import (
    deployed,
    make_learner_loss,
    make_networks,
    per_network_losses,
    spec_of,
    trained_parameters,
    unpacker,
)
from sosrl.trainers.pack import Pack
from sosrl.trainers.replay import PerNetworkReplayBuffer, transition_width


@dataclass
class Learner:
    """The state of a training: TorchRL components plus the episode log and counters."""

    env: EnvBase
    net: BatchedDuelingQNet
    """The online networks' parameters, ``R × N`` (``R × 1`` for ``shared``)."""
    q_net: nn.Module
    """The team's Q-values ``[..., R, N, A]`` of its observations ``[..., R, N, F]`` from
    ``net``: ``net`` itself, or the shared networks around it."""
    final: BatchedDuelingQNet
    """Each run's networks as of the end of its last budgeted episode, or of the env-step
    budget's last step (filled as runs finish), in ``net``'s form (see :meth:`deployed`)."""
    explore: PerRunEGreedyModule
    policy: TensorDictSequential
    loss: LossModule
    """``DQNLoss`` per agent, or the team's loss (:mod:`~sosrl.trainers.learners`)."""
    target: HardUpdate
    """Copies the networks into their targets on every ``train.target_update``-th call of
    ``step()``: called once per env step, or once per update (``train.target_update_unit``)."""
    optim: torch.optim.Optimizer
    update: Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]
    """``update(stored, rows, cols)``: one gradient step of every network on its mini-batch at
    the drawn indices of the replay storage; per-network losses (see
    :func:`~sosrl.trainers.components.make_update`)."""
    buffer: PerNetworkReplayBuffer
    collector: Collector
    log: EpisodeLog
    pack: Pack
    """The cells trained: their runs side by side, cell after cell."""
    env_steps: int = 0
    log_since: torch.Tensor | None = None
    """Episode counts at the last TensorBoard write (the window of the next one)."""
    evaluations: list[list[dict[str, float]]] = field(default_factory=list)
    """Per cell, what the evaluation hooks returned so far, in order."""
    finished_at: list[int | None] = field(default_factory=list)
    """Per cell, the env step at which its last run finished its budget (None before)."""
    batches: Iterator | None = field(default=None, repr=False)
    """The collector's batches as :func:`~sosrl.trainers.loop.step_learner` draws them."""

    def deployed(self, nets: BatchedDuelingQNet) -> BatchedDuelingQNet:
        """``nets`` (rows of ``net`` or ``final``) as the agent networks a team deploys,
        ``W × N``: what every test and ``networks.pt`` get (SPEC §1 "Learners")."""
        cfg = self.pack.base
        return deployed(nets, cfg.train.learner, cfg.n_agents)


def build_learner(cells: ExperimentConfig | Pack) -> Learner:
    """All components for a config, or for a pack of cells trained as one, seeded: the same
    config gives the same training on CPU, alone or packed."""
    pack = cells if isinstance(cells, Pack) else Pack((cells,))
    cfg = pack.base
    tc = cfg.train
    # Every random draw of run r — its world's starts, its initial weights, its agents'
    # exploration, its memories' mini-batches — comes from its own seed (sosrl.streams), so a
    # run trains alike whatever other runs share the tensors.
    seeds = pack.seeds()
    env = training_env(pack, seeds)
    networks = make_networks(env, tc, seeds)
    net = networks.params
    actor = q_actor(networks.team, env.full_action_spec)
    eps_steps = in_env_steps(tc.eps_steps, cfg)  # SPEC §1: train.step_unit
    explore = exploration(env.full_action_spec, tc.eps_init, tc.eps_end, eps_steps, seeds)
    # With compile, the collector acts through the compiled networks (the same parameters);
    # the loss evaluates the plain module, inside its own compiled graph.
    acting = q_actor(CompiledActing(networks.team), env.full_action_spec) if tc.compile else actor
    policy = exploring_policy(acting, explore)
    loss = make_learner_loss(actor, networks, tc, seeds)
    buffer = replay_memories(env, tc, seeds, cfg.n_agents)
    collector = step_collector(env, policy, pack.runs)
    log = episode_log(env, tc, pack.runs)
    target = make_target_updater(loss, target_period(cfg))
    optim = make_optimizer(trained_parameters(networks, loss), tc.lr)
    update = learner_update(loss, optim, tc, pack.runs, cfg.n_agents)
    rows = torch.arange(net.n_networks).reshape(pack.runs, net.n_agents)
    return Learner(
        env=env,
        net=net,
        q_net=networks.team,
        final=net.select(rows),
        explore=explore,
        policy=policy,
        loss=loss,
        target=target,
        optim=optim,
        update=update,
        buffer=buffer,
        collector=collector,
        log=log,
        pack=pack,
        log_since=log.count.clone(),
        evaluations=[[] for _ in pack.cells],
        finished_at=[None] * len(pack.cells),
    )


def training_env(pack: Pack, seeds: Sequence[int]) -> EnvBase:
    """The batched env of a pack's ``R`` runs, one world each, world ``r`` seeded by
    ``seeds[r]`` (each cell's worlds with its own reward parameters when cells are packed)."""
    cfg, tc = pack.base, pack.base.train
    per_world = pack.world_configs() if len(pack.cells) > 1 else None
    env = make_env(
        cfg.task,
        pack.runs,
        cfg.n_agents,
        episode_env(cfg),
        device=tc.device,
        seed=cfg.seed,
        compile_step=tc.compile,
        per_world=per_world,
    )
    env.set_world_seeds(seeds)
    return env


def replay_memories(
    env: EnvBase, tc: TrainConfig, seeds: Sequence[int], agents: int
) -> PerNetworkReplayBuffer:
    """One replay memory per (run, agent), sized from the env's observation spec."""
    obs_spec = env.observation_spec["agents", "observation"]
    return PerNetworkReplayBuffer(
        seeds,
        agents,
        tc.buffer_size,
        tc.batch_size,
        transition_width(obs_spec.shape[-1]),
        device=env.device,
        dtype=obs_spec.dtype,
        same_rows=spec_of(tc.learner).traits.same_rows,  # SPEC §1: a team's joint transitions
    )


def step_collector(env: EnvBase, policy: TensorDictSequential, runs: int) -> Collector:
    """TorchRL's collector of one env step of every world a batch."""
    return Collector(
        env,
        policy,
        frames_per_batch=runs,
        total_frames=-1,
        auto_register_policy_transforms=False,
        # Each batch is consumed (copied into the replay buffer, read by the episode log)
        # before the next is collected, so the collector may hand out its own buffer instead
        # of a clone; trajectory ids are not used (episodes are counted by the log).
        return_same_td=True,
        track_traj_ids=False,
    )


def episode_log(env: EnvBase, tc: TrainConfig, runs: int) -> EpisodeLog:
    """The per-run episode records, with every reward term the env reports."""
    components = tuple(
        k.removeprefix("reward_")
        for k in env.observation_spec["info"].keys()
        if k.startswith("reward_")
    )
    return EpisodeLog(runs, tc.episodes, components, tc.env_steps)


def target_period(cfg: ExperimentConfig) -> int:
    """SPEC §1: the target copy every ``target_update`` env steps (of ``train.step_unit``),
    or updates, not converted."""
    tc = cfg.train
    return (
        in_env_steps(tc.target_update, cfg) if tc.target_update_unit == "env" else tc.target_update
    )


def learner_update(
    loss: LossModule, optim: torch.optim.Optimizer, tc: TrainConfig, runs: int, agents: int
) -> Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]:
    """One gradient step of every network on its mini-batch, the learner's own way of
    unpacking the batch and keeping its losses per network."""
    return make_update(
        loss,
        optim,
        tc.batch_size,
        runs,
        agents,
        compile=tc.compile,
        unpack=unpacker(tc.learner),
        reduce=functools.partial(
            per_network_losses, batch_size=tc.batch_size, runs=runs, learner=tc.learner
        ),
    )


def snapshot(final: BatchedDuelingQNet, net: BatchedDuelingQNet, runs: torch.Tensor) -> None:
    """Copy the networks of ``runs`` (``[R]`` bool) from ``net`` into ``final``."""
    rows = runs.repeat_interleave(net.n_agents).to(net.weights[0].device)
    with torch.no_grad():
        for dst, src in zip([*final.parameters()], [*net.parameters()], strict=True):
            dst[rows] = src[rows]
