"""Independent deep Q-learning of many runs at once (SPEC §1), from TorchRL's own components.

``R`` runs of a team of ``N`` agents train together: the env holds one world per run, the
Q-module one network per (run, agent), the replay buffer one memory per (run, agent). A
``Collector`` steps all worlds with the ε-greedy policy one step at a time; after every step each
network takes one gradient step on its own mini-batch of its own memory (``DQNLoss`` with a TD(0)
target, reduced per network so that no run rescales another's gradient), Adam updates all
weights elementwise, and ``HardUpdate`` copies every network into its target every
``target_update`` env steps. Runs share no data: see the tests for the proof.

Read :func:`train` top to bottom; the factories above it build the pieces.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch
from torchrl.collectors import Collector
from torchrl.envs import EnvBase
from torchrl.objectives import DQNLoss, HardUpdate, ValueEstimators

from sosrl.envs.registry import make_env
from sosrl.evaluation.greedy import GreedyResult, greedy_test
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.modules.policy import exploration, exploring_policy, q_actor, q_net_for_env
from sosrl.trainers.config import TrainConfig
from sosrl.trainers.episodes import EpisodeLog
from sosrl.trainers.replay import filled_rows, make_replay_buffer, sample_for_loss, transitions

if TYPE_CHECKING:
    from sosrl.experiment import ExperimentConfig


def run_seeds(seed: int, runs: int) -> list[int]:
    """Seeds of runs ``0..R-1``: run ``r``'s depends on ``seed`` and ``r`` only, not on R."""
    return [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(runs)]


def make_loss(actor, cfg: TrainConfig) -> DQNLoss:
    """``DQNLoss`` on the multi-agent keys, unreduced, with a TD(0) target (γ from ``cfg``)."""
    loss = DQNLoss(
        actor,
        action_space="categorical",
        loss_function=cfg.loss,
        delay_value=True,
        double_dqn=cfg.double_dqn,
        reduction="none",
    )
    loss.set_keys(
        action_value=("agents", "action_value"),
        action=("agents", "action"),
        value=("agents", "chosen_action_value"),
        reward=("agents", "reward"),
        done=("agents", "done"),
        terminated=("agents", "terminated"),
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=cfg.gamma)
    return loss


def make_target_updater(loss: DQNLoss, every: int) -> HardUpdate:
    """A ``HardUpdate`` that copies on every ``every``-th call of ``.step()``.

    torchrl's ``value_network_update_interval=I`` copies on every (I + 1)-th call, hence the −1.
    """
    return HardUpdate(loss, value_network_update_interval=every - 1)


def update_step(
    loss: DQNLoss, optim: torch.optim.Optimizer, sample, batch_size: int
) -> torch.Tensor:
    """One gradient step of every network on its own mini-batch ``sample`` ``[B, R, N]``.

    The TD losses are averaged over each network's own mini-batch and summed over networks, so
    each network's gradient is that of its own loss alone (no mean over runs rescales it, and no
    global norm clipping couples them). Returns the per-network losses ``[R·N]``.
    """
    per_network = loss(sample)["loss"].reshape(batch_size, -1).mean(0)
    optim.zero_grad(set_to_none=True)
    per_network.sum().backward()
    optim.step()
    return per_network.detach()


def make_optimizer(net: BatchedDuelingQNet, lr: float) -> torch.optim.Adam:
    """Adam over the stacked weights: elementwise, so each network has its own moments."""
    return torch.optim.Adam(net.parameters(), lr=lr, foreach=True)


@dataclass
class TrainResult:
    """What a training produced (also written to ``run_dir``)."""

    run_dir: Path | None
    networks: BatchedDuelingQNet
    """Each run's networks at the end of its last budgeted episode."""
    episodes: EpisodeLog
    greedy: GreedyResult
    env_steps: int


def snapshot(final: BatchedDuelingQNet, net: BatchedDuelingQNet, runs: torch.Tensor) -> None:
    """Copy the networks of ``runs`` (``[R]`` bool) from ``net`` into ``final``."""
    rows = runs.repeat_interleave(net.n_agents).to(net.weights[0].device)
    with torch.no_grad():
        for dst, src in zip([*final.parameters()], [*net.parameters()], strict=True):
            dst[rows] = src[rows]


