"""``sosrl study --estimate``: planned as a run plans it, nothing written, the trainer's update
schedule, a known list schedule, and a prediction of the right size for a tiny study."""

from __future__ import annotations

import hashlib
import multiprocessing
import time
from pathlib import Path

import pytest
import yaml
from helpers import EASY_STUDY_LAYOUT

import sosrl.cli.study
import sosrl.studies.estimate as estimate
from sosrl.bench.calibration import beside
from sosrl.cli import main
from sosrl.experiment import load_config
from sosrl.studies.cluster import Workers, end_of, local_cluster, peak_at_once, schedule
from sosrl.studies.config import load_study
from sosrl.studies.estimate import Calibrator, StudyEstimate, estimate_study
from sosrl.studies.estimate.calibrate import calibration_config
from sosrl.studies.estimate.price import cell_steps
from sosrl.studies.runner import planned
from sosrl.studies.units import plan_trainings
from sosrl.trainers.learner import build_learner
from sosrl.trainers.loop import step_learner, updates_between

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
        assert t.steps == BUDGET
        for cell in t.cells:
            assert (cell.steps, cell.steps_most, cell.basis, cell.mark) == (
                BUDGET, BUDGET, "budget", "=",
            )  # fmt: skip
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
    """Two workers: packs sized for two slots, handed out in the plan's order, every time
    multiplied by the side-by-side factor (fixed here; measured in the slow test below); the
    calibrations come from the cache of the estimate made before."""
    calibrator: Calibrator = estimated["calibrator"]
    known = len(calibrator.trainings)
    study = load_study(str(estimated["source"]))
    out = estimated["root"] / "out"
    workers = local_cluster(2)
    calibrator.side = 1.5
    try:
        est = estimate_study(study, "quick", [], out, workers=workers, calibrator=calibrator)
    finally:
        calibrator.side = None
    study_dir, cells = planned(study, "quick", [], out)
    units, _ = plan_trainings(study_dir, cells, True, None, 2, workers.slot_bytes)
    assert [[e.id for e in t.cells] for t in est.trainings] == [[c.id for c in u] for u in units]
    assert len(calibrator.trainings) == known  # the same packs: nothing calibrated again
    durations = [t.seconds for t in est.trainings]
    assert est.wall_s == pytest.approx(end_of(schedule(durations, 2)))
    assert est.wall_s < sum(durations)
    assert {slot.worker for slot in est.slots} == {0, 1}
    assert est.side_by_side == 1.5
    alone = {t.cells[0].id: t for t in estimated["estimate"].trainings}
    for t in est.trainings:  # the same packs as alone, here: each time 1.5 × alone's
        assert t.train_s == pytest.approx(1.5 * alone[t.cells[0].id].train_s)
        assert t.eval_s == pytest.approx(1.5 * alone[t.cells[0].id].eval_s)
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
    assert end_of(schedule([3, 3, 2, 2, 2], 2)) == 7
    assert end_of(schedule([5, 1, 1, 1, 1, 1], 2)) == 5
    assert end_of(schedule([1, 1, 1, 1, 1, 5], 2)) == 7
    assert end_of(schedule([4, 4, 4], 1)) == 12
    assert end_of(schedule([4, 4, 4], 5)) == 4
    assert end_of(schedule([], 3)) == 0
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
    updated = [step_learner(learner)[1] is not None for _ in range(70)]
    learner.collector.shutdown()
    for first, last in ((0, 70), (0, 20), (0, 21), (25, 70), (40, 41), (70, 70)):
        assert updates_between(first, last, cfg.train) == sum(updated[first:last]), (first, last)
    plain = load_config("box_pushing", ["train.batch_size=32"])
    assert updates_between(0, 100, plain.train) == 100 - 31  # from the step with a mini-batch on


def test_steps_from_episodes_are_bounded_by_the_time_limit():
    cfg = load_config("box_pushing", ["train.episodes=10", "env.max_steps=50"])
    assert cell_steps(cfg, 20.0) == (200, 500, "episodes", 20.0)
    assert cell_steps(cfg, 50.0) == (500, 500, "time limit", 50.0)
    assert cell_steps(cfg, 80.0) == (500, 500, "time limit", 50.0)  # no longer than the limit
    assert cell_steps(cfg, None) == (500, 500, "time limit", 50.0)  # none ended
    budget = load_config("box_pushing", ["train.episodes=10", "train.env_steps=300"])
    assert cell_steps(budget, 40.0) == (300, 300, "budget", 40.0)
    assert cell_steps(budget, 20.0) == (200, 300, "episodes", 20.0)  # the episodes end it first


