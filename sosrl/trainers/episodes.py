"""Per-run, per-episode records of a training (SPEC §4 learning stability, §5 outputs).

:class:`EpisodeLog` watches every collector step of the ``R`` worlds (one per run) and, when a
world's episode ends, writes that episode's return, reward terms, length and outcome into arrays
``[R, episodes]``. Episodes past a run's budget are not recorded. The arrays are saved as one
compressed ``.npz`` file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from tensordict import TensorDictBase

from sosrl.envs.outcome import Outcome


class EpisodeLog:
    """Episode records of ``runs`` runs with ``budget`` episodes each.

    Args:
        runs: R.
        budget: episodes per run.
        components: names of the reward terms found as ``("info", "reward_<name>")``.
    """

    def __init__(self, runs: int, budget: int, components: tuple[str, ...]):
        self.runs, self.budget, self.components = runs, budget, components
        self.returns = torch.zeros(runs, budget)
        self.terms = {name: torch.zeros(runs, budget) for name in components}
        self.lengths = torch.zeros(runs, budget, dtype=torch.int32)
        self.outcomes = torch.zeros(runs, budget, dtype=torch.int8)
        self.count = torch.zeros(runs, dtype=torch.long)
        self._ret = torch.zeros(runs)
        self._terms = torch.zeros(runs, len(components))

    @property
    def finished(self) -> torch.Tensor:
        """``[R]`` bool: runs that have completed their budget."""
        return self.count >= self.budget

    def record(self, batch: TensorDictBase) -> torch.Tensor:
        """Account for one collector step ``[R, 1]``; return the runs that just completed.

        Returns:
            ``[R]`` bool, True for the runs whose last budgeted episode ended at this step.
        """
        nxt = batch.get("next")
        reward = nxt.get(("agents", "reward"))[:, 0, 0, 0].float().cpu()  # team reward
        terms = torch.stack(
            [nxt.get(("info", f"reward_{n}"))[:, 0].float().cpu() for n in self.components], -1
        )
        self._ret += reward
        self._terms += terms
        done = nxt.get("done")[:, 0, 0].cpu()
        open_ = done & ~self.finished
        if open_.any():
            runs = open_.nonzero().squeeze(-1)
            slots = self.count[runs]
            self.returns[runs, slots] = self._ret[runs]
            for i, name in enumerate(self.components):
                self.terms[name][runs, slots] = self._terms[runs, i]
            self.lengths[runs, slots] = nxt.get(("info", "step_count"))[:, 0].cpu()[runs].int()
            self.outcomes[runs, slots] = (
                nxt.get(("info", "outcome"))[:, 0].cpu()[runs].to(torch.int8)
            )
            before = self.finished.clone()
            self.count[runs] += 1
            just = self.finished & ~before
        else:
            just = torch.zeros(self.runs, dtype=torch.bool)
        self._ret[done] = 0.0
        self._terms[done] = 0.0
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
            sem = float(x.std(unbiased=True) / x.numel() ** 0.5) if x.numel() > 1 else 0.0
            out[name] = (float(x.mean()), sem, int(x.numel()))
        return out

    def state_dict(self) -> dict:
        """Everything needed to continue recording (for checkpoints)."""
        return {
            "returns": self.returns,
            "terms": dict(self.terms),
            "lengths": self.lengths,
            "outcomes": self.outcomes,
            "count": self.count,
            "ret": self._ret,
            "running_terms": self._terms,
        }

    def load_state_dict(self, state: dict) -> None:
        for name in ("returns", "lengths", "outcomes", "count"):
            getattr(self, name).copy_(state[name])
        for name, values in state["terms"].items():
            self.terms[name].copy_(values)
        self._ret.copy_(state["ret"])
        self._terms.copy_(state["running_terms"])

    def save(self, path: str | Path) -> Path:
        """Write the arrays (``returns``, ``reward_<term>``, ``lengths``, ``outcomes``,
        ``count``) to a compressed ``.npz`` file."""
        path = Path(path)
        arrays = {
            "returns": self.returns.numpy(),
            "lengths": self.lengths.numpy(),
            "outcomes": self.outcomes.numpy(),
            "count": self.count.numpy(),
            **{f"reward_{k}": v.numpy() for k, v in self.terms.items()},
        }
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, **arrays)
        tmp.replace(path)
        return path
