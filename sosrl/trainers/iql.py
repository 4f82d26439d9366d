"""Independent deep Q-learning of many runs at once (SPEC §1), from TorchRL's own components.

``R`` runs of a team of ``N`` agents train together: the env holds one world per run, the
Q-module one network per (run, agent), the replay buffer one memory per (run, agent). A
``Collector`` steps all worlds with the ε-greedy policy one step at a time; after every step each
network takes one gradient step on its own mini-batch of its own memory (``DQNLoss`` with a TD(0)
target, reduced per network so that no run rescales another's gradient), Adam updates all
weights elementwise, and ``HardUpdate`` copies every network into its target every
``target_update`` env steps. Runs share no data: see the tests for the proof.

:func:`train` reads top to bottom; :mod:`~sosrl.trainers.learner` builds the pieces.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import torch

from sosrl.envs.registry import make_env
from sosrl.evaluation.hooks import EvalHook, HookContext, run_hooks, stock_hooks
from sosrl.evaluation.play import GreedyResult, greedy_test
from sosrl.evaluation.report_tables import standard_error
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.trainers.checkpoint import load_checkpoint, save_checkpoint
from sosrl.trainers.episodes import EpisodeLog
from sosrl.trainers.learner import Learner, build_learner, snapshot
from sosrl.trainers.replay import (
    filled_rows,
    gather_rows,
    sample_indices,
    stored_transitions,
    transitions,
    unpack_transitions,
)

if TYPE_CHECKING:
    from sosrl.experiment import ExperimentConfig

CHECKPOINT = "checkpoint.pt"


@dataclass
class TrainResult:
    """What a training produced (also written to ``run_dir``)."""

    run_dir: Path | None
    networks: BatchedDuelingQNet
    """Each run's networks at the end of its last budgeted episode."""
    episodes: EpisodeLog
    greedy: GreedyResult
    env_steps: int
    evaluations: list[dict[str, float]] = field(default_factory=list)
    """What the evaluation hooks returned, in order (the last on the final networks)."""


