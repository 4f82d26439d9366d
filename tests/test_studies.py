"""Studies and reports: a tiny study end to end, resume, bad configs, the magic team size."""

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import EASY_STUDY_LAYOUT

from sosrl.cli import main
from sosrl.config import ConfigError
from sosrl.envs.box_pushing.layouts import LAYOUTS
from sosrl.experiment import load_config
from sosrl.statistics import best_sizes, curve_with_sem, magic_team_size
from sosrl.studies.config import load_study, plan

TINY = {
    "name": "tiny",
    "base": "box_pushing",
    "grid": {"n_agents": [2, 3]},
    "overrides": {
        **EASY_STUDY_LAYOUT,
        "train.eps_steps": 2000,
        "train.runs": 2,
        "train.episodes": 40,
    },
    "eval": {"noise": [0.1], "team_sizes": [1, 2, 3], "sets": 2, "episodes": 4},
}
FIGURES = [
    "learning_curves.png",
    "quality_vs_team_size.png",
    "transfer_curves.png",
    "transfer_heatmap.png",
    "trajectory.png",
]
TABLES = [
    "cells.csv",
    "cells.json",
    "transfer.csv",
    "transfer.json",
    "magic_team_size.json",
    "cost.csv",
    "cost.json",
    "report.md",
]


def write(tmp_path: Path, data: dict, name="study.yaml") -> str:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return str(path)


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("study")
    cfg = write(tmp, TINY)
    assert main(["study", cfg, "--out", str(tmp / "out"), "--no-progress"]) == 0
    return cfg, tmp / "out" / "tiny-quick"


@pytest.fixture
def study(tiny_study, tmp_path):
    """A copy of the tiny study of this test's own, to change at will (the shared one stays)."""
    import shutil

    cfg, study_dir = tiny_study
    return cfg, shutil.copytree(study_dir, tmp_path / "out" / study_dir.name)


def test_tiny_study_produces_every_table_and_figure(study):
    _, study_dir = study
    for cell in ("n_agents=2", "n_agents=3"):
        run = study_dir / "cells" / cell
        for name in (
            "config.yaml",
            "episodes.npz",
            "networks.pt",
            "summary.json",
            "eval/results.csv",
            "eval/results.json",
        ):
            assert (run / name).is_file(), (cell, name)
    assert main(["report", str(study_dir)]) == 0
    report = study_dir / "report"
    for name in FIGURES + TABLES:
        assert (report / name).stat().st_size > 0, name
    text = (report / "report.md").read_text()
    assert "Magic team size" in text and "| n_agents=2 |" in text and "transfer_heatmap.png" in text
    assert "## Transfer" in text
    assert "\n\n\n" not in text  # one blank line between sections, never two
    # Each cell's cost, trained and tested in one sitting: both phases within its seconds.
    record = yaml.safe_load((study_dir / "cells" / "n_agents=2" / "task.yaml").read_text())
    assert record["training"] > 0 and record["tests"] > 0
    assert record["training"] + record["tests"] <= record["seconds"]
    cost = {r["cell"]: r for r in json.loads((report / "cost.json").read_text())}
    assert cost["n_agents=2"]["training"] == pytest.approx(record["training"], abs=0.05)
    assert cost["n_agents=2"]["sittings"] == 1 and "## Cost" in text
    assert yaml.safe_load((study_dir / "cells" / "n_agents=2" / "cell.yaml").read_text()) == {
        "n_agents": 2
    }
    assert any((study_dir / "tb").iterdir())


def test_rerun_skips_finished_cells_and_resumes_missing_work(study, capsys):
    cfg, study_dir = study
    nets = study_dir / "cells" / "n_agents=2" / "networks.pt"
    before = nets.stat().st_mtime_ns
    (study_dir / "cells" / "n_agents=3" / "eval" / "results.json").unlink()  # interrupted eval
    assert main(["study", cfg, "--out", str(study_dir.parent)]) == 0
    out = capsys.readouterr().out
    assert "n_agents=2" not in out.split("study done")[0]  # finished cell skipped
    assert "[2/2] n_agents=3" in out
    assert nets.stat().st_mtime_ns == before
    assert (study_dir / "cells" / "n_agents=3" / "eval" / "results.json").is_file()


