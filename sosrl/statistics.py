"""The statistics sosrl reports, in one place: SEMs, learning curves with SEM bands, the magic
team size and its bootstrap (SPEC §4).

Every SEM is :func:`standard_error`: NaN where a single value gives nothing to estimate a spread
from. Learning curves (:func:`curve_with_sem`) smooth each run first and then take the mean and
SEM over runs. The magic team size (:func:`magic_team_size`) is the size with the best greedy
score; its uncertainty comes from a bootstrap over runs (runs resampled with replacement within
every cell, the argmax taken again). The score interval is a bootstrap of the best of several
cells' means, which leans high (the maximum of noisy means overestimates the best true mean):
read it as the spread of the best score, not a confidence interval for the best size's own
score.

Runs of different cells of a study share their seeds (every cell has the study's ``seed``), so
the cells' samples are paired; intervals that treat them as independent are conservative.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


def standard_error(x: Any) -> float:
    """Standard error of the mean of the values ``x`` (1-D; a tensor, array or list): sample
    standard deviation (ddof = 1) over √n. NaN for fewer than two values, which hold no spread
    to estimate it from (reporting 0 would claim a certainty they do not give)."""
    values = np.asarray(x, dtype=np.float64).reshape(-1)
    if values.size < 2:
        return float("nan")
    return float(values.std(ddof=1) / np.sqrt(values.size))


def moving_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Moving mean over the last axis: ``[..., E]`` → ``[..., E - window + 1]``."""
    if window <= 1:
        return x
    c = np.cumsum(x, axis=-1, dtype=np.float64)  # float32 running sums over 16,000 episodes drift
    c = np.concatenate([np.zeros_like(c[..., :1]), c], axis=-1)
    return (c[..., window:] - c[..., :-window]) / window


def episodes_of_every_run(series: np.ndarray) -> int:
    """How many leading episodes of ``series`` ``[runs, episodes]`` every run has (NaN marks
    the episodes a run did not play: one stopped by an env-step budget)."""
    return int(np.cumprod((~np.isnan(series)).all(0)).sum())


