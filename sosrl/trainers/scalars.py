"""What a training logs to TensorBoard every ``train.log_every`` env steps, cell by cell.

Each cell's writer gets the across-run mean ± SEM of the episodes its runs finished since the
last write (return, each reward term, length, success and collision rates), each run's return
and reward terms (``runs/<metric>/<run>``, with ``train.log_per_run``), ε, the mean loss and
the mean Q of its networks. The training's throughput (``perf/run_steps_per_s``) is logged once,
to the pack's own writer.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from sosrl.statistics import standard_error
from sosrl.trainers.components import batch_mean
from sosrl.trainers.learner import Learner
from sosrl.trainers.replay import gather_rows, unpack_transitions


@torch.no_grad()
def mean_q(net: nn.Module, stored: torch.Tensor, drawn) -> torch.Tensor:
    """Each agent's mean Q ``[R, N]`` of the actions taken in its mini-batch at indices
    ``drawn``, after the update (``net``: the team's Q-module, ``Learner.q_net``)."""
    sample = unpack_transitions(gather_rows(stored, *drawn, net.n_runs, net.n_agents))
    q = net(sample.get(("agents", "observation")))  # [B, R, N, A]
    return batch_mean(q.gather(-1, sample.get(("agents", "action"))[..., None])[..., 0])


def of_training_runs(learner: Learner, values: torch.Tensor) -> torch.Tensor:
    """``values`` of the runs stepped (``[R'·k]`` or ``[R', k]``) as ``[R, k]`` over the pack's
    runs, NaN for the runs that have finished (stepped or not: what is logged does not depend
    on when the finished runs were dropped)."""
    stepped = values.detach().reshape(len(learner.runs), -1).float().cpu()
    out = torch.full((learner.pack.runs, stepped.shape[1]), float("nan"))
    out[learner.runs] = stepped
    return out.masked_fill_(learner.log.finished[:, None], float("nan"))


def log_scalars(
    learner: Learner,
    loggers: Sequence,
    perf_logger,
    step: int,
    losses: torch.Tensor | None,
    q: torch.Tensor | None,
    rate: float,
) -> None:
    """Log every cell's scalars to its writer (``loggers``, None for a cell not logged) and the
    throughput to ``perf_logger``; ``losses`` ``[R, N]`` (``[R, 1]`` for a learner with one loss
    per run) and ``q`` ``[R, N]`` are the last update's, NaN for the runs that had finished
    (:func:`of_training_runs`; None before the first update): a cell's loss and Q are the mean
    over its runs still training."""
    per_run = learner.log.window_per_run(learner.log_since)
    pack = learner.pack
    for c, (cell, sl, logger) in enumerate(zip(pack.cells, pack.slices(), loggers, strict=True)):
        finished = learner.finished_at[c]
        if logger is None or (finished is not None and step > finished):
            continue  # a cell that trained alone would have stopped logging here
        mine = {name: values[sl] for name, values in per_run.items()}
        for name, values in mine.items():
            x = values[~values.isnan()]
            if x.numel() == 0:
                break
            logger.add_scalar(f"episode/{name}", float(x.mean()), step)
            logger.add_scalar(f"episode/{name}_sem", standard_error(x), step)  # NaN: one run
        if cell.train.log_per_run:  # each run's return and reward terms: runs/<metric>/<run>
            for name, values in mine.items():
                if name != "return" and not name.startswith("reward_"):
                    continue
                for r, value in enumerate(values.tolist()):
                    if value == value:  # not NaN: the run finished an episode in this window
                        logger.add_scalar(f"runs/{name}/{r:03d}", value, step)
        logger.add_scalar("train/epsilon", float(learner.explore.eps), step)
        loss = float("nan") if losses is None else float(losses[sl].nanmean())
        logger.add_scalar("train/loss", loss, step)
        logger.add_scalar(
            "train/q_mean", float("nan") if q is None else float(q[sl].nanmean()), step
        )
    learner.log_since = learner.log.count.clone()
    if perf_logger is not None:
        perf_logger.add_scalar("perf/run_steps_per_s", rate, step)