def test_a_cells_seconds_count_every_sitting_killed_failed_and_last(study, monkeypatch, capsys):
    import os
    import socket
    import subprocess
    import sys

    import sosrl.studies.task as task
    from sosrl.studies.lease import LEASE, Holder

    cfg, study_dir = study
    run = study_dir / "cells" / "n_agents=3"
    (run / "eval" / "results.json").unlink()  # work left: the evaluation
    # A task killed after 60 s: its lease left behind, stale (its process has ended).
    gone = int(subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                              check=True, capture_output=True).stdout)  # fmt: skip
    host = socket.gethostname()
    (run / LEASE).write_text(Holder(host, gone, "", "theirs", 1000.0, 120.0).text())
    os.utime(run / LEASE, (1060.0, 1060.0))

    # The next task fails in the evaluation.
    def broken(*args, **kwargs):
        raise RuntimeError("evaluation broke")

    monkeypatch.setattr(task, "evaluate_run", broken)
    assert main(["study", cfg, "--out", str(study_dir.parent), "--no-progress"]) != 0
    capsys.readouterr()
    monkeypatch.undo()
    assert main(["study", cfg, "--out", str(study_dir.parent), "--no-progress"]) == 0
    record = yaml.safe_load((run / "task.yaml").read_text())
    killed, failed = record["earlier_sittings"]
    assert (killed["pid"], killed["ended"], killed["seconds"]) == (gone, "abandoned", 60.0)
    assert failed["ended"] == "failed" and failed["pid"] == os.getpid()
    assert failed["training"] == 0.0 and "tests" in failed  # it broke in the tests
    assert record["training"] == 0.0 and record["tests"] > 0.0  # trained before; tested now
    total = 60.0 + failed["seconds"] + record["this_sitting"]
    assert record["seconds"] == pytest.approx(total, abs=2e-3)
    assert not (run / "sittings.yaml").exists()  # task.yaml holds them now


def test_a_cells_tests_stopped_mid_way_go_on_from_the_last_setting_played(
    study, monkeypatch, capsys
):
    import sosrl.rundir.evaluate as evaluate

    cfg, study_dir = study
    run = study_dir / "cells" / "n_agents=3"
    results = run / "eval" / "results.json"
    before = json.loads(results.read_text())
    results.unlink()  # its tests to play again: three settings (p = 0.1, #Ts = 1, 2, 3)
    played, real = [], evaluate.transfer_tests

    def killed_at_the_second(cfg, networks, runs, sizes, noise, *args):
        if len(played) == 1:
            raise KeyboardInterrupt  # the task killed in its second setting
        played.append(sizes[0])
        return real(cfg, networks, runs, sizes, noise, *args)

    monkeypatch.setattr(evaluate, "transfer_tests", killed_at_the_second)
    assert main(["study", cfg, "--out", str(study_dir.parent), "--no-progress"]) != 0
    assert json.loads((run / "eval" / "partial.json").read_text())["rows"][0]["tested"] == 1
    played.clear()

    def counted(cfg, networks, runs, sizes, noise, *args):
        played.append(sizes[0])
        return real(cfg, networks, runs, sizes, noise, *args)

    monkeypatch.setattr(evaluate, "transfer_tests", counted)
    assert main(["study", cfg, "--out", str(study_dir.parent), "--no-progress"]) == 0
    capsys.readouterr()
    assert played == [2, 3]  # #Ts = 1 was not played again
    assert json.loads(results.read_text()) == before  # the same rows as in one sitting
    assert not (run / "eval" / "partial.json").exists()


