"""``sosrl study --estimate``: planned as a run plans it, nothing written, the trainer's update
schedule, a known list schedule, and a prediction of the right size for a tiny study."""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

import pytest
import yaml
from helpers import EASY_STUDY_LAYOUT

import sosrl.cli.study
import sosrl.studies.estimate as estimate
from sosrl.cli import main
from sosrl.experiment import load_config
from sosrl.studies.config import load_study
from sosrl.studies.estimate import (
    Calibrator,
    StudyEstimate,
    Workers,
    cell_steps,
    compiled_speedup,
    estimate_study,
    local_cluster,
    makespan,
    peak_at_once,
    schedule,
    updates_in,
)
from sosrl.studies.runner import planned
from sosrl.studies.units import plan_trainings
from sosrl.trainers.learner import build_learner
from sosrl.trainers.loop import iteration

BUDGET = 400
STUDY = {
    "name": "est",
    "base": "box_pushing",
    "grid": {"env.w_f": [0, 10], "n_agents": [2, 3]},  # two packs of two cells
    "overrides": {
        **EASY_STUDY_LAYOUT,
        "train.eps_steps": 2000,
        "train.runs": 2,
        "train.episodes": 5000,  # never binds: the step budget ends every run
        "train.env_steps": BUDGET,
    },
    "eval": {"noise": [0.1], "team_sizes": [1, 2], "sets": 2, "episodes": 4},
}


