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
from sosrl.trainers.batches import Collected, fits, steps_per_batch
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
    runs: torch.Tensor = field(default_factory=lambda: torch.arange(0))
    """``[R']`` long: the pack's runs that this learner steps, in order (all ``R`` until the
    finished ones are dropped, :mod:`~sosrl.trainers.compact`). The env, networks, exploration,
    loss, optimizer, memories and collector hold these runs only; :attr:`final`, :attr:`log`
    and the evaluations hold all ``R``."""
    env_steps: int = 0
    log_since: torch.Tensor | None = None
    """Episode counts at the last TensorBoard write (the window of the next one)."""
    evaluations: list[list[dict[str, float]]] = field(default_factory=list)
    """Per cell, what the evaluation hooks returned so far, in order."""
    finished_at: list[int | None] = field(default_factory=list)
    """Per cell, the env step at which its last run finished its budget (None before)."""
    batches: Iterator | None = field(default=None, repr=False)
    """The collector's batches as :func:`~sosrl.trainers.loop.step_learner` draws them."""
    pending: Collected | None = field(default=None, repr=False)
    """The collector's last batch, as far as the trainer has applied it
    (:mod:`~sosrl.trainers.batches`); None before the first."""

    @property
    def stepping_all(self) -> bool:
        """Whether every run of the pack is still stepped (none dropped)."""
        return len(self.runs) == self.pack.runs

    def current(self) -> BatchedDuelingQNet:
        """Each of the pack's runs' networks now, in ``net``'s form, ``R × N``: a finished run's
        as of the end of its budget (:attr:`final`), the others' as trained so far; ``net``
        itself while no run has finished. What the evaluation hooks test, so that a run's
        evaluations do not depend on when the finished runs were dropped."""
        finished = self.log.finished
        if self.stepping_all and not finished.any():
            return self.net
        nets = self.final.select(torch.arange(self.final.n_networks).reshape(self.pack.runs, -1))
        training = (~finished[self.runs]).nonzero().squeeze(-1)  # among the runs stepped
        _copy_networks(nets, self.runs[training], self.net, training)
        return nets

    def deployed(self, nets: BatchedDuelingQNet) -> BatchedDuelingQNet:
        """``nets`` (rows of ``net`` or ``final``) as the agent networks a team deploys,
        ``W × N``: what every test and ``networks.pt`` get (SPEC §1 "Learners")."""
        cfg = self.pack.base
        return deployed(nets, cfg.train.learner, cfg.n_agents)


def build_learner(
    cells: ExperimentConfig | Pack, runs: torch.Tensor | None = None, *, collect: int | None = None
) -> Learner:
    """All components for a config, or for a pack of cells trained as one, seeded: the same
    config gives the same training on CPU, alone or packed.

    ``runs`` (``[R']`` long, increasing; default all ``R``) are the pack's runs to step: the
    env, networks, exploration, loss, memories and collector are built for those alone, each
    from its own run's seed, while the episode log and the final networks cover all ``R`` (the
    learner that :func:`~sosrl.trainers.compact.compacted` or a resumed checkpoint fills).

    ``collect`` is the env steps a collector batch holds (default
    :func:`~sosrl.trainers.batches.steps_per_batch`; any value that keeps batches whole at the
    training's updates, checkpoints, drops and logs trains the same).
    """
    pack = cells if isinstance(cells, Pack) else Pack((cells,))
    cfg = pack.base
    tc = cfg.train
    runs = torch.arange(pack.runs) if runs is None else runs.cpu().long()
    collect = steps_per_batch(tc) if collect is None else collect
    if not fits(collect, tc):
        raise ValueError(
            f"collect={collect}: the env steps of a collector batch must divide "
            f"train.learn_every ({tc.learn_every}), train.checkpoint_every "
            f"({tc.checkpoint_every}) and train.log_every ({tc.log_every})"
        )
    # Every random draw of run r — its world's starts, its initial weights, its agents'
    # exploration, its memories' mini-batches — comes from its own seed (sosrl.streams), so a
    # run trains alike whatever other runs share the tensors.
    every_seed = pack.seeds()
    seeds = [every_seed[r] for r in runs.tolist()]
    env = training_env(pack, runs)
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
    collector = step_collector(env, policy, len(runs), collect)
    log = episode_log(env, tc, pack.runs)
    target = make_target_updater(loss, target_period(cfg))
    optim = make_optimizer(trained_parameters(networks, loss), tc.lr)
    update = learner_update(loss, optim, tc, len(runs), cfg.n_agents)
    # Every run's final networks, R × N: the stepped runs' initial ones until they finish (a
    # learner of fewer runs gets the others' from the learner or checkpoint it continues).
    owner = torch.zeros(pack.runs, dtype=torch.long).index_copy_(0, runs, torch.arange(len(runs)))
    final = net.select(network_rows(owner, net.n_agents).reshape(pack.runs, net.n_agents))
    return Learner(
        env=env,
        net=net,
        q_net=networks.team,
        final=final,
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
        runs=runs,
        log_since=log.count.clone(),
        evaluations=[[] for _ in pack.cells],
        finished_at=[None] * len(pack.cells),
    )