def test_the_same_study_resumes_under_another_spelling_of_out(study, monkeypatch, capsys):
    cfg, study_dir = study
    nets = study_dir / "cells" / "n_agents=2" / "networks.pt"
    before = nets.stat().st_mtime_ns
    monkeypatch.chdir(study_dir.parent.parent)  # --out as a relative path this time
    assert main(["study", cfg, "--out", f"./{study_dir.parent.name}/.", "--no-progress"]) == 0
    assert "holds another config" not in capsys.readouterr().err
    assert nets.stat().st_mtime_ns == before  # nothing trained again


def test_report_beside_sets_each_cell_beside_the_other_studys_and_refuses_a_non_study(
    study, tmp_path, capsys
):
    import shutil

    _, study_dir = study
    other = shutil.copytree(study_dir, tmp_path / "other" / study_dir.name)
    summary = other / "cells" / "n_agents=2" / "summary.json"
    data = json.loads(summary.read_text())
    data["greedy"]["score_per_run"] = [100.0, 0.0]  # the other study's two runs: 50 ± 50
    summary.write_text(json.dumps(data))
    shutil.rmtree(other / "cells" / "n_agents=3" / "eval")  # a cell the other has not finished
    apart = shutil.copytree(other, tmp_path / "apart" / study_dir.name)
    for name in ("n_agents=2", "n_agents=3"):  # the same study, but no cell of these names
        (apart / "cells" / name).rename(apart / "cells" / name.replace("=", "=1"))
    for bad, why in ((tmp_path, "no study.yaml"), (apart, "shares no finished cell")):
        assert main(["report", str(study_dir), "--beside", str(bad)]) == 2
        err = capsys.readouterr().err
        assert "error: --beside: " in err and why in err and str(bad) in err
    assert not (study_dir / "report").exists()  # refused before anything was written
    assert main(["report", str(study_dir), "--beside", str(other)]) == 0
    rows = {r["cell"]: r for r in json.loads((study_dir / "report" / "beside.json").read_text())}
    mine = {r["cell"]: r for r in json.loads((study_dir / "report" / "cells.json").read_text())}
    two, three = rows["n_agents=2"], rows["n_agents=3"]
    assert (two["other_greedy_score"], two["other_greedy_sem"]) == (50.0, 50.0)
    assert two["difference"] == mine["n_agents=2"]["greedy_score"] - 50.0
    assert three["other_runs"] == 0 and math.isnan(three["other_greedy_score"])
    assert (study_dir / "report" / "quality_beside.png").stat().st_size > 0
    text = (study_dir / "report" / "report.md").read_text()
    assert text.index("## Beside") < text.index("## Cost") < text.index("## Figures")
    for heading in ("## Beside", "## Cost", "## Figures"):  # a table before it is ended
        assert f"\n\n{heading}" in text, heading
    assert "| n_agents=2 | 0.1 |" in text  # the noise test at the trained size, both studies


def test_a_broken_evaluation_table_is_named_by_the_report(study, capsys):
    _, study_dir = study
    table = study_dir / "cells" / "n_agents=3" / "eval" / "results.json"
    table.write_text("[1, 2")
    assert main(["report", str(study_dir)]) == 2
    err = capsys.readouterr().err
    assert f"{table}: not a sosrl evaluation table" in err and err.count("\n") == 1


def test_a_study_directory_refuses_a_different_study(study, tmp_path):
    _, study_dir = study
    other = write(tmp_path, {**TINY, "overrides": {**TINY["overrides"], "train.runs": 3}})
    before = sorted(p.relative_to(study_dir) for p in study_dir.rglob("*"))
    assert main(["study", other, "--out", str(study_dir.parent), "--no-progress"]) == 2
    assert sorted(p.relative_to(study_dir) for p in study_dir.rglob("*")) == before