def train(
    cfg: ExperimentConfig,
    run_dir: Path | None = None,
    *,
    resume: bool = False,
    progress: bool = False,
    logger=None,
    hooks: Sequence[EvalHook] = (),
) -> TrainResult:
    """Train ``cfg.train.runs`` independent runs of ``cfg.n_agents`` agents on ``cfg.task``.

    Args:
        cfg: the resolved config (task, team size, env and training parameters, seed).
        run_dir: where checkpoints and outputs go (see :mod:`~sosrl.trainers.outputs`);
            nothing is written when None.
        resume: continue from ``run_dir/checkpoint.pt``.
        progress: print a progress line with ETA on the terminal.
        logger: a ``torch.utils.tensorboard.SummaryWriter`` (optional).
        hooks: evaluation hooks (see :mod:`~sosrl.evaluation.hooks`), called with the stock
            ones that ``train.eval_every`` asks for.
    """
    tc = cfg.train
    hooks = [*stock_hooks(cfg), *hooks]
    runs = tc.runs
    learner = build_learner(cfg)
    if resume:
        if run_dir is None:
            raise ValueError("resume needs a run directory")
        load_checkpoint(learner, run_dir / CHECKPOINT)
    net, log = learner.net, learner.log
    start, start_step, last_print = time.perf_counter(), learner.env_steps, 0.0
    last_loss = last_q = float("nan")
    history = learner.evaluations  # restored with a checkpoint, so a resume keeps it
    every = tc.eval_every or 1
    next_eval = (int(log.count.min()) // every + 1) * every  # the next multiple of eval_every

    for batch in learner.collector:
        if log.finished.all():  # also true at once when resuming a finished training
            break
        step, drawn, losses = iteration(learner, batch, tc.batch_size)
        due = hooks and tc.eval_every and int(log.count.min()) >= next_eval
        if due and not log.finished.all():  # at the end the final hook runs instead
            ctx = HookContext(cfg, net, step, int(log.count.min()), final=False)
            history.append({"env_steps": step, **run_hooks(hooks, ctx, logger)})
            next_eval += tc.eval_every
        if logger is not None and step % tc.log_every == 0:
            if drawn is not None:
                last_loss = float(losses.mean())
                last_q = _mean_q(net, stored_transitions(learner.buffer), drawn)
            rate = (step - start_step) * runs / (time.perf_counter() - start)
            _log_scalars(logger, learner, step, last_loss, last_q, rate, tc.log_per_run)
        if run_dir is not None and tc.checkpoint_every and step % tc.checkpoint_every == 0:
            if logger is not None:  # what was logged up to the checkpoint survives a kill
                logger.flush()
            save_checkpoint(learner, run_dir / CHECKPOINT)
        if progress and time.perf_counter() - last_print > 1.0:
            last_print = time.perf_counter()
            _progress_line(log, step - start_step, runs, last_print - start)
    if progress:
        _progress_line(log, learner.env_steps - start_step, runs, time.perf_counter() - start)
        print()
    if run_dir is not None:
        save_checkpoint(learner, run_dir / CHECKPOINT)
    learner.collector.shutdown()
    if hooks:
        ctx = HookContext(cfg, learner.final, learner.env_steps, log.budget, final=True)
        history.append({"env_steps": learner.env_steps, **run_hooks(hooks, ctx, logger)})
    return finish(cfg, learner, run_dir, logger)


def iteration(learner: Learner, batch, batch_size: int, clock: Callable[[str], None] | None = None):
    """One env step of every run: store it, anneal ε, record episodes, update, copy targets.

    Returns ``(env steps so far, the mini-batch's storage indices ``(rows, cols)`` (see
    :func:`~sosrl.trainers.replay.sample_indices`) or None, per-network losses or None)``.
    ``clock``, when given, is called with each phase's name as the phase ends (``"store"``,
    ``"bookkeeping"``, ``"draw"``, ``"update"``, ``"target"``; no draw or update before a
    mini-batch is there): how ``sosrl bench --breakdown`` times a step's phases.
    """
    mark = clock or _no_clock
    learner.env_steps += 1
    learner.buffer.extend(transitions(batch))
    mark("store")
    learner.explore.step(1)
    just_done = learner.log.record(batch)
    if just_done.any():
        snapshot(learner.final, learner.net, just_done)
    mark("bookkeeping")
    drawn = losses = None
    if filled_rows(learner.buffer) >= batch_size:
        drawn = sample_indices(learner.buffer)
        mark("draw")
        losses = learner.update(stored_transitions(learner.buffer), *drawn)
        mark("update")
    learner.target.step()  # copies every target_update env steps
    mark("target")
    return learner.env_steps, drawn, losses


def _no_clock(phase: str) -> None:
    pass


def finish(cfg: ExperimentConfig, learner: Learner, run_dir: Path | None, logger) -> TrainResult:
    """The greedy test of every run's final networks, and the run directory's outputs."""
    env = make_env(
        cfg.task, cfg.train.runs, cfg.n_agents, cfg.env, device=cfg.train.device, seed=cfg.seed
    )
    greedy = greedy_test(env, learner.final, cfg.env.max_steps)
    result = TrainResult(
        run_dir, learner.final, learner.log, greedy, learner.env_steps, learner.evaluations
    )
    if run_dir is not None:
        from sosrl.trainers.outputs import write_outputs

        write_outputs(result, cfg, logger)
    return result


@torch.no_grad()
def _mean_q(net: BatchedDuelingQNet, stored: torch.Tensor, drawn) -> float:
    """Mean Q of the actions taken in the mini-batch at indices ``drawn``, after the update."""
    sample = unpack_transitions(gather_rows(stored, *drawn, net.n_runs, net.n_agents))
    q = net(sample.get(("agents", "observation")))
    return float(q.gather(-1, sample.get(("agents", "action"))[..., None]).mean())


def _log_scalars(
    logger, learner: Learner, step: int, loss: float, q: float, rate: float, per_run_returns: bool
) -> None:
    """Across-run mean ± SEM of the episodes since the last write, and training scalars."""
    per_run = learner.log.window_per_run(learner.log_since)
    for name, values in per_run.items():
        x = values[~values.isnan()]
        if x.numel() == 0:
            break
        logger.add_scalar(f"episode/{name}", float(x.mean()), step)
        logger.add_scalar(f"episode/{name}_sem", standard_error(x), step)  # NaN: one run
    if per_run_returns:  # each run's return and reward terms: runs/<metric>/<run>
        for name, values in per_run.items():
            if name != "return" and not name.startswith("reward_"):
                continue
            for r, value in enumerate(values.tolist()):
                if value == value:  # not NaN: the run finished an episode in this window
                    logger.add_scalar(f"runs/{name}/{r:03d}", value, step)
    learner.log_since = learner.log.count.clone()
    logger.add_scalar("train/epsilon", float(learner.explore.eps), step)
    logger.add_scalar("train/loss", loss, step)
    logger.add_scalar("train/q_mean", q, step)
    logger.add_scalar("perf/run_steps_per_s", rate, step)


def _progress_line(log: EpisodeLog, steps: int, runs: int, elapsed: float) -> None:
    done = int(log.count.clamp(max=log.budget).sum())
    total = log.budget * runs
    rate = steps * runs / max(elapsed, 1e-9)
    eta = elapsed * (total - done) / done if done else float("nan")
    print(
        f"\r episodes {done:,}/{total:,} ({100 * done / total:5.1f}%)  steps {steps:,}  "
        f"{rate:,.0f} run-steps/s  ETA {eta:,.0f} s   ",
        end="",
        flush=True,
    )
