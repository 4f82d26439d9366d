"""A study's report: the paper's figure types as PNG, tables, the magic team size, report.md.

Figures (SPEC §5), each drawn when the study's grid allows it:

* ``learning_curves.png`` — per-episode return, mean ± SEM band over runs, one line per cell;
* ``quality_vs_team_size.png`` — greedy score (quality of knowledge) against team size, one line
  per value of the other grid keys (for a ``env.w_f`` grid this is the W_f sensitivity figure);
* ``w_f_sensitivity.png`` — greedy score against W_f, one line per team size;
* ``transfer_curves.png`` — transfer score against #Ts, one line per #Tr, at the first noise level;
* ``transfer_heatmap.png`` — the #Tr × #Ts matrix of transfer scores;
* ``trajectory.png`` — the motion trace of a successful greedy episode (best cell).

The statistics behind them (curves with SEM bands, the magic team size and its bootstrap) are in
:mod:`sosrl.studies.statistics`.
"""

from __future__ import annotations

import json
import shutil
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sosrl.config import ConfigError
from sosrl.evaluation.report_tables import standard_error, write_table
from sosrl.experiment import load_config
from sosrl.studies.statistics import best_sizes, curve_with_sem, magic_team_size


@dataclass
class CellData:
    """What the report reads from one finished cell."""

    id: str
    values: dict[str, Any]
    n_agents: int
    returns: np.ndarray
    """``[runs, episodes]``."""
    components: dict[str, np.ndarray]
    """Each reward term's per-episode sum, ``[runs, episodes]``."""
    greedy_score: np.ndarray
    """``[runs]`` each run's greedy-test score, 0–100 (box-pushing: 100 on success; self-assembly:
    R_goal)."""
    rows: list[dict]
    """The cell's evaluation table."""
    run_dir: Path


def read_study(study_dir: Path) -> tuple[dict, list[CellData]]:
    """The study record and every finished cell, in grid order."""
    import yaml

    marker = study_dir / "study.yaml"
    if not marker.is_file():
        raise ConfigError("STUDY_DIR", str(study_dir), "no study.yaml: not a study directory")
    record = yaml.safe_load(marker.read_text())
    cells = []
    for run_dir in sorted((study_dir / "cells").glob("*"), key=_sort_key):
        if not (run_dir / "eval" / "results.json").is_file():
            continue  # not finished
        cfg = load_config(str(run_dir / "config.yaml"))
        summary = json.loads((run_dir / "summary.json").read_text())
        rows = json.loads((run_dir / "eval" / "results.json").read_text())
        episodes = np.load(run_dir / "episodes.npz")
        cells.append(
            CellData(
                id=run_dir.name,
                values=_values(run_dir),
                n_agents=cfg.n_agents,
                returns=episodes["returns"],
                components={
                    k.removeprefix("reward_"): episodes[k]
                    for k in episodes.files
                    if k.startswith("reward_")
                },
                greedy_score=_greedy_scores(summary),
                rows=rows,
                run_dir=run_dir,
            )
        )
    if not cells:
        raise ConfigError("STUDY_DIR", str(study_dir), "no finished cell to report on")
    return record, cells


def _greedy_scores(summary: dict) -> np.ndarray:
    greedy = summary["greedy"]
    if "score_per_run" in greedy:
        return np.array(greedy["score_per_run"], dtype=float)
    return 100.0 * (np.array(greedy["outcome"]) == 1)


def _values(run_dir: Path) -> dict[str, Any]:
    import yaml

    path = run_dir / "cell.yaml"
    if not path.is_file():
        raise ConfigError("STUDY_DIR", str(run_dir), "a cell without cell.yaml")
    return yaml.safe_load(path.read_text())


def _sort_key(run_dir: Path) -> tuple:
    if not (run_dir / "cell.yaml").is_file():
        return ()
    values = _values(run_dir).items()
    return tuple((k, v if isinstance(v, (int, float)) else str(v)) for k, v in values)