def test_a_study_out_that_is_a_file_is_refused(tmp_path, capsys):
    study, blocker = write(tmp_path, TINY), tmp_path / "file"
    blocker.write_bytes(b"precious")
    assert main(["study", study, "--out", str(blocker / "sub"), "--no-progress"]) == 2
    assert f"--out: lies in {blocker}, a file, not a folder" in capsys.readouterr().err
    assert blocker.read_bytes() == b"precious"


@pytest.mark.parametrize(
    ("args", "msg"),
    [
        (["--cluster", "remote"], "--cluster: expected local, local:K or tcp://HOST:PORT"),
        (["--cluster", "local:0"], "--cluster: local:K needs a number of workers K >= 1"),
        (["--cluster", "tcp://127.0.0.1"], "--cluster: expected local, local:K or tcp://"),
        (["--dashboard"], "--dashboard: needs --cluster local[:K]"),
        (["--lease-timeout", "0"], "--lease-timeout: must be a finite number of seconds > 0"),
        (["--lease-timeout", "inf"], "--lease-timeout: must be a finite number of seconds > 0"),
        (["--dashboard", "--cluster", "tcp://127.0.0.1:8786"], "--dashboard: needs --cluster"),
    ],
)
def test_bad_cluster_options_are_refused_before_anything_is_written(tmp_path, capsys, args, msg):
    study = write(tmp_path, TINY)
    assert main(["study", study, "--out", str(tmp_path / "out"), *args]) == 2
    assert msg in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_a_cluster_without_dask_installed_is_a_one_line_error(tmp_path, monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "distributed", None)  # as if not installed
    study = write(tmp_path, TINY)
    assert main(["study", study, "--out", str(tmp_path / "out"), "--cluster", "local:2"]) == 2
    assert 'needs Dask distributed, an optional extra: pip install "sosrl[cluster]"' in (
        capsys.readouterr().err
    )
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"grid": {}}, "grid"),
        ({"grid": {"n_agents": [2, 0]}}, "cell n_agents=0: n_agents"),
        ({"grid": {"env.substeps": [1, -1]}}, "cell env.substeps=-1: env.substeps"),
        ({"grid": {"env.nope": [1]}}, "env.nope: unknown key"),
        ({"colour": "red"}, "colour: unknown key"),
        ({"scales": {"huge": {}}}, "scales.huge"),
        ({"scales": {"quick": {"grid": {"env.w_f": [1]}}}}, "scales.quick.grid.env.w_f"),
        ({"eval": {"noise": [2.0]}}, "eval.noise"),
        ({"name": ""}, "name"),
    ],
)
def test_bad_study_configs_are_rejected(tmp_path, change, message):
    path = write(tmp_path, {**TINY, **change})
    with pytest.raises(ConfigError, match=message):
        plan(load_study(path), "quick", [])


def test_an_override_may_not_replace_a_grid_key(tmp_path):
    study = load_study(write(tmp_path, TINY))
    key = next(iter(study.grid))
    # Applied after the grid, it would give every cell one value under the grid's labels.
    with pytest.raises(ConfigError, match=rf"^{key}: sets grid key {key} of study"):
        plan(study, "quick", [f"{key}=3"])
    w_f = load_study("box_pushing_w_f")  # grid key env.w_f, set through its section
    with pytest.raises(ConfigError, match=r"^env: sets grid key env\.w_f of study"):
        plan(w_f, "quick", ["env={w_f: 5}"])
    assert plan(study, "quick", ["train.runs=2"])  # any other key may be overridden


def test_list_valued_grid_keys_make_distinct_cells(tmp_path):
    grid = {"env.box_start": [[130, 240, 0], [140, 240, 0]], "train.hidden": [[16], [16, 16]]}
    cells = plan(load_study(write(tmp_path, {**TINY, "grid": grid})), "quick", [])
    assert len({c.id for c in cells}) == 4
    assert {c.config.train.hidden for c in cells} == {(16,), (16, 16)}