def training_env(pack: Pack, runs: torch.Tensor) -> EnvBase:
    """The batched env of a pack's runs ``runs`` (``[R']``), one world each, seeded by its run's
    seed (each cell's worlds with its own reward parameters when cells are packed)."""
    cfg, tc = pack.base, pack.base.train
    chosen = runs.tolist()
    worlds = pack.world_configs()
    per_world = [worlds[r] for r in chosen] if len(pack.cells) > 1 else None
    env = make_env(
        cfg.task,
        len(chosen),
        cfg.n_agents,
        episode_env(cfg),
        device=tc.device,
        seed=cfg.seed,
        compile_step=tc.compile,
        per_world=per_world,
    )
    every_seed = pack.seeds()
    env.set_world_seeds([every_seed[r] for r in chosen])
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


def step_collector(
    env: EnvBase, policy: TensorDictSequential, runs: int, steps: int = 1
) -> Collector:
    """TorchRL's collector of ``steps`` env steps of every world a batch (``[runs, steps]``)."""
    return Collector(
        env,
        policy,
        frames_per_batch=runs * steps,
        total_frames=-1,
        # The policy, the env and the batch all on the env's device: with no device named,
        # the collector casts its carrier to the env's device before every env step (a copy
        # of every entry, a tenth of a one-run step), though nothing is ever elsewhere.
        device=env.device,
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


def snapshot(
    final: BatchedDuelingQNet, net: BatchedDuelingQNet, just: torch.Tensor, runs: torch.Tensor
) -> None:
    """Copy into ``final`` the networks of the runs ``just`` (``[R]`` bool over the pack's runs)
    from ``net``, which holds the runs ``runs`` (``[R']``, :attr:`Learner.runs`)."""
    stepped = just[runs].nonzero().squeeze(-1)
    if stepped.numel():
        _copy_networks(final, runs[stepped], net, stepped)


def network_rows(runs: torch.Tensor, agents: int) -> torch.Tensor:
    """The flat network indices ``r·N + n`` of runs ``runs`` (``[k]`` long), ``[k·N]``."""
    return (runs[:, None] * agents + torch.arange(agents, device=runs.device)).reshape(-1)


def _copy_networks(
    dst: BatchedDuelingQNet, dst_runs: torch.Tensor, src: BatchedDuelingQNet, src_runs: torch.Tensor
) -> None:
    """``dst``'s networks of runs ``dst_runs`` set to ``src``'s of runs ``src_runs``."""
    agents = src.n_agents
    device = src.weights[0].device
    to_rows = network_rows(dst_runs.to(device), agents)
    from_rows = network_rows(src_runs.to(device), agents)
    with torch.no_grad():
        for mine, theirs in zip([*dst.parameters()], [*src.parameters()], strict=True):
            mine[to_rows] = theirs[from_rows]