def _label(values: dict[str, Any], skip: str | None = None) -> str:
    return ", ".join(f"{k.split('.')[-1]} = {v}" for k, v in values.items() if k != skip) or "all"


def _groups(cells: list[CellData], key: str) -> dict[str, list[CellData]]:
    """Cells grouped by every grid value except ``key``."""
    out: dict[str, list[CellData]] = defaultdict(list)
    for c in cells:
        out[_label(c.values, key)].append(c)
    return out


def _plot_curve(ax, series: np.ndarray, label: str) -> None:
    x, mean, sem = curve_with_sem(series)
    ax.plot(x, mean, label=label)
    ax.fill_between(x, mean - sem, mean + sem, alpha=0.2)


def make_report(study_dir: Path) -> Path:
    """Write figures, tables and ``report.md`` into ``study_dir/report``; returns that folder."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    record, cells = read_study(study_dir)
    out = study_dir / "report"
    out.mkdir(exist_ok=True)
    figures: list[tuple[str, str]] = []
    grid_keys = list(cells[0].values)

    # Learning curves with SEM bands.
    fig, ax = plt.subplots(figsize=(8, 5))
    for c in cells:
        _plot_curve(ax, c.returns, _label(c.values))
    ax.set(xlabel="episode", ylabel="return (mean ± SEM over runs)", title="Learning curves")
    ax.legend(fontsize=8)
    figures.append(_save(fig, out / "learning_curves.png", "Learning curves"))

    # Each reward term's learning curve (mean ± SEM over runs, SPEC §4).
    names = list(cells[0].components)
    if names:
        fig, axes = plt.subplots(1, len(names), figsize=(4 * len(names), 3.6), squeeze=False)
        for ax, name in zip(axes[0], names, strict=True):
            for c in cells:
                _plot_curve(ax, c.components[name], _label(c.values))
            ax.set(xlabel="episode", title=f"{name} term (mean ± SEM over runs)")
        axes[0][0].legend(fontsize=7)
        figures.append(_save(fig, out / "reward_terms.png", "Reward terms"))

    # Quality of knowledge against team size.
    summary_rows = []
    for c in cells:
        x = c.greedy_score
        summary_rows.append(
            {
                "cell": c.id,
                **c.values,
                "runs": len(x),
                "greedy_score": float(x.mean()),
                "greedy_sem": standard_error(x),
                "final_return": float(c.returns[:, -max(1, c.returns.shape[1] // 10) :].mean()),
            }
        )
    by_cell = {r["cell"]: r for r in summary_rows}
    # Total, rotation and total-without-rotation reward (the paper's self-assembly figure).
    if "rotation" in cells[0].components:
        fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
        for c in cells:
            rot = c.components["rotation"]
            for ax, series in zip(axes, (c.returns, rot, c.returns - rot), strict=True):
                _plot_curve(ax, series, _label(c.values))
        for ax, title in zip(
            axes, ("total reward", "rotation reward", "total without rotation reward"), strict=True
        ):
            ax.set(xlabel="episode", title=title)
        axes[0].legend(fontsize=7)
        figures.append(_save(fig, out / "reward_split.png", "Total and rotation reward"))

    # Quality of knowledge against team size, and against W_f (SPEC §4).
    views = [
        (
            "n_agents",
            "team size N",
            "Quality of knowledge vs team size",
            "quality_vs_team_size.png",
            "Quality of knowledge",
        ),
        ("env.w_f", "W_f", "Rotation-reward sensitivity", "w_f_sensitivity.png", "W_f sensitivity"),
    ]
    for key, xlabel, title, name, caption in views:
        if key in grid_keys:
            fig = _score_figure(plt, cells, by_cell, key, xlabel, title)
            figures.append(_save(fig, out / name, caption))

    # Transfer curves and heat map at the first noise level.
    transfer = [dict(r, cell=c.id) for c in cells for r in c.rows if r["test"] == "transfer"]
    if transfer:
        group_of = {c.id: _label(c.values, "n_agents") for c in cells}
        noise = transfer[0]["noise"]
        at = [r for r in transfer if r["noise"] == noise]
        groups = list(dict.fromkeys(group_of[r["cell"]] for r in at))
        fig, ax = plt.subplots(figsize=(7, 4.5))
        for group in groups:
            rows = [r for r in at if group_of[r["cell"]] == group]
            for tr in sorted({r["trained"] for r in rows}):
                pts = sorted(
                    (r["tested"], r["score_mean"], r["score_sem"])
                    for r in rows
                    if r["trained"] == tr
                )
                label = f"#Tr = {tr}" + (f", {group}" if len(groups) > 1 else "")
                ax.errorbar(
                    [p[0] for p in pts],
                    [p[1] for p in pts],
                    yerr=[p[2] for p in pts],
                    marker="o",
                    capsize=3,
                    label=label,
                )
        ax.set(
            xlabel="#Ts (test team size)",
            ylabel="score, 0–100 (mean ± SEM over sets)",
            title=f"Transfer across team sizes, noise p = {noise}",
            ylim=(-5, 105),
        )
        ax.legend(fontsize=7)
        figures.append(_save(fig, out / "transfer_curves.png", "Transfer curves"))
        for i, group in enumerate(groups):
            rows = [r for r in at if group_of[r["cell"]] == group]
            name = "transfer_heatmap.png" if len(groups) == 1 else f"transfer_heatmap_{i}.png"
            fig = _heatmap(
                plt,
                rows,
                f"Transfer score (%), p = {noise}" + (f", {group}" if len(groups) > 1 else ""),
            )
            figures.append(
                _save(
                    fig,
                    out / name,
                    "Transfer heat map" + (f" ({group})" if len(groups) > 1 else ""),
                )
            )

    # A successful greedy trajectory: the best cell's.
    best = max(cells, key=lambda c: c.greedy_score.mean())
    if (best.run_dir / "trajectory.png").is_file():
        shutil.copyfile(best.run_dir / "trajectory.png", out / "trajectory.png")
        figures.append(("trajectory.png", f"Greedy trajectory ({best.id})"))

    write_table(summary_rows, out / "cells")
    if transfer:
        write_table(transfer, out / "transfer")
    magic = (
        {label: magic_team_size(group) for label, group in _groups(cells, "n_agents").items()}
        if "n_agents" in grid_keys
        else {}
    )
    (out / "magic_team_size.json").write_text(json.dumps(magic, indent=2) + "\n")
    no_sets = [c.id for c in cells if not any(r["test"] == "transfer" for r in c.rows)]
    _write_markdown(out, record, summary_rows, transfer, magic, figures, no_sets)
    _figures_to_tensorboard(study_dir, out, figures)
    return out


def _heatmap(plt, rows: list[dict], title: str):
    """The #Tr × #Ts matrix of transfer scores of one group of cells."""
    trained = sorted({r["trained"] for r in rows})
    tested = sorted({r["tested"] for r in rows})
    grid = np.full((len(trained), len(tested)), np.nan)
    for r in rows:
        grid[trained.index(r["trained"]), tested.index(r["tested"])] = r["score_mean"]
    fig, ax = plt.subplots(figsize=(6, 5))
    im = ax.imshow(grid, origin="lower", vmin=0, vmax=100, cmap="viridis", aspect="auto")
    ax.set_xticks(range(len(tested)), tested)
    ax.set_yticks(range(len(trained)), trained)
    for i in range(len(trained)):
        for j in range(len(tested)):
            if not np.isnan(grid[i, j]):
                ax.text(
                    j,
                    i,
                    f"{grid[i, j]:.0f}",
                    ha="center",
                    va="center",
                    fontsize=7,
                    color="white" if grid[i, j] < 60 else "black",
                )
    ax.set(xlabel="#Ts", ylabel="#Tr", title=title)
    fig.colorbar(im, ax=ax)
    return fig


