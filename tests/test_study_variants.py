"""Ablation studies: named variants as one grid axis, their configs, refusals, packing, the
ablation table of the report and its figure."""

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import EASY_STUDY_LAYOUT

from sosrl.cli import main
from sosrl.config import ConfigError
from sosrl.experiment import load_config
from sosrl.rundir.layout import PACK_RECORD, read_pack_record
from sosrl.studies.ablation import ablation_rows, markdown
from sosrl.studies.cells import CellData
from sosrl.studies.config import load_study, plan
from sosrl.studies.figures import score_against
from sosrl.studies.units import plan_trainings
from sosrl.viewing import video

COMMON = {**EASY_STUDY_LAYOUT, "train.eps_steps": 300, "train.runs": 2, "train.episodes": 8}
"""Every cell: the easy layout, 2 runs of 8 episodes."""
SHORT = {**COMMON, "env.max_steps": 25}
"""The end-to-end study's cells: episodes of at most 25 steps besides."""
WEIGHTS = [0.5, 0.1, 0.1, 0.3]
ABLATION = {
    "name": "abl",
    "base": "box_pushing",
    # "full" first: the reference, though "cheap_goal" comes first in the folders' order.
    "grid": {"variant": ["full", "cheap_goal"], "n_agents": [1, 2]},
    "variants": {"full": {}, "cheap_goal": {"env.weights": WEIGHTS}},
    "overrides": SHORT,
    "eval": {"noise": [0.1], "team_sizes": [], "sets": 2, "episodes": 2},
}
"""2 variants × 2 team sizes; the variants differ in an env value that may differ between
worlds, so each team size's two cells train as one."""
IDS = [
    "variant=full,n_agents=1",
    "variant=full,n_agents=2",
    "variant=cheap_goal,n_agents=1",
    "variant=cheap_goal,n_agents=2",
]


def write(tmp_path: Path, data: dict, name: str = "study.yaml") -> str:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))  # the grid keeps its order
    return str(path)


def planned_study(tmp_path: Path, **change) -> list:
    """The cells of :data:`ABLATION` with ``change`` to its top-level sections."""
    return plan(load_study(write(tmp_path, {**ABLATION, **change})), "quick", [])


def read_csv(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        return list(reader.fieldnames or []), list(reader)


# --- the schema: what a cell's config is -------------------------------------------------------


def test_plan_applies_each_cells_variant_overrides_between_the_common_ones_and_the_grids(
    tmp_path,
):
    study = {
        **ABLATION,
        "grid": {"variant": ["full", "paper_weights", "learn_every_2"], "n_agents": [1, 3]},
        "variants": {
            "full": {},
            "paper_weights": {"env.weights": WEIGHTS, "env.distance_scale": 2.0},
            "learn_every_2": {"train.learn_every": 2},
        },
        "overrides": {**COMMON, "env.distance_scale": 3.0},
        "scales": {"quick": {"overrides": {"train.episodes": 5}}},
    }
    cells = plan(load_study(write(tmp_path, study)), "quick", [])
    common = [
        f"{k}={yaml.safe_dump(v, default_flow_style=True).strip()}" for k, v in COMMON.items()
    ]
    variant_overrides = {
        "full": [],
        "paper_weights": [f"env.weights={WEIGHTS}", "env.distance_scale=2.0"],
        "learn_every_2": ["train.learn_every=2"],
    }
    expected_ids = [f"variant={v},n_agents={n}" for v in variant_overrides for n in (1, 3)]
    assert [c.id for c in cells] == expected_ids
    for cell in cells:
        variant, n = cell.values["variant"], cell.values["n_agents"]
        assert cell.values == {"variant": variant, "n_agents": n}
        # common (study's, then the scale's), the variant's, the other grid values
        overrides = [
            *common,
            "env.distance_scale=3.0",
            "train.episodes=5",
            *variant_overrides[variant],
            f"n_agents={n}",
        ]
        assert cell.config == load_config("box_pushing", overrides), cell.id
    by_id = {c.id: c.config for c in cells}
    full, paper = by_id["variant=full,n_agents=3"], by_id["variant=paper_weights,n_agents=3"]
    assert full.env.distance_scale == 3.0 and paper.env.distance_scale == 2.0  # variant wins
    assert paper.env.weights == tuple(WEIGHTS) and full.env.weights == (0.6, 0.1, 0.1, 0.2)
    assert by_id["variant=learn_every_2,n_agents=1"].train.learn_every == 2
    assert full.train.learn_every == 1 and full.train.episodes == 5 and full.n_agents == 3


def test_command_line_overrides_apply_after_the_variants(tmp_path):
    study = load_study(
        write(tmp_path, {**ABLATION, "variants": {"full": {}, "cheap_goal": {"env.w_f": 5.0}}})
    )
    cells = plan(study, "quick", ["env.w_f=7"])
    assert {c.config.env.w_f for c in cells} == {7.0}


def test_a_scale_may_replace_the_variants_of_the_grid(tmp_path):
    study = {**ABLATION, "scales": {"quick": {"grid": {"variant": ["cheap_goal"]}}}}
    loaded = load_study(write(tmp_path, study))
    assert [c.id for c in plan(loaded, "quick", [])] == IDS[2:]
    assert [c.id for c in plan(loaded, "paper", [])] == IDS


# --- the refusals ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (
            {"grid": {"variant": ["full", "nope"], "n_agents": [1]}},
            r"^grid\.variant: is not a variant of this study .*\(got 'nope'\)$",
        ),
        (
            {"scales": {"quick": {"grid": {"variant": ["gone"]}}}},
            r"^scales\.quick\.grid\.variant: is not a variant .*\(got 'gone'\)$",
        ),
        (
            {"grid": {"n_agents": [1, 2]}},
            r"^variants: defines variants but the grid has no key variant",
        ),
        ({"variants": {}}, r"^grid\.variant: names variants, but the study defines none"),
        (
            {"variants": {"full": {}, "cheap_goal": {"n_agents": 3}}},
            r"^variants\.cheap_goal\.n_agents: sets grid key n_agents.*\(got 3\)$",
        ),
        (
            {
                "grid": {"variant": ["full"], "env.w_f": [0, 1]},
                "variants": {"full": {"env": {"w_f": 5}}},
            },
            r"^variants\.full\.env: sets grid key env\.w_f",
        ),
        (
            {"variants": {"full": {}, "cheap_goal": 3}},
            r"^variants\.cheap_goal: expected a mapping \(got 3\)$",
        ),
    ],
)
def test_bad_variants_are_refused_naming_the_field(tmp_path, change, message):
    with pytest.raises(ConfigError, match=message):
        planned_study(tmp_path, **change)


