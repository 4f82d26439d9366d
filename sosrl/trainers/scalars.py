"""What a training logs to TensorBoard every ``train.log_every`` env steps, cell by cell.

Each cell's writer gets the across-run mean ± SEM of the episodes its runs finished since the
last write (return, each reward term, length, success and collision rates), each run's return
and reward terms (``runs/<metric>/<run>``, with ``train.log_per_run``), ε, the mean loss and
the mean Q of its networks. The training's throughput over the same window is logged once, to
the pack's own writer (:class:`Throughput`): run-steps a second counting the runs stepped
(``perf/run_steps_per_s``), milliseconds an env step (``perf/ms_per_env_step``) and the runs
stepped (``perf/runs_stepped``, fewer once finished runs are dropped).
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import torch
from torch import nn

from sosrl.statistics import standard_error
from sosrl.trainers.components import batch_mean
from sosrl.trainers.learner import Learner
from sosrl.trainers.replay import gather_rows, unpack_transitions


class Throughput:
    """A training's speed since the last time it was read: env steps and run-steps (the runs
    stepped at each env step, summed), and their seconds."""

    def __init__(self) -> None:
        self.env_steps, self.run_steps, self.since = 0, 0, time.perf_counter()
        self.total_run_steps, self.started = 0, self.since

    def step(self, runs_stepped: int) -> None:
        """Count one env step of ``runs_stepped`` runs."""
        self.env_steps += 1
        self.run_steps += runs_stepped
        self.total_run_steps += runs_stepped

    def window(self) -> dict[str, float]:
        """Run-steps a second and ms an env step since the last call (or the start), and the
        window starts again."""
        now = time.perf_counter()
        seconds = max(now - self.since, 1e-9)
        rates = {
            "run_steps_per_s": self.run_steps / seconds,
            "ms_per_env_step": 1e3 * seconds / max(self.env_steps, 1),
        }
        self.env_steps, self.run_steps, self.since = 0, 0, now
        return rates

    def overall(self) -> float:
        """Run-steps a second since the start (the progress bar's)."""
        return self.total_run_steps / max(time.perf_counter() - self.started, 1e-9)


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
    rates: dict[str, float],
) -> None:
    """Log every cell's scalars to its writer (``loggers``, None for a cell not logged) and the
    throughput ``rates`` (:meth:`Throughput.window`) to ``perf_logger``; ``losses`` ``[R, N]``
    (``[R, 1]`` for a learner with one loss per run) and ``q`` ``[R, N]`` are the last
    update's, NaN for the runs that had finished (:func:`of_training_runs`; None before the
    first update): a cell's loss and Q are the mean over its runs still training."""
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
        for name, value in rates.items():
            perf_logger.add_scalar(f"perf/{name}", value, step)
        perf_logger.add_scalar("perf/runs_stepped", len(learner.runs), step)
