"""A study's report: the paper's figure types as PNG, tables, the magic team size, report.md.

Figures (SPEC §5, :mod:`sosrl.studies.figures`), each drawn when the study's grid allows it:

* ``learning_curves.png`` — per-episode return, mean ± SEM band over runs, one line per cell;
* ``learning_curves_steps.png`` — the same against env steps, where the cells train to an
  env-step budget (``train.env_steps``);
* ``reward_terms.png`` — each reward term's learning curve;
* ``reward_split.png`` — total, rotation and total-without-rotation reward;
* ``quality_vs_team_size.png`` — greedy score (quality of knowledge) against team size, one line
  per value of the other grid keys;
* ``w_f_sensitivity.png`` — greedy score against W_f, one line per team size;
* ``transfer_curves.png`` — transfer score against #Ts, one line per #Tr, at the first noise level;
* ``transfer_heatmap.png`` — the #Tr × #Ts matrix of transfer scores;
* ``trajectory.png`` — the motion trace of a successful greedy episode (best cell).

Tables: ``cells.csv`` (and ``.json``), ``transfer.csv`` (and ``.json``), ``cost.csv`` (and
``.json``: each cell's seconds over its sittings by phase, :mod:`sosrl.studies.cost`),
``magic_team_size.json``,
``ablation.csv`` (and ``.json``) where the grid has the key ``variant``
(:mod:`sosrl.studies.ablation`); then ``report.md`` laying it all out. Every file is written
atomically; the figures also go to the study's TensorBoard (``STUDY_DIR/tb``). The statistics
are :mod:`sosrl.statistics`'.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from sosrl.config import ConfigError
from sosrl.files import atomic_write, make_folder, write_json, write_table, write_text
from sosrl.rundir.layout import TRAJECTORY
from sosrl.statistics import best_sizes, final_mean, magic_team_size, standard_error
from sosrl.studies import ablation, cost, figures
from sosrl.studies import beside as side
from sosrl.studies.cells import CellData, read_study


def make_report(study_dir: Path, only: Sequence[str] = (), beside: Path | None = None) -> Path:
    """Write figures, tables and ``report.md`` into ``study_dir/report``; returns that folder.

    ``only``: ``KEY=V1,V2,...`` selections (:func:`parse_only`): the report of the cells with
    one of those values of each key named, into ``study_dir/report-KEY=V1,V2,...`` (e.g.
    ``variant=full,text``: two variants of an ablation side by side). ``beside``: another
    study directory whose cells of the same names are set beside these
    (:mod:`~sosrl.studies.beside`: ``beside.csv``, ``beside_noise.csv``, a figure and a
    section of ``report.md``), e.g. the same study at another scale."""
    record, cells = read_study(study_dir)
    grid = ablation.ablation_grid(record)  # None unless the grid has named variants
    chosen = parse_only(only, cells)
    cells = [c for c in cells if _chosen(c.values, chosen)]
    if grid is not None:
        grid = {k: tuple(v for v in vs if _chosen({k: v}, chosen)) for k, vs in grid.items()}
        # the variants in the study's order, not the folders'
        cells = ablation.in_variant_order(cells, grid[ablation.VARIANT])
    other = None if beside is None else side.read_other(beside, cells)  # refused before writing
    out = study_dir / "-".join(["report", *only])
    make_folder(out)
    rows = cell_rows(cells)
    table, shown_groups = ablation.ablation_rows(grid, rows) if grid is not None else ([], [])
    transfer = transfer_rows(cells)
    magic = magic_sizes(cells)
    best = max(cells, key=lambda c: c.greedy_score.mean())
    trajectory = None
    if (best.run_dir / TRAJECTORY).is_file():
        picture = (best.run_dir / TRAJECTORY).read_bytes()
        atomic_write(out / TRAJECTORY, lambda f: f.write(picture))
        trajectory = (TRAJECTORY, f"Greedy trajectory ({best.id})")
    tb = study_dir / "tb" / (out.name if only else "")
    drawn = draw(cells, rows, transfer, magic)
    beside_lines: list[str] = []
    if other is not None:
        beside_lines, figure = _beside(out, record, cells, rows, transfer, magic, beside, other)
        drawn = itertools.chain(drawn, [figure] if figure[2] is not None else [])
    shown = _save_figures(tb, out, drawn, trajectory)
    write_table(rows, out / "cells")
    if transfer:
        write_table(transfer, out / "transfer")
    write_json(out / "magic_team_size.json", magic)
    costs = cost.cost_rows(cells)
    write_table(costs, out / "cost")
    if table:
        write_table(table, out / "ablation")
    no_sets = [c.id for c in cells if not any(r["test"] == "transfer" for r in c.rows)]
    text = markdown(
        record, rows, transfer, magic, shown, no_sets, ablation.markdown(table, shown_groups)
    )
    # After the tables, before the figures; each section after a blank line, as Markdown
    # needs to end a table before a heading.
    sections = [_blank_ended(lines) for lines in (beside_lines, cost.markdown(costs)) if lines]
    if sections:
        head, figures_at, tail = text.partition("\n## Figures\n")
        text = "\n".join([head, *(line for s in sections for line in s)]) + figures_at + tail
    write_text(out / "report.md", text)
    return out


def _blank_ended(lines: Sequence[str]) -> list[str]:
    """``lines`` ending in exactly one blank line (Markdown's end of a table)."""
    kept = list(lines)
    while kept and not kept[-1]:
        kept.pop()
    return [*kept, ""]


def _beside(
    out: Path,
    record: dict,
    cells: Sequence[CellData],
    rows: Sequence[dict],
    transfer: Sequence[dict],
    magic: dict[str, dict],
    other_dir: Path,
    other: tuple[dict, list[CellData]],
) -> tuple[list[str], tuple[str, str, Any]]:
    """Write ``beside.csv`` and ``beside_noise.csv`` into ``out``; returns report.md's section
    and the figure ``(file name, caption, Figure or None)`` of the study beside ``other``."""
    other_record, others = other
    names = (side.name_of(record), side.name_of(other_record))
    if names[0] == names[1]:  # two studies at one scale: their folders tell them apart
        names = (out.parent.resolve().name, other_dir.resolve().name)
    if names[0] == names[1]:
        names = ("this", "other")
    other_rows = cell_rows(others)
    scores = side.score_rows(rows, other_rows)
    noise = side.noise_rows(transfer, transfer_rows(others))
    write_table(scores, out / "beside")
    if noise:
        write_table(noise, out / "beside_noise")
    lines = side.markdown(names, other_dir, scores, noise, (magic, magic_sizes(others)))
    fig = side.quality_figure(cells, rows, others, other_rows, names)
    return lines, (side.FIGURE, f"Quality of knowledge beside {names[1]}", fig)


def parse_only(only: Sequence[str], cells: Sequence[CellData]) -> dict[str, set[str]]:
    """The values kept of each grid key named in ``only`` (``KEY=V1,V2,...`` each), compared
    as written in the cells' folder names; refused in one line naming the selection when its
    key is no grid key of the study or a value is held by no cell."""
    chosen: dict[str, set[str]] = {}
    keys = set(cells[0].values) if cells else set()
    for text in only:
        key, sep, values = text.partition("=")
        wanted = [v for v in values.split(",") if v]
        if not sep or not wanted:
            raise ConfigError("--only", text, "must be KEY=VALUE[,VALUE...]")
        if key not in keys:
            raise ConfigError(
                "--only", text, f"{key} is not a grid key of this study {sorted(keys)}"
            )
        held = {str(c.values[key]) for c in cells}
        missing = [v for v in wanted if v not in held]
        if missing:
            raise ConfigError("--only", text, f"no cell has {key}={missing[0]} ({sorted(held)})")
        chosen[key] = set(wanted)
    return chosen


def _chosen(values: dict[str, Any], chosen: dict[str, set[str]]) -> bool:
    return all(str(values[k]) in vs for k, vs in chosen.items() if k in values)


def cell_rows(cells: Sequence[CellData]) -> list[dict[str, Any]]:
    """``cells.csv``: each cell's grid values, greedy score ± SEM over runs, final return (the
    mean over the last tenth of each run's episodes)."""
    rows = []
    for c in cells:
        x = c.greedy_score
        rows.append(
            {
                "cell": c.id,
                **c.values,
                "runs": len(x),
                "greedy_score": float(x.mean()),
                "greedy_sem": standard_error(x),
                "final_return": final_mean(c.returns),
            }
        )
    return rows


def transfer_rows(cells: Sequence[CellData]) -> list[dict[str, Any]]:
    """``transfer.csv``: every cell's transfer rows, each with its cell id."""
    return [dict(r, cell=c.id) for c in cells for r in c.rows if r["test"] == "transfer"]


def magic_sizes(cells: Sequence[CellData]) -> dict[str, dict[str, Any]]:
    """The magic team size of every group of cells that differ only in team size (none when
    team size is not a grid key)."""
    if "n_agents" not in cells[0].values:
        return {}
    return {
        text: magic_team_size([c.n_agents for c in group], [c.greedy_score for c in group])
        for text, group in figures.groups(cells, "n_agents").items()
    }


SCORE_VIEWS = (
    ("n_agents", "team size N", "Quality of knowledge vs team size", "quality_vs_team_size.png",
     "Quality of knowledge"),
    ("env.w_f", "W_f", "Rotation-reward sensitivity", "w_f_sensitivity.png", "W_f sensitivity"),
)  # fmt: skip
"""Greedy score against a grid key: (key, x label, title, file, caption)."""


COMPLEXITY_VIEWS = (
    ("env.push_threshold", "push threshold k (pushes of static friction)",
     "magic_vs_push_threshold.png"),
    ("env.layout", "layout", "magic_vs_layout.png"),
)  # fmt: skip
"""Task complexity against which the magic team size is drawn: (key, x label, file)."""


def draw(
    cells: Sequence[CellData],
    rows: Sequence[dict],
    transfer: Sequence[dict],
    magic: dict[str, dict[str, Any]] | None = None,
) -> Iterator[tuple[str, str, Any]]:
    """Every figure the study allows, in the report's order: ``(file name, caption, Figure)``."""
    yield "learning_curves.png", "Learning curves", figures.learning_curves(cells)
    for name, caption, fig in (
        (
            "learning_curves_steps.png",
            "Learning curves over env steps",
            figures.learning_curves_over_steps(cells),
        ),
        ("reward_terms.png", "Reward terms", figures.reward_terms(cells)),
        ("reward_split.png", "Total and rotation reward", figures.reward_split(cells)),
    ):
        if fig is not None:
            yield name, caption, fig
    by_cell = {r["cell"]: r for r in rows}
    for key, xlabel, title, name, caption in SCORE_VIEWS:
        if key in cells[0].values:
            yield name, caption, figures.score_against(cells, by_cell, key, xlabel, title)
    for key, xlabel, name in COMPLEXITY_VIEWS if magic else ():
        fig = figures.magic_against(cells, magic, key, xlabel)
        if fig is not None:
            yield name, "Magic team size vs task complexity", fig
    if not transfer:
        return
    group_of = {c.id: figures.label(c.values, "n_agents") for c in cells}
    noise = transfer[0]["noise"]
    at = [r for r in transfer if r["noise"] == noise]
    yield "transfer_curves.png", "Transfer curves", figures.transfer_curves(at, group_of, noise)
    names = list(dict.fromkeys(group_of[r["cell"]] for r in at))
    for i, group in enumerate(names):
        mine = [r for r in at if group_of[r["cell"]] == group]
        several = len(names) > 1
        title = f"Transfer score (%), p = {noise}" + (f", {group}" if several else "")
        name = f"transfer_heatmap_{i}.png" if several else "transfer_heatmap.png"
        caption = "Transfer heat map" + (f" ({group})" if several else "")
        yield name, caption, figures.transfer_heatmap(mine, title)


def _save_figures(
    tb: Path, out: Path, drawn, trajectory: tuple[str, str] | None
) -> list[tuple[str, str]]:
    """Save each figure as PNG into ``out`` and into the TensorBoard log ``tb``, with the
    ``trajectory`` picture already in ``out`` (its file name and caption) when there is one;
    returns the ``(file name, caption)`` of each picture, in order."""
    from torch.utils.tensorboard import SummaryWriter

    shown = []
    with SummaryWriter(str(tb)) as writer:
        for name, caption, fig in drawn:
            fig.tight_layout()
            atomic_write(out / name, lambda f, fig=fig: fig.savefig(f, format="png", dpi=110))
            writer.add_figure(f"report/{caption}", fig, close=True)
            shown.append((name, caption))
        if trajectory is not None:
            name, caption = trajectory
            picture = figures.pyplot().imread(out / name)[..., :3]
            writer.add_image(f"report/{caption}", picture, dataformats="HWC")
            shown.append(trajectory)
    return shown


def markdown(
    record: dict,
    rows: Sequence[dict],
    transfer: Sequence[dict],
    magic: dict[str, dict],
    shown: Sequence[tuple[str, str]],
    no_sets: Sequence[str],
    ablation_lines: Sequence[str] = (),
) -> str:
    """``report.md``: the cells, the ablation table (``ablation_lines``, where the study has
    variants), the magic team size, the transfer table and the figures."""
    lines = [f"# Study {record['study']['name']} ({record['scale']} scale)", ""]
    if record.get("overrides"):
        lines += [f"Overrides: `{' '.join(record['overrides'])}`", ""]
    lines += [
        "## Cells",
        "",
        "| cell | runs | greedy score (0–100) | SEM | final return |",
        "|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['cell']} | {r['runs']} | {r['greedy_score']:.1f} | "
            f"{r['greedy_sem']:.1f} | {r['final_return']:.1f} |"
        )
    if ablation_lines:
        lines += ["", *ablation_lines]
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
        for text, m in magic.items():
            lo, hi = m["size_interval_95"]
            slo, shi = m["score_interval_95"]
            lines.append(
                f"| {text} | {best_sizes(m)} | {lo}–{hi} | {m['score']:.1f} | {slo:.1f}–{shi:.1f} |"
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
            "| cell | #Tr | #Ts | p | sets × episodes | score | SEM |",
            "|---|---:|---:|---:|---|---:|---:|",
        ]
        # The cells in the study's order (an ablation's variants apart), each's sizes in order.
        order = {cell: i for i, cell in enumerate(dict.fromkeys(r["cell"] for r in transfer))}
        for r in sorted(transfer, key=lambda r: (r["noise"], order[r["cell"]], r["tested"])):
            lines.append(
                f"| {r['cell']} | {r['trained']} | {r['tested']} | {r['noise']} | "
                f"{r['sets']} × {r['episodes']} | {r['score_mean']:.1f} | "
                f"{r['score_sem']:.1f} |"
            )
    lines += ["", "## Figures", ""]
    for name, title in shown:
        lines += [f"### {title}", "", f"![{title}]({name})", ""]
    tables = "`cells.csv`, `transfer.csv`, `cost.csv` (and `.json`), `magic_team_size.json`"
    if ablation_lines:
        tables += ", `ablation.csv` (and `.json`)"
    lines += [f"Tables: {tables}.", ""]
    return "\n".join(lines)
