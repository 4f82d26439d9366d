"""Per-run, per-episode records of a training (SPEC §4 learning stability, §5 outputs).

:class:`EpisodeLog` watches every collector step of the ``R`` worlds (one per run) and, when a
world's episode ends, writes that episode's return, reward terms, length and outcome into arrays
``[R, episodes]``. Episodes past a run's budget are not recorded. A training with an env-step
budget too (``train.env_steps``) stops every run that has not completed its episodes at that
step (:meth:`EpisodeLog.stop`): its open episode is not recorded, and ``count`` says how many
were. The arrays are saved as one compressed ``.npz`` file.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase

from sosrl.envs.step import Outcome
from sosrl.errors import ArtifactError
from sosrl.files import save_npz
from sosrl.statistics import standard_error


@dataclass(frozen=True)
class StepColumns:
    """What :class:`EpisodeLog` reads of a collector batch of ``R'`` worlds and ``T`` env
    steps (:meth:`EpisodeLog.columns`), as plain tensors."""

    values: torch.Tensor
    """``[R', T, 1 + terms]``: the team reward, then each weighted reward term."""
    done: torch.Tensor
    """``[R', T]`` bool, on the CPU: the episode ended at that step."""
    lengths: torch.Tensor
    """``[R', T]``, on the CPU: the episode's steps so far."""
    outcomes: torch.Tensor
    """``[R', T]``, on the CPU: how the episode ended (:class:`~sosrl.envs.step.Outcome`)."""


def _rows(value, runs: slice):
    if isinstance(value, dict):
        return {k: v[runs] for k, v in value.items()}
    return value[runs]


class EpisodeLog:
    """Episode records of ``runs`` runs with ``budget`` episodes each.

    Args:
        runs: R.
        budget: episodes per run.
        components: names of the reward terms found as ``("info", "reward_<name>")``.
        step_budget: env steps per run (``train.env_steps``; 0: none): a run that has not
            completed ``budget`` episodes by then stops there.
    """

    def __init__(self, runs: int, budget: int, components: tuple[str, ...], step_budget: int = 0):
        self.runs, self.budget, self.components = runs, budget, components
        self.step_budget = step_budget
        # Return and reward terms side by side, so that one write records them all: `returns`
        # and `terms[name]` are views of it.
        self._values = torch.zeros(runs, budget, 1 + len(components))
        self.returns = self._values[..., 0]
        self.terms = {name: self._values[..., 1 + i] for i, name in enumerate(components)}
        self.lengths = torch.zeros(runs, budget, dtype=torch.int32)
        self.outcomes = torch.zeros(runs, budget, dtype=torch.int8)
        self.count = torch.zeros(runs, dtype=torch.long)
        self.stopped = torch.zeros(runs, dtype=torch.bool)
        """``[R]``: runs stopped by the env-step budget before their last episode."""
        self._running = torch.zeros(runs, 1 + len(components))  # the open episodes' sums
        self._ret, self._terms = self._running[:, 0], self._running[:, 1:]

    def of_runs(self, runs: slice) -> EpisodeLog:
        """A log of the runs ``runs`` alone (a copy): a cell's share of a packed training."""
        n = len(range(*runs.indices(self.runs)))
        part = EpisodeLog(n, self.budget, self.components, self.step_budget)
        part.load_state_dict({k: _rows(v, runs) for k, v in self.state_dict().items()})
        return part

    def progress(self, env_steps: int) -> int:
        """How far the runs have come after ``env_steps``, in episodes summed over runs: each
        run's share of its budget done — its episodes, or with an env-step budget its steps,
        whichever is further on — times ``budget``; ``runs × budget`` when all are finished."""
        share = self.count.clamp(max=self.budget) / self.budget
        if self.step_budget:
            share = share.clamp(min=min(1.0, env_steps / self.step_budget))
        share = share.masked_fill(self.finished, 1.0)
        return int((share * self.budget).sum().round())

    @property
    def finished(self) -> torch.Tensor:
        """``[R]`` bool: runs that have completed their episode budget or were stopped by the
        env-step budget."""
        return (self.count >= self.budget) | self.stopped

    def stop(self, env_steps: int) -> torch.Tensor:
        """Stop, at ``env_steps``, the unfinished runs when that is the env-step budget; return
        ``[R]`` bool, True for the runs stopped now (none before the budget or without one)."""
        if not self.step_budget or env_steps < self.step_budget:
            return torch.zeros(self.runs, dtype=torch.bool)
        just = ~self.finished
        self.stopped |= just
        return just

    def record(self, batch: TensorDictBase, runs: torch.Tensor | None = None) -> torch.Tensor:
        """Account for one collector step ``[R', 1]`` of the runs ``runs`` (``[R']`` indices of
        this log's runs, in the batch's order; all ``R`` when None); return the runs that just
        completed (:meth:`record_step` of :meth:`columns`).

        Returns:
            ``[R]`` bool, True for the runs whose last budgeted episode ended at this step.
        """
        return self.record_step(self.columns(batch), 0, runs)

    def columns(self, batch: TensorDictBase) -> StepColumns:
        """What the log reads of a collector batch ``[R', T]`` of ``T`` env steps, as plain
        tensors ``[R', T, ...]``, read once for all its steps."""
        nxt = batch.get("next")
        info = nxt.get("info")
        values = torch.stack(  # [R', T, 1 + terms]: the team reward, then each weighted term
            [
                nxt.get(("agents", "reward"))[..., 0, 0],
                *(info.get(f"reward_{n}") for n in self.components),
            ],
            -1,
        ).to(self._running)
        return StepColumns(
            values,
            nxt.get("done")[..., 0].cpu(),
            info.get("step_count").cpu(),
            info.get("outcome").cpu(),
        )

    def record_step(
        self, columns: StepColumns, t: int, runs: torch.Tensor | None = None
    ) -> torch.Tensor:
        """Account for env step ``t`` of the batch read into ``columns`` (:meth:`columns`), of
        the runs ``runs`` (as :meth:`record`'s); return ``[R]`` bool, the runs whose last
        budgeted episode ended at this step."""
        step = columns.values[:, t]  # [R', 1 + terms]
        done = columns.done[:, t]  # [R']
        if runs is None:
            self._running += step
        else:  # the same sums, in the rows of the runs stepped
            runs = runs.cpu()
            self._running[runs] += step
        stepped = slice(None) if runs is None else runs
        open_ = done & ~self.finished[stepped]  # [R']
        just = torch.zeros(self.runs, dtype=torch.bool)
        if open_.any():
            ended = open_.nonzero().squeeze(-1)  # in the batch
            rows = ended if runs is None else runs[ended]  # in the log
            slots = self.count[rows]
            self._values[rows, slots] = self._running[rows]
            self.lengths[rows, slots] = columns.lengths[ended, t].int()
            self.outcomes[rows, slots] = columns.outcomes[ended, t].to(torch.int8)
            self.count[rows] += 1
            just[rows] = self.count[rows] >= self.budget
        if runs is None:
            self._running.masked_fill_(done[:, None], 0.0)
        else:
            self._running[runs[done]] = 0.0
        return just

    def window_per_run(self, since: torch.Tensor) -> dict[str, torch.Tensor]:
        """Each run's mean of every metric over its episodes recorded since counts ``since``.

        Returns ``{metric: [R]}`` (NaN for runs with no new episode) for return, each reward
        term, length, success and collision rates.
        """
        idx = torch.arange(self.budget)
        mask = (idx >= since[:, None]) & (idx < self.count[:, None])  # [R, E]
        n = mask.sum(1)
        series = {
            "return": self.returns,
            "length": self.lengths,
            "success_rate": self.outcomes == Outcome.SUCCESS,
            "collision_rate": self.outcomes == Outcome.COLLISION,
            **{f"reward_{k}": v for k, v in self.terms.items()},
        }
        empty = torch.full((self.runs,), float("nan"))
        return {
            name: torch.where(n > 0, (values.float() * mask).sum(1) / n.clamp_min(1), empty)
            for name, values in series.items()
        }

    def window(self, since: torch.Tensor) -> dict[str, tuple[float, float, int]]:
        """Mean ± SEM over runs of each run's mean since counts ``since`` ``[R]``.

        Returns ``{metric: (mean, sem, runs counted)}``; runs with no new episode are left out
        (an empty dict when no run has one).
        """
        out: dict[str, tuple[float, float, int]] = {}
        for name, per_run in self.window_per_run(since).items():
            x = per_run[~per_run.isnan()]
            if x.numel() == 0:
                return {}
            out[name] = (float(x.mean()), standard_error(x), int(x.numel()))
        return out

    def state_dict(self) -> dict:
        """Everything needed to continue recording (for checkpoints)."""
        return {
            "returns": self.returns,
            "terms": dict(self.terms),
            "lengths": self.lengths,
            "outcomes": self.outcomes,
            "count": self.count,
            "stopped": self.stopped,
            "ret": self._ret,
            "running_terms": self._terms,
        }

    def load_state_dict(self, state: dict) -> None:
        for name in ("returns", "lengths", "outcomes", "count"):
            getattr(self, name).copy_(state[name])
        # A checkpoint of a training without an env-step budget may predate the flag.
        self.stopped.copy_(state.get("stopped", torch.zeros_like(self.stopped)))
        for name, values in state["terms"].items():
            self.terms[name].copy_(values)
        self._ret.copy_(state["ret"])
        self._terms.copy_(state["running_terms"])

    def save(self, path: str | Path) -> Path:
        """Write the arrays (``returns``, ``reward_<term>``, ``lengths``, ``outcomes``,
        ``count``) to a compressed ``.npz`` file, atomically."""
        arrays = {
            "returns": self.returns.numpy(),
            "lengths": self.lengths.numpy(),
            "outcomes": self.outcomes.numpy(),
            "count": self.count.numpy(),
            **{f"reward_{k}": v.numpy() for k, v in self.terms.items()},
        }
        return save_npz(path, arrays)


EPISODE_ARRAYS = ("returns", "lengths", "outcomes", "count")
"""The arrays every episode log file holds, beside one ``reward_<term>`` per reward term."""


def load_episodes(path: str | Path, runs: int | None = None) -> dict[str, np.ndarray]:
    """The arrays of an episode log file (:meth:`EpisodeLog.save`): ``returns``,
    ``lengths``, ``outcomes`` and each ``reward_<term>`` ``[runs, episodes]``, ``count``
    ``[runs]``; with ``runs``, checked to hold that many runs.

    Raises:
        ArtifactError: naming the file, when it is missing, truncated, not such a log (pickled
            objects are refused, never loaded), or its arrays disagree in shape.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            arrays = {name: archive[name] for name in archive.files}
    except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile) as err:
        raise ArtifactError(path, f"not a readable episode log ({type(err).__name__})") from None
    missing = [k for k in EPISODE_ARRAYS if k not in arrays]
    if missing:
        raise ArtifactError(path, f"not a whole episode log: it lacks {', '.join(missing)}")
    shape = arrays["returns"].shape
    for name, array in arrays.items():
        wanted = shape[:1] if name == "count" else shape
        if len(shape) != 2 or array.shape != wanted:
            raise ArtifactError(path, f"{name} has shape {array.shape}, not {wanted}")
    if runs is not None and shape[0] != runs:
        raise ArtifactError(path, f"holds {shape[0]} runs, where the run's config has {runs}")
    return arrays