def test_study_presets_plan():
    for name in (
        "box_pushing_team_sizes",
        "box_pushing_w_f",
        "box_pushing_transfer",
        "self_assembly_team_sizes",
        "self_assembly_w_f",
        "self_assembly_transfer",
        "box_pushing_complexity",
        "box_pushing_complexity_layouts",
    ):
        study = load_study(name)
        quick, paper = plan(study, "quick", []), plan(study, "paper", [])
        medium = plan(study, "medium", [])
        assert 1 <= len(quick) < len(paper)
        assert all(c.config.train.runs == 100 for c in paper)
        assert all(c.config.train.episodes == 16000 for c in paper)
        # medium: the paper's grid with fewer runs and episodes, compiled (the fastest setting)
        assert [c.id for c in medium] == [c.id for c in paper]
        assert all(8 <= c.config.train.runs <= 16 for c in medium), name
        assert all(c.config.train.episodes < 16000 and c.config.train.compile for c in medium)
        assert all(c.config.env.max_steps <= 500 for c in medium)
        if name.startswith("box_pushing"):
            # every box-pushing cell gets the same updates: a step budget that binds first
            for c in medium:
                tc = c.config.train
                assert 0 < tc.env_steps < tc.episodes * c.config.env.max_steps, name
                assert tc.eps_steps < tc.env_steps, name
    assert len(plan(load_study("box_pushing_w_f"), "paper", [])) == 50
    sa = plan(load_study("self_assembly_team_sizes"), "paper", [])
    assert [c.config.n_agents for c in sa] == list(range(4, 41, 4))
    assert len(plan(load_study("self_assembly_w_f"), "paper", [])) == 25
    complexity = plan(load_study("box_pushing_complexity"), "paper", [])
    assert {c.config.env.push_threshold for c in complexity} == {0.0, 1.0, 2.0, 3.0}
    assert len(complexity) == 40
    layouts = plan(load_study("box_pushing_complexity_layouts"), "paper", [])
    assert {c.config.env.layout for c in layouts} == {"default", "two_obstacles", "gap", "rotated"}


def test_a_medium_scale_is_planned_where_a_study_defines_one(tmp_path):
    plain = load_study(write(tmp_path, TINY))
    with pytest.raises(ConfigError, match=r"^--scale: study 'tiny' defines no medium scale"):
        plan(plain, "medium", [])
    medium = load_study(
        write(tmp_path, {**TINY, "scales": {"medium": {"overrides": {"train.runs": 16}}}})
    )
    cells = plan(medium, "medium", [])
    assert [c.config.n_agents for c in cells] == [2, 3]  # the full grid
    assert all(c.config.train.runs == 16 for c in cells)
    assert all(c.config.train.runs == 2 for c in plan(medium, "quick", []))


@pytest.mark.slow  # trainings of several cells, 10-30 s
def test_a_complexity_study_reports_the_magic_team_size_against_k(tmp_path):
    study = {
        "name": "heavy",
        "grid": {"env.push_threshold": [0, 2], "n_agents": [1, 3]},
        "overrides": {**EASY_STUDY_LAYOUT, "train.runs": 2, "train.episodes": 6},
        "eval": {"noise": [0.1], "sets": 2, "episodes": 2},
    }
    out = tmp_path / "out"
    assert main(["study", write(tmp_path, study), "--out", str(out), "--no-progress"]) == 0
    assert main(["report", str(out / "heavy-quick")]) == 0
    report = out / "heavy-quick" / "report"
    assert (report / "magic_vs_push_threshold.png").stat().st_size > 0
    assert (report / "quality_vs_team_size.png").stat().st_size > 0  # a curve per k
    magic = json.loads((report / "magic_team_size.json").read_text())
    assert sorted(magic) == ["push_threshold = 0", "push_threshold = 2"]
    assert "magic_vs_push_threshold.png" in (report / "report.md").read_text()