@pytest.mark.parametrize(
    ("variant", "message"),
    [
        ({"train.nope": 1}, r"^cell variant=cheap_goal,n_agents=1: train\.nope: .*unknown key"),
        ({"train.runs": -1}, r"^cell variant=cheap_goal,n_agents=1: train\.runs: .*\(got -1\)$"),
        ({"env.weights": [1, 2]}, r"^cell variant=cheap_goal,n_agents=1: env\.weights: "),
    ],
)
def test_a_bad_override_inside_a_variant_names_the_cell_and_the_key(tmp_path, variant, message):
    with pytest.raises(ConfigError, match=message):
        planned_study(tmp_path, variants={"full": {}, "cheap_goal": variant})


def test_a_command_line_override_may_not_pick_the_variant(tmp_path):
    study = load_study(write(tmp_path, ABLATION))
    with pytest.raises(ConfigError, match=r"^variant: sets grid key variant of study 'abl'"):
        plan(study, "quick", ["variant=full"])


def test_a_bad_variant_is_one_line_on_the_command_line_before_anything_is_written(tmp_path, capsys):
    path = write(tmp_path, {**ABLATION, "grid": {"variant": ["nope"], "n_agents": [1]}})
    assert main(["study", path, "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "grid.variant: is not a variant of this study" in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()


# --- packing -----------------------------------------------------------------------------------


def test_variants_differing_in_env_weights_pack_and_a_train_key_does_not(tmp_path):
    study = {
        **ABLATION,
        "grid": {"variant": ["full", "cheap_goal", "learn_every_2"], "n_agents": [1, 2]},
        "variants": {
            "full": {},
            "cheap_goal": {"env.weights": WEIGHTS},
            "learn_every_2": {"train.learn_every": 2},
        },
    }
    cells = plan(load_study(write(tmp_path, study)), "quick", [])
    units, _ = plan_trainings(tmp_path / "none", cells, pack=True, pack_max=1000)
    trainings = sorted(sorted(c.id for c in unit) for unit in units)
    assert trainings == [
        ["variant=cheap_goal,n_agents=1", "variant=full,n_agents=1"],
        ["variant=cheap_goal,n_agents=2", "variant=full,n_agents=2"],
        ["variant=learn_every_2,n_agents=1"],
        ["variant=learn_every_2,n_agents=2"],
    ]


# --- end to end: study, --status, report -------------------------------------------------------


@pytest.fixture(scope="module")
def ablation_study(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ablation")
    path = write(tmp, ABLATION)
    with pytest.MonkeyPatch.context() as patch:  # no TensorBoard videos: a third of the time
        patch.setattr(video, "video_writer_installed", lambda: False)
        assert main(["study", path, "--out", str(tmp / "out"), "--no-progress"]) == 0
    return path, tmp / "out" / "abl-quick"


def test_an_ablation_study_runs_reports_its_status_and_its_table(ablation_study, capsys):
    path, study_dir = ablation_study
    for cell in IDS:  # cell.yaml: the cell's grid values, its variant's name included
        variant, n = cell.removeprefix("variant=").split(",n_agents=")
        values = yaml.safe_load((study_dir / "cells" / cell / "cell.yaml").read_text())
        assert values == {"variant": variant, "n_agents": int(n)}
    # each team size's two variants trained as one
    packs = [read_pack_record(p.parent) for p in (study_dir / "packs").glob(f"*/{PACK_RECORD}")]
    assert sorted(sorted(d.name for d in p) for p in packs) == [sorted(IDS[::2]), sorted(IDS[1::2])]

    capsys.readouterr()
    out = study_dir.parent
    assert main(["study", path, "--out", str(out), "--status"]) == 0
    status = capsys.readouterr().out
    for cell in IDS:
        assert any(line.split()[:2] == [cell, "done"] for line in status.splitlines()), cell
    assert "4 cells: 4 done" in status

    assert main(["report", str(study_dir)]) == 0
    report = study_dir / "report"
    columns, rows = read_csv(report / "ablation.csv")
    groups = ["n_agents=1", "n_agents=2"]
    names = ("score", "sem", "runs", "change", "change_sem")
    assert columns == ["variant", *(f"{g}:{k}" for g in groups for k in names)]
    assert [r["variant"] for r in rows] == ["full", "cheap_goal"]  # the grid's order
    _, cells = read_csv(report / "cells.csv")
    by_cell = {c["cell"]: c for c in cells}
    reference, other = rows
    for g in groups:
        ref_cell, cell = by_cell[f"variant=full,{g}"], by_cell[f"variant=cheap_goal,{g}"]
        assert float(reference[f"{g}:change"]) == 0.0
        assert float(other[f"{g}:score"]) == pytest.approx(float(cell["greedy_score"]))
        assert int(other[f"{g}:runs"]) == 2
        change = float(cell["greedy_score"]) - float(ref_cell["greedy_score"])
        assert float(other[f"{g}:change"]) == pytest.approx(change)
        sem = math.hypot(float(cell["greedy_sem"]), float(ref_cell["greedy_sem"]))
        assert float(other[f"{g}:change_sem"]) == pytest.approx(sem, nan_ok=True)
    assert json.loads((report / "ablation.json").read_text())[0]["variant"] == "full"
    text = (report / "report.md").read_text()
    assert "## Ablation" in text and "| full | " in text and "| cheap_goal | " in text
    assert "n_agents=1: score (n) | n_agents=1: change" in text
    assert text.index("| full | ") < text.index("| cheap_goal | ")
    assert (report / "quality_vs_team_size.png").stat().st_size > 0
    assert "ablation.csv" in text


def test_a_report_of_chosen_cells_keeps_those_and_takes_the_first_kept_variant_as_reference(
    ablation_study, capsys
):
    _, study_dir = ablation_study
    assert (
        main(["report", str(study_dir), "--only", "variant=cheap_goal", "--only", "n_agents=2"])
        == 0
    )
    report = study_dir / "report-variant=cheap_goal-n_agents=2"
    _, cells = read_csv(report / "cells.csv")
    assert [c["cell"] for c in cells] == ["variant=cheap_goal,n_agents=2"]
    _, rows = read_csv(report / "ablation.csv")
    assert [r["variant"] for r in rows] == ["cheap_goal"] and float(
        rows[0]["n_agents=2:change"]
    ) == 0
    _, whole = read_csv(study_dir / "report" / "cells.csv")
    kept = next(c for c in whole if c["cell"] == "variant=cheap_goal,n_agents=2")
    assert cells[0]["greedy_score"] == kept["greedy_score"]  # the same cell, read alike
    before = sorted(p.name for p in study_dir.iterdir())
    for only, reason in [
        ("variant=nope", "no cell has variant=nope"),
        ("w_f=1", "w_f is not a grid key of this study"),
        ("variant", "must be KEY=VALUE[,VALUE...]"),
    ]:
        capsys.readouterr()
        assert main(["report", str(study_dir), "--only", only]) == 2
        err = capsys.readouterr().err
        assert f"--only: {reason}" in err and len(err.strip().splitlines()) == 1, err
    assert sorted(p.name for p in study_dir.iterdir()) == before  # no folder made


# --- the table and the figure on their own -----------------------------------------------------


def test_the_reports_transfer_table_names_each_rows_cell_in_the_studys_order():
    from sosrl.studies.report import markdown as report_markdown

    def row(cell, n, p, score):
        return {"cell": cell, "trained": n, "tested": n, "noise": p, "sets": 2, "episodes": 3,
                "score_mean": score, "score_sem": 1.0}  # fmt: skip

    record = {"study": {"name": "abl"}, "scale": "quick"}
    transfer = [
        row("variant=full,n_agents=2", 2, 0.1, 50.0),
        row("variant=alt,n_agents=2", 2, 0.1, 70.0),
    ]
    lines = report_markdown(record, [], transfer, {}, [], []).splitlines()
    table = lines[lines.index("| cell | #Tr | #Ts | p | sets × episodes | score | SEM |") + 2 :][:2]
    assert table == [
        "| variant=full,n_agents=2 | 2 | 2 | 0.1 | 2 × 3 | 50.0 | 1.0 |",
        "| variant=alt,n_agents=2 | 2 | 2 | 0.1 | 2 × 3 | 70.0 | 1.0 |",
    ]


def test_the_ablation_table_takes_the_first_variant_as_reference():
    grid = {"n_agents": (2, 4), "variant": ("base", "alt")}
    rows = [
        {"cell": "n_agents=2,variant=base", "runs": 4, "greedy_score": 50.0, "greedy_sem": 3.0},
        {"cell": "n_agents=2,variant=alt", "runs": 4, "greedy_score": 75.0, "greedy_sem": 4.0},
        {"cell": "n_agents=4,variant=alt", "runs": 3, "greedy_score": 10.0, "greedy_sem": 1.0},
    ]
    table, shown = ablation_rows(grid, rows)
    assert shown == ["n_agents=2", "n_agents=4"]
    base, alt = table
    assert base["variant"] == "base" and base["n_agents=2:change"] == 0.0
    assert alt["n_agents=2:change"] == 25.0 and alt["n_agents=2:change_sem"] == 5.0  # 3-4-5
    assert base["n_agents=4:score"] is None and alt["n_agents=4:change"] is None  # no reference
    assert alt["n_agents=4:runs"] == 3
    lines = markdown(table, shown)
    assert lines[-2] == "| base | 50.0 ± 3.0 (4) | reference | — | — |"
    assert lines[-1] == "| alt | 75.0 ± 4.0 (4) | +25.0 ± 5.0 | 10.0 ± 1.0 (3) | — |"
    alone, shown = ablation_rows({"variant": ("base", "alt")}, [
        {"cell": "variant=base", "runs": 2, "greedy_score": 1.0, "greedy_sem": 0.5},
        {"cell": "variant=alt", "runs": 2, "greedy_score": 3.0, "greedy_sem": 0.5},
    ])  # fmt: skip
    assert shown == [""] and alone[1]["change"] == 2.0 and "score" in alone[1]


def test_eleven_variants_draw_eleven_distinct_lines_with_the_legend_beside_them():
    names = [f"variant_{i}" for i in range(11)]
    cells, by_cell = [], {}
    for i, name in enumerate(names):
        for n in (1, 3, 5, 10):
            cid = f"variant={name},n_agents={n}"
            values = {"variant": name, "n_agents": n}
            cells.append(CellData(cid, values, n, np.zeros((2, 4)), {}, np.zeros(2), [], Path(".")))
            by_cell[cid] = {"greedy_score": 5.0 * i + n, "greedy_sem": 2.0}
    fig = score_against(cells, by_cell, "n_agents", "team size N", "Quality")
    ax = fig.axes[0]
    legend = ax.get_legend()
    assert [t.get_text() for t in legend.get_texts()] == [f"variant = {n}" for n in names]
    lines = [bars.lines[0] for bars in ax.containers]  # each errorbar's data line
    styles = {(x.get_color(), x.get_marker(), x.get_linestyle()) for x in lines}
    assert len(styles) == 11  # the eleventh is not the first's colour and marker again
    assert list(ax.get_xticks()) == [1, 3, 5, 10]
    fig.tight_layout()
    fig.canvas.draw()
    assert legend.get_window_extent().x0 >= ax.get_window_extent().x1  # covers no point
