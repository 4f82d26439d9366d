"""Goal fraction per episode window, beside a reference: a re-implementation against a paper's logs.

A *window table* holds, for each of several runs, the fraction of episodes of each window
(``[start, end)`` in episodes, 0-based) that reached the goal (SPEC §4: the box-pushing
success). It is written as a wide CSV, one row a window and one column a run::

    window_start,window_end,seed1,seed2,...
    0,250,0.000,0.004,...

A run that has not played every episode of a window (stopped by ``train.env_steps``) has an
empty cell there. The reference sosrl ships, ``docs/data/authors_dqn_pytorch_n5_windows.csv``,
is such a table of the authors' own logged training (docs/box_pushing.md, "Parity with the
authors' logs"); the tables :func:`compare` writes for run directories are too, so any run can
serve as the reference of another.

:func:`summarise` reduces a table to per-window statistics over runs (mean, SEM, min, quartiles,
max, runs at ≥ 50 % goals); :func:`compare` sets each run directory's summary beside the
reference's, window by window, says whether its mean lies within the reference runs' range, and
draws both.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sosrl.config import ConfigError
from sosrl.envs.step import Outcome
from sosrl.errors import ArtifactError
from sosrl.files import atomic_write, make_folder, write_table, write_text
from sosrl.rundir.layout import CONFIG, EPISODES, SUMMARY
from sosrl.rundir.read import greedy_scores, read_run_config, read_summary
from sosrl.statistics import standard_error
from sosrl.studies.figures import pyplot
from sosrl.trainers.episodes import load_episodes

HALF = 0.5  # a run "converged" in a window at ≥ 50 % goals (the and the paper's split)


def windows_of(episodes: int, size: int) -> np.ndarray:
    """``[W, 2]`` the ``[start, end)`` of the whole windows of ``size`` in ``episodes``."""
    starts = np.arange(0, episodes - size + 1, size)
    return np.stack([starts, starts + size], axis=1)


def goal_fractions(goal: np.ndarray, played: np.ndarray, windows: np.ndarray) -> np.ndarray:
    """Each run's goal fraction in each window.

    Args:
        goal: ``[runs, episodes]`` bool, the episodes that reached the goal.
        played: ``[runs]`` how many leading episodes each run played.
        windows: ``[W, 2]`` ``[start, end)`` in episodes.

    Returns ``[runs, W]``: NaN where a run did not play the whole window.
    """
    out = np.full((goal.shape[0], len(windows)), np.nan)
    for w, (start, end) in enumerate(windows):
        whole = played >= end
        if end <= goal.shape[1]:
            out[whole, w] = goal[whole, start:end].mean(1)
    return out


def summarise(fractions: np.ndarray, windows: np.ndarray) -> list[dict[str, Any]]:
    """Per window of ``fractions`` ``[runs, W]``: the runs that played it, and the mean, SEM,
    min, quartiles and max over them of the goal fraction (%), and how many were at ≥ 50 %."""
    rows = []
    for w, (start, end) in enumerate(windows):
        x = fractions[:, w]
        x = x[~np.isnan(x)] * 100.0
        row: dict[str, Any] = {"window_start": int(start), "window_end": int(end), "runs": x.size}
        if x.size:
            q = np.percentile(x, [0, 25, 50, 75, 100])
            stats = dict(zip(("min", "q25", "median", "q75", "max"), q, strict=True))
            row |= {"mean": x.mean(), "sem": standard_error(x), **stats}
            row["runs_ge_50"] = int((x >= HALF * 100).sum())
        rows.append(_rounded(row))
    return rows


def _rounded(row: dict[str, Any]) -> dict[str, Any]:
    return {k: round(float(v), 2) if isinstance(v, float) else v for k, v in row.items()}


def write_windows(path: Path, windows: np.ndarray, fractions: np.ndarray, names: Sequence[str]):
    """``fractions`` ``[runs, W]`` as a wide window table (module docstring) into ``path``."""
    buf = io.StringIO()
    out = csv.writer(buf, lineterminator="\n")
    out.writerow(["window_start", "window_end", *names])
    for w, (start, end) in enumerate(windows):
        cells = [
            "" if math.isnan(v) else f"{v:.4f}".rstrip("0").rstrip(".") for v in fractions[:, w]
        ]
        out.writerow([int(start), int(end), *cells])
    return write_text(path, buf.getvalue())


def read_windows(path: str | Path) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """A wide window table: ``(windows [W, 2], fractions [runs, W], run names)``.

    Raises:
        ArtifactError: naming the file and what is wrong (a missing column, a value that is not
            a fraction in [0, 1], windows that overlap or are empty).
    """
    path = Path(path)
    try:
        rows = list(csv.reader(io.StringIO(path.read_text())))
    except (OSError, UnicodeDecodeError) as err:
        raise ArtifactError(path, f"not a readable window table ({type(err).__name__})") from None
    rows = [r for r in rows if r]
    if not rows or rows[0][:2] != ["window_start", "window_end"] or len(rows[0]) < 3:
        raise ArtifactError(
            path,
            "not a window table: the header must be window_start, "
            "window_end, then one column a run",
        )
    names, body = rows[0][2:], rows[1:]
    if not body:
        raise ArtifactError(path, "a window table without windows")
    windows = np.zeros((len(body), 2), dtype=np.int64)
    fractions = np.full((len(names), len(body)), np.nan)
    for w, row in enumerate(body):
        line = w + 2
        if len(row) != len(names) + 2:
            raise ArtifactError(
                path, f"line {line} has {len(row)} values, the header {len(names) + 2}"
            )
        try:
            windows[w] = int(row[0]), int(row[1])
            values = [float(v) if v.strip() else math.nan for v in row[2:]]
        except ValueError:
            raise ArtifactError(path, f"line {line} holds a value that is not a number") from None
        if not all(math.isnan(v) or 0.0 <= v <= 1.0 for v in values):
            raise ArtifactError(path, f"line {line} holds a goal fraction outside [0, 1]")
        fractions[:, w] = values
    starts, ends = windows[:, 0], windows[:, 1]
    if (starts < 0).any() or (ends <= starts).any() or (starts[1:] < ends[:-1]).any():
        raise ArtifactError(path, "its windows must be non-empty, in order, and not overlap")
    return windows, fractions, names


LAST = 50  # the episodes that say how a run ends its training


def ends(outcomes: np.ndarray, played: np.ndarray, last: int = LAST) -> dict[str, np.ndarray]:
    """How each run ended its training, over its ``last`` played episodes (all, if fewer):
    ``stuck`` ``[runs]`` bool, half or more of them at the step limit (a time-out loop); and
    ``converged``, 80 % or more of them at the goal. ``outcomes`` ``[runs, episodes]``."""
    stuck, converged = np.zeros(len(played), bool), np.zeros(len(played), bool)
    for r, n in enumerate(played):
        tail = outcomes[r, max(0, n - last) : n]
        if tail.size:
            stuck[r] = (tail == Outcome.TIME_LIMIT).mean() >= 0.5
            converged[r] = (tail == Outcome.SUCCESS).mean() >= 0.8
    return {"stuck": stuck, "converged": converged}


def run_windows(run_dir: Path, windows: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
    """A run directory's (a training's or a study cell's) goal fraction ``[runs, W]`` in each
    of ``windows``, from its ``episodes.npz``, and how its runs ended: how many ran, were stuck
    or converged (:func:`ends`), their episodes, and the greedy score where it has one."""
    if not (run_dir / EPISODES).is_file():
        raise ConfigError("RUN_DIR", str(run_dir), f"no {EPISODES}: not a run directory")
    cfg = read_run_config(run_dir / CONFIG)
    if cfg.task != "box_pushing":
        raise ConfigError(
            "RUN_DIR", str(run_dir), f"a {cfg.task} run: goal fractions are box-pushing's"
        )
    log = load_episodes(run_dir / EPISODES, cfg.train.runs)
    played = log["count"]
    end = ends(log["outcomes"], played)
    facts: dict[str, Any] = {
        "runs": cfg.train.runs,
        "stuck": int(end["stuck"].sum()),
        "converged": int(end["converged"].sum()),
        "episodes_min": int(played.min()),
        "episodes_max": int(played.max()),
    }
    if (run_dir / SUMMARY).is_file():
        scores = greedy_scores(read_summary(run_dir / SUMMARY, cfg))
        facts |= {"greedy": round(float(scores.mean()), 2), "greedy_sem": _sem(scores)}
    return goal_fractions(log["outcomes"] == Outcome.SUCCESS, played, windows), facts


def _sem(x: np.ndarray) -> float:
    return round(standard_error(x), 2)


def compare(
    run_dirs: Sequence[Path],
    reference: Path,
    out: Path,
    labels: Sequence[str] = (),
    reference_label: str = "reference",
) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Each run directory's goal fraction per window beside the reference table's.

    Writes into ``out``: ``goal_windows.csv`` (and ``.json``), one row per source and window
    with :func:`summarise`'s statistics and, for each run directory, ``within_range`` (its mean
    lies within the reference runs' min–max) and ``z`` (its mean minus the reference's, in
    SEMs of the difference); ``runs.csv`` (and ``.json``), how each run directory's runs ended
    (:func:`run_windows`); ``<label>_windows.csv``, each run directory's own window table; and
    ``goal_windows.png``. Returns ``(window rows, run rows)``.

    A window is summarised over the runs that played all of it: with an env-step budget, the
    late windows hold only the runs of the shortest episodes, which are the better ones.
    """
    windows, ref, _ = read_windows(reference)
    labels = list(labels) or [Path(d).name for d in run_dirs]
    if len(labels) != len(run_dirs):
        raise ConfigError("--label", labels, f"{len(labels)} labels for {len(run_dirs)} runs")
    if any(not label or "/" in label or label.startswith(".") for label in labels):
        raise ConfigError(
            "--label", labels, "a label names a file: not empty, no '/', no leading '.'"
        )
    if len(set(labels)) != len(labels) or reference_label in labels:
        raise ConfigError(
            "--label",
            labels,
            f"labels must differ from each other and from the reference's ({reference_label!r})",
        )
    ours = [run_windows(Path(d), windows) for d in run_dirs]  # every input read before writing
    make_folder(out)
    ref_rows = summarise(ref, windows)
    rows = [{"source": reference_label, **r} for r in ref_rows]
    runs = [{"source": label, **facts} for label, (_, facts) in zip(labels, ours, strict=True)]
    write_table(runs, out / "runs")
    for label, (fractions, _) in zip(labels, ours, strict=True):
        write_windows(out / f"{label}_windows.csv", windows, fractions, _run_names(fractions))
        for mine, theirs in zip(summarise(fractions, windows), ref_rows, strict=True):
            rows.append({"source": label, **mine, **_against(mine, theirs)})
    write_table(rows, out / "goal_windows")
    figure = draw(rows, reference_label, labels)
    atomic_write(out / "goal_windows.png", lambda f: figure.savefig(f, format="png", dpi=110))
    return rows, runs