def test_learning_curves_band_the_sem_of_the_smoothed_mean():

    offset = np.array([[0.0], [2.0]]) + np.zeros((2, 100))
    x, mean, sem = curve_with_sem(offset)  # 100 episodes: smoothed over 2
    assert len(x) == len(mean) == 99 and x[0] == 1
    assert np.allclose(mean, 1.0) and np.allclose(sem, 1.0)  # std [0, 2] / sqrt(2)
    # Runs that swing in opposite phases: each episode's SEM is 1, but the smoothed runs agree.
    swing = np.array([1.0, -1.0] * 50)
    _, mean, sem = curve_with_sem(np.stack([swing, -swing]))
    assert np.allclose(mean, 0.0) and np.allclose(sem, 0.0)
    assert np.isnan(curve_with_sem(offset[:1])[2]).all()  # one run: no spread to estimate


def test_magic_team_size_bootstrap():
    def cell(n, successes):
        return n, 100.0 * np.array(successes, dtype=float)

    def by_size(cells):  # team sizes, then each cell's greedy scores per run
        return [n for n, _ in cells], [s for _, s in cells]

    clear = [cell(1, [0] * 20), cell(2, [1] * 18 + [0] * 2), cell(3, [1] * 5 + [0] * 15)]
    m = magic_team_size(*by_size(clear), n_boot=500)
    assert m["team_size"] == 2 and m["score"] == pytest.approx(90.0)
    assert m["size_interval_95"] == [2, 2]
    tied = magic_team_size(*by_size([cell(1, [1] * 6), cell(2, [1] * 6)]), n_boot=400)
    assert tied["tied_sizes"] == [1, 2]
    assert 0.3 < tied["bootstrap_share"][1] < 0.7  # ties broken at random, not to the smaller
    assert best_sizes(tied) == "tie: 1, 2" and best_sizes(m) == "2"  # as report.md shows them
    close = [cell(1, [1] * 10 + [0] * 10), cell(2, [1] * 11 + [0] * 9)]
    m = magic_team_size(*by_size(close), n_boot=500)
    assert m["team_size"] == 2 and m["size_interval_95"] == [1, 2]  # uncertain
    assert 0.2 < m["bootstrap_share"][1] < 0.8


@pytest.mark.slow
def test_a_packed_study_gives_every_cell_what_it_gives_unpacked(tmp_path, capsys):
    """A tiny W_f study: its three cells train as one (a pack) or one by one (--no-pack), with
    bit-identical cell results; every cell's run directory looks the same either way."""
    import json

    import torch

    from sosrl.modules import load_networks

    study = {
        **TINY,
        "name": "tiny_w_f",
        "grid": {"env.w_f": [0.0, 1.0, 10.0]},
        "overrides": {
            **TINY["overrides"],
            "n_agents": 2,
            "env.max_steps": 40,
            "train.episodes": 8,
            "train.batch_size": 8,
        },
        "eval": {"noise": [0.1], "team_sizes": [2], "sets": 2, "episodes": 2},
    }
    path = write(tmp_path, study)
    out = {}
    for mode, extra in (("packed", []), ("alone", ["--no-pack"])):
        assert main(["study", path, "--out", str(tmp_path / mode), *extra]) == 0
        out[mode] = tmp_path / mode / "tiny_w_f-quick"
    assert "3 cells in 1 training of 6 runs (packed)" in capsys.readouterr().out
    (pack,) = (out["packed"] / "packs").iterdir()  # one training, its checkpoint beside
    assert (pack / "checkpoint.pt").is_file() and not (out["alone"] / "packs").exists()
    for cell in ("env.w_f=0.0", "env.w_f=1.0", "env.w_f=10.0"):
        packed, alone = out["packed"] / "cells" / cell, out["alone"] / "cells" / cell
        for name in ("summary.json", "eval/results.json"):
            assert json.loads((packed / name).read_text()) == json.loads((alone / name).read_text())
        a, b = np.load(packed / "episodes.npz"), np.load(alone / "episodes.npz")
        assert a.files == b.files and all(np.array_equal(a[k], b[k]) for k in a.files)
        nets = [load_networks(d / "networks.pt") for d in (packed, alone)]
        for p, q in zip(*(n.parameters() for n in nets), strict=True):
            assert torch.equal(p, q)
        meta = [torch.load(d / "networks.pt", weights_only=True)["meta"] for d in (packed, alone)]
        assert meta[0] == meta[1]
        assert (packed / "tb").is_dir() and (packed / "config.yaml").is_file()
    # The cells differ: W_f changes what they learn.
    returns = [
        np.load(out["packed"] / "cells" / c / "episodes.npz")["returns"]
        for c in ("env.w_f=0.0", "env.w_f=10.0")
    ]
    assert not np.array_equal(*returns)
    # A finished packed study, run again, trains nothing.
    before = (out["packed"] / "cells" / "env.w_f=0.0" / "networks.pt").stat().st_mtime_ns
    assert main(["study", path, "--out", str(tmp_path / "packed"), "--no-progress"]) == 0
    assert (out["packed"] / "cells" / "env.w_f=0.0" / "networks.pt").stat().st_mtime_ns == before