def train(
    cfg: ExperimentConfig,
    run_dir: Path | None = None,
    *,
    progress: bool = False,
    logger=None,
) -> TrainResult:
    """Train ``cfg.train.runs`` independent runs of ``cfg.n_agents`` agents on ``cfg.task``.

    Args:
        cfg: the resolved config (task, team size, env and training parameters, seed).
        run_dir: where to write the episode arrays, final networks and greedy-test summary
            (nothing is written when None).
        progress: print a progress line with ETA on the terminal.
        logger: a ``torch.utils.tensorboard.SummaryWriter`` (optional).
    """
    tc: TrainConfig = cfg.train
    runs, agents = tc.runs, cfg.n_agents
    torch.manual_seed(cfg.seed)  # ε-greedy draws from the global generator
    seeds = run_seeds(cfg.seed, runs)

    env: EnvBase = make_env(cfg.task, runs, agents, cfg.env, device=tc.device, seed=cfg.seed)
    net = q_net_for_env(env, tc.hidden, seeds=seeds)
    actor = q_actor(net, env.full_action_spec)
    explore = exploration(env.full_action_spec, tc.eps_init, tc.eps_end, tc.eps_steps)
    policy = exploring_policy(actor, explore)
    loss = make_loss(actor, tc)
    target = make_target_updater(loss, tc.target_update)
    optim = make_optimizer(net, tc.lr)
    buffer = make_replay_buffer(
        runs * agents,
        tc.buffer_size,
        tc.batch_size,
        torch.Generator().manual_seed(cfg.seed + 1),
        env.device,
    )
    collector = Collector(
        env,
        policy,
        frames_per_batch=runs,
        total_frames=-1,
        auto_register_policy_transforms=False,
    )
    components = tuple(
        k.removeprefix("reward_")
        for k in env.observation_spec["info"].keys()
        if k.startswith("reward_")
    )
    log = EpisodeLog(runs, tc.episodes, components)
    final = net.select(torch.arange(runs * agents).reshape(runs, agents))
    since = log.count.clone()
    start = last_print = time.perf_counter()
    step = 0
    last_loss = last_q = float("nan")

    for batch in collector:
        step += 1
        buffer.extend(transitions(batch))
        explore.step(1)
        just_done = log.record(batch)
        if just_done.any():
            snapshot(final, net, just_done)

        if filled_rows(buffer) >= tc.batch_size:
            sample = sample_for_loss(buffer, runs, agents)
            losses = update_step(loss, optim, sample, tc.batch_size)
            if logger is not None and step % tc.log_every == 0:
                last_loss = float(losses.mean())
                last_q = float(sample.get(("agents", "chosen_action_value")).mean())
        target.step()  # copies every target_update env steps

        if logger is not None and step % tc.log_every == 0:
            elapsed = time.perf_counter() - start
            for name, (mean, sem, _) in log.window(since).items():
                logger.add_scalar(f"episode/{name}", mean, step)
                logger.add_scalar(f"episode/{name}_sem", sem, step)
            since = log.count.clone()
            logger.add_scalar("train/epsilon", float(explore.eps), step)
            logger.add_scalar("train/loss", last_loss, step)
            logger.add_scalar("train/q_mean", last_q, step)
            logger.add_scalar("perf/run_steps_per_s", step * runs / elapsed, step)
        if progress and time.perf_counter() - last_print > 1.0:
            last_print = time.perf_counter()
            _progress_line(log, step, runs, last_print - start)
        if log.finished.all():
            break
    collector.shutdown()
    if progress:
        _progress_line(log, step, runs, time.perf_counter() - start)
        print()

    greedy_env = make_env(cfg.task, runs, agents, cfg.env, device=tc.device, seed=cfg.seed)
    greedy = greedy_test(greedy_env, final, cfg.env.max_steps)
    result = TrainResult(run_dir, final, log, greedy, step)
    if run_dir is not None:
        from sosrl.trainers.outputs import write_outputs

        write_outputs(result, cfg, logger)
    return result


def _progress_line(log: EpisodeLog, step: int, runs: int, elapsed: float) -> None:
    done = int(log.count.clamp(max=log.budget).sum())
    total = log.budget * runs
    rate = step * runs / max(elapsed, 1e-9)
    eta = elapsed * (total - done) / done if done else float("nan")
    print(
        f"\r episodes {done:,}/{total:,} ({100 * done / total:5.1f}%)  steps {step:,}  "
        f"{rate:,.0f} run-steps/s  ETA {eta:,.0f} s   ",
        end="",
        flush=True,
    )
