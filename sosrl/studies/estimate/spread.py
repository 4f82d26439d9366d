"""How far a cell's runs end apart, and what its training costs with its finished runs dropped.

A training runs until its slowest run has played its episodes, and with ``train.drop_finished``
(:mod:`sosrl.trainers.compact`) the runs that have finished stop costing: the cell steps all its
runs until half have finished, then the other half, and so on down to its slowest run alone.
Its price is then the sum of those stretches, each at the cost of an env step of the runs it
steps. The runs' env steps come from the same cell of a finished smaller scale of the study
(:func:`smaller_scale_log`): each run's own episode lengths, extended to the budget at the mean
length of its last :data:`WINDOW` episodes (:func:`steps_to_budget`). Without one, the estimate
prices a cell's mean run, and says so.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sosrl.studies.layout import cell_dir, trained
from sosrl.trainers.compact import CHECK_EVERY
from sosrl.trainers.episodes import load_episodes

WINDOW = 250
"""Episodes at the end of a run's log whose mean length extends it to the budget."""


def smaller_scale_log(study_dir: Path, cell_id: str) -> Path | None:
    """The episode log of the cell ``cell_id`` in another scale of this study beside
    ``study_dir`` (``<name>-<scale>``), trained there: of several, the one whose runs played
    the most episodes. None when there is none."""
    name = study_dir.name.rsplit("-", 1)[0]
    best, most = None, 0
    for other in sorted(study_dir.parent.glob(f"{name}-*")):
        run = cell_dir(other, cell_id)
        if other == study_dir or not trained(run) or not (run / "episodes.npz").is_file():
            continue
        played = int(load_episodes(run / "episodes.npz")["count"].sum())
        if played > most:
            best, most = run / "episodes.npz", played
    return best


def steps_to_budget(path: Path, episodes: int) -> np.ndarray:
    """Each run's env steps to play ``episodes`` episodes ``[R]``, from the episode log
    ``path``: exact for a run that played them, else its steps so far plus the episodes left
    at the mean length of its last :data:`WINDOW`."""
    log = load_episodes(path)
    lengths, counts = log["lengths"].astype(np.float64), log["count"]
    steps = []
    for row, count in zip(lengths, counts, strict=True):
        played = row[: min(int(count), episodes)]
        left = episodes - len(played)
        recent = played[-WINDOW:].mean() if len(played) else np.nan
        steps.append(played.sum() + left * recent)
    return np.asarray(steps)


def at_runs(steps: np.ndarray, runs: int) -> np.ndarray:
    """``steps`` of another number of runs as ``runs`` runs, sorted: run ``i`` takes the
    ``(i + ½) / runs`` quantile, a value of ``steps`` itself (as many runs give ``steps``
    sorted; as many or more keep its slowest)."""
    return np.quantile(steps, (np.arange(runs) + 0.5) / runs, method="inverted_cdf")


def stretches(steps: np.ndarray, share: float, every: int = CHECK_EVERY) -> list[tuple[float, int]]:
    """The training of runs that end after ``steps`` env steps ``[R]``, finished runs dropped
    as the trainer drops them (a look every ``every`` env steps; dropped once at most
    ``share`` of those stepped are unfinished; never with ``share`` 0): ``[(env steps,
    runs stepped)]``, stretch by stretch."""
    end, stepped, at, out = float(steps.max()), len(steps), 0.0, []
    while at < end:
        upto = min(end, (at // every + 1) * every)
        if out and out[-1][1] == stepped:
            out[-1] = (out[-1][0] + upto - at, stepped)
        else:
            out.append((upto - at, stepped))
        at = upto
        unfinished = int((steps > at).sum())
        if share > 0 and 0 < unfinished < stepped and unfinished <= share * stepped:
            stepped = unfinished
    return out


def per_step_at(runs: int, full: int, at_full: float, at_one: float) -> float:
    """The seconds of an env step of ``runs`` runs, between those of ``full`` runs and of one
    run (measured both): linear in the runs stepped, as the trainer's step is (docs/studies.md,
    "Estimating a study")."""
    if full <= 1:
        return at_full
    return at_one + (at_full - at_one) * (runs - 1) / (full - 1)
