"""The paper's figure types (SPEC §5), one function each, drawn from a study's finished cells.

Each function returns a matplotlib ``Figure`` (or None where the study's grid gives it nothing to
show); :mod:`sosrl.studies.report` saves them and sends them to TensorBoard. Learning curves are
mean ± SEM over runs (:func:`sosrl.statistics.curve_with_sem`); scores are mean ± SEM over runs
(greedy) or over network sets (transfer). matplotlib is imported when a figure is drawn, with
its file-only back-end.
"""

from __future__ import annotations

import itertools
from collections import defaultdict
from collections.abc import Sequence
from typing import Any

import numpy as np

from sosrl.statistics import curve_over_steps, curve_with_sem
from sosrl.studies.cells import CellData


def pyplot() -> Any:
    """``matplotlib.pyplot`` with the non-interactive Agg back-end."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def label(values: dict[str, Any], skip: str | None = None) -> str:
    """A legend label of grid values, e.g. ``n_agents = 3, w_f = 10`` (``skip`` left out)."""
    return ", ".join(f"{k.split('.')[-1]} = {v}" for k, v in values.items() if k != skip) or "all"


def groups(cells: Sequence[CellData], key: str) -> dict[str, list[CellData]]:
    """Cells grouped by every grid value except ``key``."""
    out: dict[str, list[CellData]] = defaultdict(list)
    for c in cells:
        out[label(c.values, key)].append(c)
    return out


def _legend(axes: Sequence, fontsize: int = 8, inside: int = 12) -> None:
    """The legend of a figure's lines: inside the first axes for up to ``inside`` lines, beside
    the last in columns of 20 for more (a 40-cell study's legend does not fit inside any
    axes)."""
    handles, labels = axes[0].get_legend_handles_labels()
    if len(labels) <= inside:
        axes[0].legend(fontsize=fontsize)
        return
    columns = -(-len(labels) // 20)
    fig = axes[-1].figure
    width, height = fig.get_size_inches()
    fig.set_size_inches(width + 2.2 * columns, height)  # the axes keep their width
    axes[-1].legend(
        handles,
        labels,
        fontsize=6,
        ncols=columns,
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        frameon=False,
    )


def _plot_band(ax, curve: tuple[np.ndarray, np.ndarray, np.ndarray], text: str) -> None:
    """A curve ``(x, mean, sem)`` as a line in its ± SEM band."""
    x, mean, sem = curve
    ax.plot(x, mean, label=text)
    ax.fill_between(x, mean - sem, mean + sem, alpha=0.2)


def _plot_curve(ax, series: np.ndarray, text: str) -> None:
    """The per-episode learning curve of ``series`` ``[runs, episodes]``."""
    _plot_band(ax, curve_with_sem(series), text)


def learning_curves(cells: Sequence[CellData]):
    """Per-episode return, mean ± SEM band over runs, one line per cell."""
    fig, ax = pyplot().subplots(figsize=(8, 5))
    for c in cells:
        _plot_curve(ax, c.returns, label(c.values))
    ax.set(xlabel="episode", ylabel="return (mean ± SEM over runs)", title="Learning curves")
    _legend([ax])
    return fig


def learning_curves_over_steps(cells: Sequence[CellData]):
    """Return against env steps, mean ± SEM band over runs, one line per cell: where every
    cell trains to an env-step budget (``train.env_steps``; None otherwise), the view in which
    teams of different episode lengths compare at equal updates."""
    if not all(c.step_budget and c.lengths is not None for c in cells):
        return None
    fig, ax = pyplot().subplots(figsize=(8, 5))
    for c in cells:
        curve = curve_over_steps(c.returns, c.lengths, c.step_budget)
        _plot_band(ax, curve, label(c.values))
    ax.set(
        xlabel="env step",
        ylabel="return (mean ± SEM over runs)",
        title="Learning curves over env steps",
    )
    _legend([ax])
    return fig


def reward_terms(cells: Sequence[CellData]):
    """Each reward term's learning curve (mean ± SEM over runs, SPEC §4), one panel per term."""
    names = list(cells[0].components)
    if not names:
        return None
    fig, axes = pyplot().subplots(1, len(names), figsize=(4 * len(names), 3.6), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        for c in cells:
            _plot_curve(ax, c.components[name], label(c.values))
        ax.set(xlabel="episode", title=f"{name} term (mean ± SEM over runs)")
    _legend(axes[0], fontsize=7)
    return fig


def reward_split(cells: Sequence[CellData]):
    """Total, rotation and total-without-rotation reward (the paper's self-assembly figure)."""
    if "rotation" not in cells[0].components:
        return None
    fig, axes = pyplot().subplots(1, 3, figsize=(13, 3.8))
    for c in cells:
        rot = c.components["rotation"]
        for ax, series in zip(axes, (c.returns, rot, c.returns - rot), strict=True):
            _plot_curve(ax, series, label(c.values))
    titles = ("total reward", "rotation reward", "total without rotation reward")
    for ax, title in zip(axes, titles, strict=True):
        ax.set(xlabel="episode", title=title)
    _legend(axes, fontsize=7)
    return fig


MARKERS = ("o", "s", "^", "D", "v", "P")
"""A line's marker (and dashes) by its tenth: matplotlib's ten colours repeat after ten lines,
so the eleventh line differs from the first by its marker and dashes."""


def score_against(
    cells: Sequence[CellData], by_cell: dict[str, dict], key: str, xlabel: str, title: str
):
    """Greedy score (± SEM over runs) against the grid key ``key``, a line per other value
    (``n_agents``: quality of knowledge vs team size, e.g. a line per variant of an ablation;
    ``env.w_f``: W_f sensitivity). With several lines against team size, each line's points
    are shifted a little sideways (a sixteenth of the closest sizes' gap from the next line's,
    all within a third of it, the ticks at the sizes themselves) so that their error bars do
    not hide each other; more than six lines put the legend beside the axes, where it covers
    no point."""
    fig, ax = pyplot().subplots(figsize=(7, 4.5))
    lines = groups(cells, key)
    sizes = sorted({c.values[key] for c in cells}) if key == "n_agents" else []
    gap = min((b - a for a, b in itertools.pairwise(sizes)), default=1)
    step = min(gap / 16, gap / 3 / (len(lines) - 1)) if len(lines) > 1 else 0.0
    for i, (text, group) in enumerate(lines.items()):
        group = sorted(group, key=lambda c: c.values[key])
        shift = (i - (len(lines) - 1) / 2) * step
        xs = [c.values[key] + shift if sizes else str(c.values[key]) for c in group]
        ax.errorbar(
            xs,
            [by_cell[c.id]["greedy_score"] for c in group],
            yerr=[by_cell[c.id]["greedy_sem"] for c in group],
            color=f"C{i % 10}",
            marker=MARKERS[i // 10 % len(MARKERS)],
            linestyle="-" if i // 10 % 2 == 0 else "--",
            capsize=3,
            label=text,
        )
    if sizes:
        ax.set_xticks(sizes)
    ax.set(
        xlabel=xlabel,
        ylabel="greedy test score (mean ± SEM over runs)",
        title=title,
        ylim=(-5, 105),
    )
    _legend([ax], inside=6)
    return fig


def magic_against(
    cells: Sequence[CellData], magic: dict[str, dict[str, Any]], key: str, xlabel: str
):
    """The magic team size (with its 95 % bootstrap interval) and its score against the grid
    key ``key`` (task complexity: ``env.push_threshold``, ``env.layout``); None unless the grid
    has team sizes and ``key`` alone besides."""
    if set(cells[0].values) != {"n_agents", key} or len(magic) < 2:
        return None
    value_of = {label(c.values, "n_agents"): c.values[key] for c in cells}
    points = sorted(((value_of[text], m) for text, m in magic.items()), key=lambda p: p[0])
    xs = [x if isinstance(x, (int, float)) else str(x) for x, _ in points]
    size = [m["team_size"] for _, m in points]
    # A bootstrap interval need not hold its point estimate (ties, skewed resamples): the
    # bars reach from the point to the interval's far end, never below zero length.
    low = [max(0, m["team_size"] - m["size_interval_95"][0]) for _, m in points]
    high = [max(0, m["size_interval_95"][1] - m["team_size"]) for _, m in points]
    fig, (left, right) = pyplot().subplots(1, 2, figsize=(10, 4.2))
    left.errorbar(xs, size, yerr=[low, high], marker="o", capsize=4)
    left.set(xlabel=xlabel, ylabel="magic team size (95 % bootstrap interval)")
    left.set_title("Magic team size vs task complexity")
    score = [m["score"] for _, m in points]
    s_low = [max(0.0, m["score"] - m["score_interval_95"][0]) for _, m in points]
    s_high = [max(0.0, m["score_interval_95"][1] - m["score"]) for _, m in points]
    right.errorbar(xs, score, yerr=[s_low, s_high], marker="s", capsize=4, color="tab:green")
    right.set(xlabel=xlabel, ylabel="its greedy score (95 % interval)", ylim=(-5, 105))
    right.set_title("Best score vs task complexity")
    left.yaxis.get_major_locator().set_params(integer=True)  # team sizes are whole
    if all(isinstance(x, (int, float)) for x in xs):
        for ax in (left, right):
            ax.set_xticks(xs)
    return fig


def transfer_curves(rows: Sequence[dict], group_of: dict[str, str], noise: float):
    """Transfer score against #Ts, one line per #Tr (and group of cells), at noise ``noise``;
    ``rows`` are the transfer rows at that noise, each with its ``cell``."""
    names = list(dict.fromkeys(group_of[r["cell"]] for r in rows))
    fig, ax = pyplot().subplots(figsize=(7, 4.5))
    for group in names:
        mine = [r for r in rows if group_of[r["cell"]] == group]
        for tr in sorted({r["trained"] for r in mine}):
            pts = sorted(
                (r["tested"], r["score_mean"], r["score_sem"]) for r in mine if r["trained"] == tr
            )
            text = f"#Tr = {tr}" + (f", {group}" if len(names) > 1 else "")
            ax.errorbar(
                [p[0] for p in pts],
                [p[1] for p in pts],
                yerr=[p[2] for p in pts],
                marker="o",
                capsize=3,
                label=text,
            )
    ax.set(
        xlabel="#Ts (test team size)",
        ylabel="score, 0–100 (mean ± SEM over sets)",
        title=f"Transfer across team sizes, noise p = {noise}",
        ylim=(-5, 105),
    )
    ax.legend(fontsize=7)
    return fig


def transfer_heatmap(rows: Sequence[dict], title: str):
    """The #Tr × #Ts matrix of transfer scores of one group of cells."""
    trained = sorted({r["trained"] for r in rows})
    tested = sorted({r["tested"] for r in rows})
    grid = np.full((len(trained), len(tested)), np.nan)
    for r in rows:
        grid[trained.index(r["trained"]), tested.index(r["tested"])] = r["score_mean"]
    fig, ax = pyplot().subplots(figsize=(6, 5))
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