def test_the_complexity_figure_draws_intervals_that_miss_their_point():
    from sosrl.studies.cells import CellData
    from sosrl.studies.figures import magic_against

    def cell(k, n):
        values = {"env.push_threshold": k, "n_agents": n}
        return CellData(f"k{k}n{n}", values, n, np.zeros((2, 4)), {}, np.zeros(2), [], Path("."))

    cells = [cell(k, n) for k in (0, 2) for n in (1, 2)]
    tie = {"team_size": 1, "tied_sizes": [1, 2], "score": 50.0, "size_interval_95": [2, 2],
           "score_interval_95": [62.5, 100.0], "bootstrap_share": {2: 1.0}}  # fmt: skip
    magic = {"push_threshold = 0": tie, "push_threshold = 2": {**tie, "team_size": 2}}
    assert magic_against(cells, magic, "env.push_threshold", "k") is not None


def test_the_learning_curves_of_forty_cells_fit_their_figure_with_the_legend_beside_them():
    import warnings

    from sosrl.studies.cells import CellData
    from sosrl.studies.figures import learning_curves, reward_terms

    rng = np.random.default_rng(0)
    cells = [
        CellData(
            f"c{i}",
            {"env.push_threshold": i // 10, "n_agents": i % 10 + 1},
            i % 10 + 1,
            rng.random((2, 50)),
            {"goal": rng.random((2, 50)), "collision": rng.random((2, 50))},
            np.zeros(2),
            [],
            Path("."),
        )
        for i in range(40)
    ]
    for draw in (learning_curves, reward_terms):
        fig = draw(cells)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # matplotlib's "Tight layout not applied"
            fig.tight_layout()
        axes = fig.axes[-1]
        legend = axes.get_legend()
        assert legend is not None and len(legend.get_texts()) == 40
        fig.canvas.draw()
        beside = legend.get_window_extent().x0 >= axes.get_window_extent().x1
        assert beside, draw.__name__


def test_the_learners_study_preset_plans_every_learner_at_every_team_size():
    study = load_study("box_pushing_learners")
    learners = ("iql", "vdn", "qmix", "shared")
    for scale in ("quick", "medium", "paper"):
        cells = plan(study, scale, [])
        sizes = sorted({c.config.n_agents for c in cells})
        assert len(cells) == len(learners) * len(sizes), scale
        for learner in learners:  # every learner at every team size of the scale
            mine = [c for c in cells if c.config.train.learner == learner]
            assert sorted(c.config.n_agents for c in mine) == sizes, (scale, learner)
        # the authors' implementation, trained alike but for the learner
        authors = load_config("box_pushing_authors")
        for c in cells:
            assert c.config.env == authors.env, c.id
    paper = plan(study, "paper", [])
    assert sorted({c.config.n_agents for c in paper}) == list(range(1, 11))
    for c in plan(study, "medium", []):  # as the ablation's medium: 48 runs, 30,000 env steps
        assert (c.config.train.runs, c.config.train.env_steps) == (48, 30_000), c.id


def test_the_large_box_presets_are_the_authors_but_for_the_box_and_its_walls():
    small, large = load_config("box_pushing_authors"), load_config("box_pushing_authors_large")
    assert large.env.box_size == (225.0, 90.0) and large.env.layout == "authors_wide"
    assert large.env.wall_points == LAYOUTS["authors_wide"]["wall_points"]
    keys = {"box_size", "layout", "wall_points"}
    assert dataclasses.replace(large.env, **{k: getattr(small.env, k) for k in keys}) == small.env
    assert large.train == small.train and large.n_agents == small.n_agents
    # Its team-size study is the small box's, cell for cell, on the large box.
    for scale in ("quick", "medium", "paper"):
        a = plan(load_study("box_pushing_authors_team_sizes"), scale, [])
        b = plan(load_study("box_pushing_authors_large_team_sizes"), scale, [])
        assert [c.id for c in a] == [c.id for c in b], scale
        for x, y in zip(a, b, strict=True):
            env = dataclasses.replace(x.config.env, **{k: getattr(large.env, k) for k in keys})
            assert y.config == dataclasses.replace(x.config, env=env), (scale, x.id)


def test_the_authors_study_presets_plan():
    names = ("box_pushing_authors_team_sizes", "box_pushing_authors_large_team_sizes")
    for name in (*names, "box_pushing_authors_ablation"):
        study = load_study(name)
        quick, medium, paper = (plan(study, s, []) for s in ("quick", "medium", "paper"))
        assert 1 <= len(quick) < len(medium) <= len(paper)
        # paper: the authors' 100 runs of 8,000 episodes
        assert all((c.config.train.runs, c.config.train.episodes) == (100, 8000) for c in paper)
        for c in medium:  # 48 runs (a SEM of at most ~7 points), a step budget binding first
            tc = c.config.train
            assert tc.runs >= 48 and tc.compile, name
            assert 0 < tc.env_steps < tc.episodes * c.config.env.max_steps, name
            assert tc.learning_starts + tc.eps_steps < tc.env_steps, name
    ablation = load_study("box_pushing_authors_ablation")
    cells = {c.id: c.config for c in plan(ablation, "paper", [])}
    authors = load_config("box_pushing_authors", ["n_agents=3", "train.runs=100"])
    full = cells["variant=full,n_agents=3"]
    assert full == dataclasses.replace(
        authors, train=dataclasses.replace(authors.train, episodes=8000)
    )
    for name, overrides in ablation.variants.items():
        cfg = cells[f"variant={name},n_agents=3"]
        assert (cfg == full) == (name == "full"), name  # every other variant changes something
        for key in overrides:  # and each key it names differs from the full variant's
            section, field = key.split(".")
            assert getattr(getattr(cfg, section), field) != getattr(getattr(full, section), field)
    medium = {c.id.split(",")[0] for c in plan(ablation, "medium", [])}
    assert len(medium) == 15 and medium < {f"variant={v}" for v in ablation.variants}
    # old_code is box_pushing_authors before the parity with the authors' logs: both values.
    old = cells["variant=old_code,n_agents=3"]
    assert (old.env.distance_scale, old.train.init) == (1.0, "tf1")
    assert dataclasses.replace(old, env=full.env, train=full.train) == full
    # Every difference reverted at once is the paper's text itself (box_pushing), at the budget
    # of the scale, so the ablation's table holds both ends.
    text = load_config("box_pushing", ["n_agents=3", "train.episodes=8000"])
    assert cells["variant=text,n_agents=3"] == text