def test_the_compiled_speed_up_is_against_eager_timings_before_and_just_after(monkeypatch):
    """The compiled timing is set against the mean of the eager calibration before it and an
    eager timing made again just after it: the machine drifts over the compile."""
    from sosrl.bench.calibration import TrainingTiming

    cfg = load_config("box_pushing", ["train.runs=2", "n_agents=2"])
    calls: list[bool] = []
    timings = {  # (eager before, compiled, eager after) by call
        0: TrainingTiming(2.0, 8.0, 1.0, 1.0, (None,), ({},)),
        1: TrainingTiming(1.0, 2.0, 1.5, 21.0, (None,), ({},)),
        2: TrainingTiming(4.0, 4.0, 1.0, 1.0, (None,), ({},)),
    }

    def fake_train(self, configs, compile=False):
        calls.append(compile)
        return timings[len(calls) - 1]

    monkeypatch.setattr(Calibrator, "_train", fake_train)
    calibrator = Calibrator()
    fast = calibrator.speedup([cfg])
    assert calls == [False, True, False]  # eager, compiled, eager again
    assert (fast.acting, fast.update) == (pytest.approx(3.0), pytest.approx(3.0))
    assert fast.compile_s == pytest.approx(20.5)  # build and warm-up over the first eager's
    assert calibrator.training([cfg])[0] is timings[0]  # the prices stay the first eager's
    assert calibrator.speedup([cfg]) is fast and calls == [False, True, False]  # once a task


@pytest.mark.slow  # compiles a training (tens of seconds)
def test_the_compiled_speed_up_is_measured_once_a_task_and_applied():
    cfg = load_config("box_pushing", ["train.runs=2", "n_agents=2", "train.compile=true"])
    calibrator = Calibrator(steps=40, seconds=2.0)
    fast = calibrator.speedup([cfg])
    assert fast.acting > 0 and fast.update > 0 and fast.compile_s > 0
    assert calibrator.speedup([cfg]) is fast and len(calibrator.trainings) == 1  # eager's, once
    eager = calibrator.training([cfg])[0]
    assert eager.update_s / fast.update > 0


@pytest.mark.slow  # spawns a process that imports torch and trains
def test_a_side_by_side_timing_runs_beside_other_trainings():
    cfg = calibration_config(load_config("box_pushing", ["train.runs=2", "n_agents=2"]), 4000)
    assert beside(lambda: len(multiprocessing.active_children()), [cfg], 1, 1) == 1
    assert multiprocessing.active_children() == []
    calibrator = Calibrator(steps=40, seconds=2.0)
    factor = calibrator.side_by_side([cfg], 2, 1)
    assert 1.0 <= factor < 10 and calibrator.side == factor
    assert calibrator.side_alone is not None and min(calibrator.side_alone) > 0
    assert calibrator.side_by_side([cfg], 2, 1) == factor  # measured once


def test_the_side_by_side_factor_is_against_timings_alone_just_before_and_after(monkeypatch):
    """The machine drifts: the factor sets the timing beside others against the mean of two
    timings alone that bracket it, never against the cached calibration from earlier."""
    import sosrl.studies.estimate.calibrate as calibrate
    from sosrl.bench.calibration import TrainingTiming

    cfg = load_config("box_pushing", ["train.runs=2", "n_agents=2", "train.learn_every=2"])
    order: list[str] = []

    def timing(acting: float, update: float) -> TrainingTiming:
        return TrainingTiming(acting, update, 0.0, 0.0, (None,), ({},))

    alone = iter([timing(1.0, 2.0), timing(3.0, 2.0)])  # 2.0 and 4.0 s an env step (every 2)
    monkeypatch.setattr(
        Calibrator,
        "_train",
        lambda self, configs, compile=False: order.append("alone") or next(alone),
    )

    def fake_beside(run, cells, others, threads):
        order.append(f"beside {others}")
        assert cells[0].train.learn_every == 2  # the others train on the cell's own schedule
        return timing(5.0, 4.0)  # 7.0 s an env step

    monkeypatch.setattr(calibrate, "beside", fake_beside)
    calibrator = Calibrator()
    calibrator.trainings["cached"] = timing(100.0, 100.0)  # an earlier timing: not used
    assert calibrator.side_by_side([cfg], 3, 1) == pytest.approx(7.0 / 3.0)
    assert order == ["alone", "beside 2", "alone"]
    assert calibrator.side_alone == (2.0, 4.0)
    assert calibrator.side_by_side([cfg], 3, 1) == pytest.approx(7.0 / 3.0)  # measured once
    assert order == ["alone", "beside 2", "alone"]
    # Never below 1: a timing beside others that came out faster is noise.
    fast = Calibrator()
    alone = iter([timing(5.0, 4.0), timing(5.0, 4.0)])
    monkeypatch.setattr(calibrate, "beside", lambda *a: timing(1.0, 2.0))
    assert fast.side_by_side([cfg], 2, 1) == 1.0
    assert Calibrator().side_by_side([cfg], 1, 1) == 1.0  # alone: nothing to time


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