def curve_with_sem(series: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A learning curve of ``series`` ``[runs, episodes]`` (SPEC §4: mean ± SEM over runs).

    Each run's curve is smoothed first (a moving mean over 1/50 of the episodes), then the mean
    and its SEM are taken over runs: the band is the SEM of the smoothed mean, which a
    smoothing of per-episode SEMs would overstate. Returns ``(episode, mean, sem)``; the SEM
    is NaN with a single run (no spread to estimate). Runs stopped by an env-step budget have
    NaN past their last episode: the curve ends where the run with the fewest episodes ends,
    so that every point is a mean over the same runs (the survivors of a longer curve would be
    the runs of the shortest episodes, not a sample of all).
    """
    series = series[:, : episodes_of_every_run(series)]
    runs, episodes = series.shape
    w = max(1, episodes // 50)
    smooth = moving_mean(series, w)
    mean = smooth.mean(0)
    sem = smooth.std(0, ddof=1) / np.sqrt(runs) if runs > 1 else np.full_like(mean, np.nan)
    return np.arange(len(mean)) + w // 2, mean, sem


def curve_over_steps(
    series: np.ndarray, lengths: np.ndarray, budget: int, bins: int = 50
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A learning curve of ``series`` ``[runs, episodes]`` against env steps, for runs that train
    ``budget`` env steps each (``train.env_steps``).

    Each episode counts at the env step where it ended (its run's running sum of ``lengths``
    ``[runs, episodes]``). Each run's mean over every one of ``bins`` equal spans of the budget
    comes first, then the mean and SEM over the runs with an episode ending in that span (NaN
    where none has). NaN in ``series`` marks episodes a run did not play. Returns
    ``(env step at the span's middle, mean, sem)``.
    """
    played = ~np.isnan(series)
    ends = np.cumsum(np.where(played, lengths, 0), axis=1)
    edges = np.linspace(0, budget, bins + 1)
    span = np.clip(np.searchsorted(edges, ends, side="left") - 1, 0, bins - 1)  # [runs, E]
    values = np.where(played, series, 0.0)
    per_run = np.full((series.shape[0], bins), np.nan)
    for b in range(bins):
        inside = played & (span == b)
        n = inside.sum(1)
        per_run[:, b] = np.where(n > 0, (values * inside).sum(1) / np.maximum(n, 1), np.nan)
    counted = (~np.isnan(per_run)).sum(0)  # [bins]
    total = np.nansum(per_run, 0)
    mean = np.where(counted > 0, total / np.maximum(counted, 1), np.nan)
    squares = np.nansum((per_run - mean) ** 2, 0)
    sem = np.where(
        counted > 1, np.sqrt(squares / np.maximum(counted - 1, 1) / np.maximum(counted, 1)), np.nan
    )
    return (edges[:-1] + edges[1:]) / 2, mean, sem


def final_mean(series: np.ndarray) -> float:
    """The mean over runs of each run's mean over the last tenth of its own episodes (at least
    one) of ``series`` ``[runs, episodes]``, NaN past a run's last episode; NaN when no run
    has an episode."""
    played = (~np.isnan(series)).sum(1)  # [runs]
    means = []
    for run, n in enumerate(played):
        if n:
            means.append(series[run, n - max(1, n // 10) : n].mean())
    return float(np.mean(means)) if means else float("nan")


def magic_team_size(
    sizes: Sequence[int], scores: Sequence[np.ndarray], n_boot: int = 2000, seed: int = 0
) -> dict[str, Any]:
    """Best team size by greedy score, with a bootstrap over runs (95 % intervals).

    Args:
        sizes: the team size of each cell.
        scores: each cell's greedy-test score per run, ``[runs]`` (0–100).
        n_boot: bootstrap resamples.
        seed: the bootstrap's generator.

    Returns ``team_size`` (the first of the best), ``tied_sizes``, ``score``,
    ``size_interval_95``, ``score_interval_95`` and ``bootstrap_share`` (how often each size
    won a resample; ties broken at random).
    """
    rng = np.random.default_rng(seed)
    sizes = np.asarray(sizes)
    scores = [np.asarray(s, dtype=np.float64) for s in scores]
    means = np.array([s.mean() for s in scores])
    tied = np.flatnonzero(means == means.max())
    best = int(tied[0])
    boot_sizes, boot_best = [], []
    for _ in range(n_boot):
        s = np.array([rng.choice(x, len(x)).mean() for x in scores])
        winners = np.flatnonzero(s == s.max())
        boot_sizes.append(sizes[int(rng.choice(winners))])  # ties broken at random
        boot_best.append(s.max())
    boot_sizes = np.array(boot_sizes)
    values, counts = np.unique(boot_sizes, return_counts=True)
    return {
        "team_size": int(sizes[best]),
        "tied_sizes": [int(sizes[i]) for i in tied],
        "score": float(means[best]),
        "size_interval_95": [
            int(np.percentile(boot_sizes, 2.5, method="nearest")),
            int(np.percentile(boot_sizes, 97.5, method="nearest")),
        ],
        "score_interval_95": [
            float(np.percentile(boot_best, 2.5)),
            float(np.percentile(boot_best, 97.5)),
        ],
        "bootstrap_share": {int(v): float(n / n_boot) for v, n in zip(values, counts, strict=True)},
    }


def best_sizes(magic: dict[str, Any]) -> str:
    """The best team size of :func:`magic_team_size`, or every size tied for best: a tie has
    no single best size (all sizes at a score of 0, early in a study, tie)."""
    tied = magic["tied_sizes"]
    return str(magic["team_size"]) if len(tied) == 1 else "tie: " + ", ".join(map(str, tied))