def _score_figure(plt, cells, by_cell, key: str, xlabel: str, title: str):
    """Greedy score (± SEM over runs) against the grid key ``key``, a line per other value."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    for label, group in _groups(cells, key).items():
        group = sorted(group, key=lambda c: c.values[key])
        xs = [c.values[key] if key == "n_agents" else str(c.values[key]) for c in group]
        ax.errorbar(
            xs,
            [by_cell[c.id]["greedy_score"] for c in group],
            yerr=[by_cell[c.id]["greedy_sem"] for c in group],
            marker="o",
            capsize=3,
            label=label,
        )
    ax.set(
        xlabel=xlabel,
        ylabel="greedy test score (mean ± SEM over runs)",
        title=title,
        ylim=(-5, 105),
    )
    ax.legend(fontsize=8)
    return fig


def _save(fig, path: Path, title: str) -> tuple[str, str]:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path.name, title


def _write_markdown(out, record, summary_rows, transfer, magic, figures, no_sets) -> None:
    lines = [f"# Study {record['study']['name']} ({record['scale']} scale)", ""]
    if record.get("overrides"):
        lines += [f"Overrides: `{' '.join(record['overrides'])}`", ""]
    lines += [
        "## Cells",
        "",
        "| cell | runs | greedy score (0–100) | SEM | final return |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in summary_rows:
        lines.append(
            f"| {r['cell']} | {r['runs']} | {r['greedy_score']:.1f} | "
            f"{r['greedy_sem']:.1f} | {r['final_return']:.1f} |"
        )
    if magic:
        lines += [
            "",
            "## Magic team size",
            "",
            "Best greedy score; 95 % intervals from a bootstrap over runs.",
            "",
            "| group | team size | 95 % interval | score | 95 % interval |",
            "|---|---:|---|---:|---|",
        ]
        for label, m in magic.items():
            lo, hi = m["size_interval_95"]
            slo, shi = m["score_interval_95"]
            lines.append(
                f"| {label} | {best_sizes(m)} | {lo}–{hi} | {m['score']:.1f} | "
                f"{slo:.1f}–{shi:.1f} |"
            )
    if no_sets:
        lines += [
            "",
            "No transfer test for " + ", ".join(no_sets) + ": no run there passed "
            "its greedy test, so no network set qualified (SPEC §4).",
        ]
    if transfer:
        lines += [
            "",
            "## Transfer",
            "",
            "| #Tr | #Ts | p | sets × episodes | score | SEM |",
            "|---:|---:|---:|---|---:|---:|",
        ]
        for r in sorted(transfer, key=lambda r: (r["noise"], r["trained"], r["tested"])):
            lines.append(
                f"| {r['trained']} | {r['tested']} | {r['noise']} | "
                f"{r['sets']} × {r['episodes']} | {r['score_mean']:.1f} | "
                f"{r['score_sem']:.1f} |"
            )
    lines += ["", "## Figures", ""]
    for name, title in figures:
        lines += [f"### {title}", "", f"![{title}]({name})", ""]
    lines += ["Tables: `cells.csv`, `transfer.csv` (and `.json`), `magic_team_size.json`.", ""]
    (out / "report.md").write_text("\n".join(lines))


def _figures_to_tensorboard(study_dir: Path, out: Path, figures) -> None:
    from torch.utils.tensorboard import SummaryWriter

    from sosrl.envs.drawing import pygame_module

    pg = pygame_module()
    with SummaryWriter(str(study_dir / "tb")) as writer:
        for name, title in figures:
            img = pg.surfarray.array3d(pg.image.load(str(out / name))).transpose(1, 0, 2)
            writer.add_image(f"report/{title}", img, dataformats="HWC")