def _run_names(fractions: np.ndarray) -> list[str]:
    return [f"run{r}" for r in range(fractions.shape[0])]


def _against(mine: dict[str, Any], theirs: dict[str, Any]) -> dict[str, Any]:
    """Where a window's mean lies against the reference's in that window."""
    if not mine["runs"] or not theirs["runs"]:
        return {"within_range": "", "z": ""}
    inside = theirs["min"] <= mine["mean"] <= theirs["max"]
    spread = math.hypot(_zero_if_nan(mine["sem"]), _zero_if_nan(theirs["sem"]))
    z = (mine["mean"] - theirs["mean"]) / spread if spread > 0 else math.nan
    return {"within_range": inside, "z": round(z, 2)}


def _zero_if_nan(x: float) -> float:
    return 0.0 if math.isnan(x) else x


def _column(key: str, rows: Sequence[dict[str, Any]]) -> np.ndarray:
    return np.array([r[key] for r in rows], dtype=float)


def draw(rows: Sequence[dict[str, Any]], reference_label: str, labels: Sequence[str]):
    """The reference's median, interquartile range and range as bands, each run directory's
    mean ± SEM as a line, against the episode at each window's middle."""
    fig, ax = pyplot().subplots(figsize=(8, 5))
    ref = [r for r in rows if r["source"] == reference_label and r["runs"]]
    x = np.array([(r["window_start"] + r["window_end"]) / 2 for r in ref])
    n = max(r["runs"] for r in ref)
    ax.fill_between(
        x, _column("min", ref), _column("max", ref), color="0.85", label=f"{reference_label}: range"
    )
    ax.fill_between(
        x, _column("q25", ref), _column("q75", ref), color="0.65", label="interquartile range"
    )
    ax.plot(x, _column("median", ref), color="0.3", lw=1.5, label=f"median ({n} runs)")
    ax.plot(x, _column("mean", ref), color="k", lw=1, ls="--", label="mean")
    for label in labels:
        mine = [r for r in rows if r["source"] == label and r["runs"]]
        xs = np.array([(r["window_start"] + r["window_end"]) / 2 for r in mine])
        mean, sem = _column("mean", mine), np.nan_to_num(_column("sem", mine))
        runs = max((r["runs"] for r in mine), default=0)
        (line,) = ax.plot(xs, mean, marker="o", ms=3, label=f"{label}: mean ± SEM ({runs} runs)")
        ax.fill_between(xs, mean - sem, mean + sem, color=line.get_color(), alpha=0.25)
    ax.set(
        xlabel="episode",
        ylabel="episodes reaching the goal (%)",
        ylim=(-2, 102),
        title="Goal fraction per episode window",
    )
    ax.legend(fontsize=8, loc="lower right")
    return fig
