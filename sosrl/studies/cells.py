"""What a study's report reads: the finished cells of a study directory, in grid order."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sosrl.config import ConfigError, load_yaml
from sosrl.rundir.layout import CONFIG, EPISODES, EVAL, EVAL_TABLE
from sosrl.rundir.read import greedy_scores, read_eval_table, read_run_config
from sosrl.studies.layout import CELL_VALUES, STUDY_RECORD, cell_dirs, cell_summary
from sosrl.trainers.episodes import load_episodes


@dataclass
class CellData:
    """What the report reads from one finished cell."""

    id: str
    values: dict[str, Any]
    """The cell's grid values, e.g. ``{"n_agents": 3, "env.w_f": 10}``."""
    n_agents: int
    returns: np.ndarray
    """``[runs, episodes]``; NaN past a run's last episode (a run stopped by
    ``train.env_steps``)."""
    components: dict[str, np.ndarray]
    """Each reward term's per-episode sum, ``[runs, episodes]`` (NaN likewise)."""
    greedy_score: np.ndarray
    """``[runs]`` each run's greedy-test score, 0–100 (box-pushing: 100 on success; self-assembly:
    R_goal)."""
    rows: list[dict]
    """The cell's evaluation table."""
    run_dir: Path
    lengths: np.ndarray | None = None
    """Each episode's env steps, ``[runs, episodes]``."""
    step_budget: int = 0
    """``train.env_steps`` (0: none)."""


def read_study(study_dir: Path) -> tuple[dict, list[CellData]]:
    """The study record (``study.yaml``) and every finished cell, in grid order."""
    marker = study_dir / STUDY_RECORD
    if not marker.is_file():
        raise ConfigError("STUDY_DIR", str(study_dir), "no study.yaml: not a study directory")
    record = load_yaml(marker)
    cells = []
    for run_dir in sorted(cell_dirs(study_dir), key=_sort_key):
        if not (run_dir / EVAL / f"{EVAL_TABLE}.json").is_file():
            continue  # not finished
        cells.append(read_cell(run_dir))
    if not cells:
        raise ConfigError("STUDY_DIR", str(study_dir), "no finished cell to report on")
    return record, cells


def read_cell(run_dir: Path) -> CellData:
    """One finished cell's config, episodes, greedy scores and evaluation table."""
    cfg = read_run_config(run_dir / CONFIG)
    summary = cell_summary(run_dir, cfg)
    rows = read_eval_table(run_dir)
    episodes = load_episodes(run_dir / EPISODES, cfg.train.runs)
    count = episodes["count"]
    return CellData(
        id=run_dir.name,
        values=cell_values(run_dir),
        n_agents=cfg.n_agents,
        returns=_played(episodes["returns"], count),
        components={
            k.removeprefix("reward_"): _played(episodes[k], count)
            for k in episodes
            if k.startswith("reward_")
        },
        greedy_score=greedy_scores(summary),
        rows=rows,
        run_dir=run_dir,
        lengths=episodes["lengths"],
        step_budget=cfg.train.env_steps,
    )


def _played(series: np.ndarray, count: np.ndarray) -> np.ndarray:
    """``series`` ``[runs, episodes]`` as floats, NaN past each run's ``count`` ``[runs]``."""
    unplayed = np.arange(series.shape[1]) >= count[:, None]
    return np.where(unplayed, np.nan, series.astype(np.float64))


def cell_values(run_dir: Path) -> dict[str, Any]:
    """A cell's grid values, from its ``cell.yaml``."""
    path = run_dir / CELL_VALUES
    if not path.is_file():
        raise ConfigError("STUDY_DIR", str(run_dir), "a cell without cell.yaml")
    return load_yaml(path, empty_ok=False)


def _sort_key(run_dir: Path) -> tuple:
    if not (run_dir / CELL_VALUES).is_file():
        return ()
    values = cell_values(run_dir).items()
    return tuple((k, v if isinstance(v, (int, float)) else str(v)) for k, v in values)