def snapshot(root: Path) -> dict[str, str]:
    """Every file under ``root``: its relative path and sha256."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() or p.is_symlink()
    }


@pytest.fixture(scope="module")
def estimated(tmp_path_factory, monkeypatch_module):
    """``sosrl study est.yaml --estimate``: its folder hashed before and after, its stdout,
    and the estimate and calibrator it made (kept by a spy on ``estimate_study``)."""
    root = tmp_path_factory.mktemp("estimate")
    source = root / "est.yaml"
    source.write_text(yaml.safe_dump(STUDY))
    made: dict = {}

    def spy(*args, **kwargs):
        made["calibrator"] = kwargs["calibrator"]
        made["estimate"] = estimate_study(*args, **kwargs)
        return made["estimate"]

    monkeypatch_module.setattr(sosrl.cli.study, "estimate_study", spy)
    before = snapshot(root)
    started = time.perf_counter()
    code = main(["study", str(source), "--out", str(root / "out"), "--estimate", "--no-progress"])
    made["seconds"] = time.perf_counter() - started
    return {
        "root": root,
        "source": source,
        "code": code,
        "before": before,
        "after": snapshot(root),
        **made,
    }


@pytest.fixture(scope="module")
def monkeypatch_module():
    with pytest.MonkeyPatch.context() as mp:
        yield mp


def test_estimate_writes_nothing(estimated, capsys):
    assert estimated["code"] == 0
    assert not (estimated["root"] / "out").exists()
    assert estimated["after"] == estimated["before"]


def test_estimate_lists_every_training_as_the_run_plans_it(estimated, capsys):
    est: StudyEstimate = estimated["estimate"]
    study = load_study(str(estimated["source"]))
    study_dir, cells = planned(study, "quick", [], estimated["root"] / "out")
    units, _ = plan_trainings(study_dir, cells, pack=True, pack_max=None)
    assert len(units) == 2 and all(len(u) == 2 for u in units)  # packed by team size
    assert [[e.id for e in t.cells] for t in est.trainings] == [[c.id for c in u] for u in units]
    assert [t.runs for t in est.trainings] == [4, 4]
    assert [t.agents for t in est.trainings] == [u[0].config.n_agents for u in units]
    assert est.cells == 4 and est.done == []


def test_the_predicted_steps_are_the_step_budget(estimated):
    est: StudyEstimate = estimated["estimate"]
    for t in est.trainings:
        assert t.steps == t.steps_most == BUDGET
        for cell in t.cells:
            assert (cell.steps, cell.basis, cell.mark) == (BUDGET, "budget", "=")
        assert t.seconds_per_step > 0 and t.train_s > 0 and t.eval_s > 0
        assert t.peak_bytes > est.base_bytes
    assert est.wall_s == pytest.approx(sum(t.seconds for t in est.trainings))


def test_the_printed_table_names_every_cell_and_the_totals(estimated, capsys):
    est: StudyEstimate = estimated["estimate"]
    text = estimate.format_estimate(est)
    for t in est.trainings:
        for cell in t.cells:
            assert cell.id in text
    assert f"={BUDGET:,}" in text
    assert "study: about" in text and "peak memory about" in text and "calibration:" in text
    assert "nothing is written" in text


def test_a_local_cluster_plans_for_its_workers_and_schedules_them(estimated, tmp_path):
    """Two workers: packs sized for two slots, handed out in the plan's order; the calibrations
    come from the cache of the estimate made before."""
    calibrator: Calibrator = estimated["calibrator"]
    known = len(calibrator.trainings)
    study = load_study(str(estimated["source"]))
    out = estimated["root"] / "out"
    workers = local_cluster(2)
    est = estimate_study(study, "quick", [], out, workers=workers, calibrator=calibrator)
    study_dir, cells = planned(study, "quick", [], out)
    units, _ = plan_trainings(study_dir, cells, True, None, 2, workers.slot_bytes)
    assert [[e.id for e in t.cells] for t in est.trainings] == [[c.id for c in u] for u in units]
    assert len(calibrator.trainings) == known  # the same packs: nothing calibrated again
    durations = [t.seconds for t in est.trainings]
    assert est.wall_s == pytest.approx(makespan(durations, 2, largest_first=False))
    assert est.wall_s < sum(durations)
    assert {t.slot.worker for t in est.trainings} == {0, 1}
    assert not out.exists()


def test_schedule_hands_each_job_to_the_first_free_worker():
    slots = schedule([3, 3, 2, 2, 2], 2)
    assert [(s.worker, s.start, s.end) for s in slots] == [
        (0, 0, 3),
        (1, 0, 3),
        (0, 3, 5),
        (1, 3, 5),
        (0, 5, 7),
    ]
    # Largest first is greedy, not optimal: {3, 3} | {2, 2, 2} would take 6.
    assert makespan([2, 3, 2, 3, 2], 2) == 7
    assert makespan([5, 1, 1, 1, 1, 1], 2) == 5
    assert makespan([1, 1, 1, 1, 1, 5], 2, largest_first=False) == 7
    assert makespan([4, 4, 4], 1) == 12
    assert makespan([4, 4, 4], 5) == 4
    assert makespan([], 3) == 0
    with pytest.raises(ValueError):
        schedule([1.0], 0)


def test_peak_at_once_adds_the_jobs_that_overlap_and_the_idle_workers():
    slots = schedule([3, 1, 1], 2)  # worker 0: 0–3; worker 1: 0–1 then 1–2
    assert peak_at_once(slots, [10, 20, 5], idle=1, workers=2) == 30
    assert peak_at_once(schedule([2], 3), [10], idle=1, workers=3) == 12


def test_updates_follow_the_trainers_schedule():
    """learning_starts and learn_every: the count of updates the trainer does, step by step."""
    cfg = load_config(
        "box_pushing",
        [
            "train.runs=1",
            "n_agents=1",
            "train.batch_size=8",
            "train.learning_starts=20",
            "train.learn_every=3",
            "env.max_steps=30",
        ],
    )
    learner = build_learner(cfg)
    batches = iter(learner.collector)
    updated = [iteration(learner, next(batches), 8)[1] is not None for _ in range(70)]
    learner.collector.shutdown()
    for first, last in ((0, 70), (0, 20), (0, 21), (25, 70), (40, 41), (70, 70)):
        assert updates_in(first, last, cfg) == sum(updated[first:last]), (first, last)
    plain = load_config("box_pushing", ["train.batch_size=32"])
    assert updates_in(0, 100, plain) == 100 - 31  # from the step with a mini-batch on


def test_steps_from_episodes_are_bounded_by_the_time_limit():
    cfg = load_config("box_pushing", ["train.episodes=10", "env.max_steps=50"])
    assert cell_steps(cfg, 20.0) == (200, 500, "episodes")
    assert cell_steps(cfg, 50.0) == (500, 500, "time limit")
    budget = load_config("box_pushing", ["train.episodes=10", "train.env_steps=300"])
    assert cell_steps(budget, 40.0) == (300, 300, "budget")
    assert cell_steps(budget, 20.0) == (200, 300, "episodes")  # the episodes end it first


def test_compiled_speedup_is_interpolated_in_log_runs():
    points = dict(estimate.COMPILED_SPEEDUP["box_pushing"])
    assert compiled_speedup("box_pushing", 10, "cpu") == pytest.approx(points[10])
    assert compiled_speedup("box_pushing", 1, "cpu") == pytest.approx(points[1])
    middle = compiled_speedup("box_pushing", 32, "cpu")
    assert min(points[10], points[100]) < middle < max(points[10], points[100])
    assert compiled_speedup("box_pushing", 10**6, "cpu") == pytest.approx(points[500])
    assert compiled_speedup("box_pushing", 10, "cuda") == 1.0


def test_estimate_and_status_together_are_refused(estimated, capsys):
    root = estimated["root"]
    argv = ["study", str(estimated["source"]), "--out", str(root / "out"), "--estimate"]
    assert main([*argv, "--status"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--estimate" in err
    assert not (root / "out").exists()


@pytest.mark.slow  # a wall-clock comparison: it trains the study for real
def test_the_prediction_is_of_the_size_of_the_real_study(estimated, tmp_path):
    """Train the study for real and compare its wall time with the prediction: a sanity
    bound (a factor of 3 either way), not a speed assertion — the machine's speed drifts by
    tens of percent within minutes."""
    est: StudyEstimate = estimated["estimate"]
    out = tmp_path / "out"
    started = time.perf_counter()
    assert main(["study", str(estimated["source"]), "--out", str(out), "--no-progress"]) == 0
    measured = time.perf_counter() - started
    assert est.wall_s / 3 < measured < est.wall_s * 3, (est.wall_s, measured)
    # On the finished study nothing is left; with one cell's evaluation gone, only that is
    # priced; and the study directory is left as it was, byte for byte.
    study = load_study(str(estimated["source"]))
    calibrator = estimated["calibrator"]
    again = estimate_study(study, "quick", [], out, workers=Workers(), calibrator=calibrator)
    assert again.trainings == [] and len(again.done) == 4
    cell = est.trainings[0].cells[0].id
    evaluation = out / "est-quick" / "cells" / cell / "eval"
    evaluation.rename(tmp_path / "kept-eval")
    before = snapshot(out)
    partial = estimate_study(study, "quick", [], out, workers=Workers(), calibrator=calibrator)
    assert snapshot(out) == before
    (only,) = partial.trainings
    assert [e.id for e in only.cells] == [cell] and only.cells[0].basis == "trained"
    assert only.train_s == 0 and only.eval_s > 0
