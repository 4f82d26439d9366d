import json
import math

import pytest
from helpers import needs_compiler

from sosrl.cli import main


def test_render_writes_a_png(tmp_path, capsys):
    out = tmp_path / "box.png"
    assert main(["render", "box_pushing", "n_agents=4", "--out", str(out)]) == 0
    assert out.read_bytes().startswith(b"\x89PNG")
    assert "success" in capsys.readouterr().out


def test_render_frame_and_random_policy(tmp_path):
    assert main(["render", "--frame", "--out", str(tmp_path / "f.png")]) == 0
    assert main(["render", "--policy", "random", "--out", str(tmp_path / "r.png")]) == 0
    assert (tmp_path / "f.png").stat().st_size > 0 and (tmp_path / "r.png").stat().st_size > 0


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["env.substeps=0"], "env.substeps"),
        (["env.nope=1"], "env.nope: unknown key"),
        (["missing_preset"], "presets"),
        (["n_agents=1"], "n_agents"),
        (["--scale", "0"], "--scale"),
        (["--scale", "inf"], "--scale: must be a positive number"),
    ],
)
def test_render_errors_before_writing(tmp_path, capsys, argv, message):
    out = tmp_path / "x.png"
    assert main(["render", *argv, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_render_keeps_existing_files_on_bad_input(tmp_path):
    out = tmp_path / "x.png"
    out.write_bytes(b"precious")
    assert main(["render", "env.substeps=0", "--out", str(out)]) == 2
    assert out.read_bytes() == b"precious"
    assert main(["render", "--out", str(tmp_path / "x.jpg")]) == 2


def test_an_existing_output_is_replaced_only_with_force_and_a_runs_own_file_never(tmp_path, capsys):
    out = tmp_path / "x.png"
    out.write_bytes(b"precious")
    assert main(["render", "--frame", "--out", str(out)]) == 2
    assert "--out: exists; add --force to replace it" in capsys.readouterr().err
    assert out.read_bytes() == b"precious"
    assert main(["render", "--frame", "--out", str(out), "--force"]) == 0
    assert out.read_bytes().startswith(b"\x89PNG")
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text("n_agents: 4\n")
    (run / "trajectory.png").write_bytes(b"the run's own picture")
    for argv in (
        ["render", "--frame", "--out", str(run / "trajectory.png"), "--force"],
        ["bench", "--only", "env", "--json", str(run / "summary.json"), "--force"],
    ):
        if argv[0] == "bench":
            (run / "summary.json").write_text("{}")
        assert main(argv) == 2
        assert "is a file of a sosrl run or study; never replaced" in capsys.readouterr().err
    assert (run / "trajectory.png").read_bytes() == b"the run's own picture"
    assert (run / "summary.json").read_text() == "{}"


def test_bench_env_rows_render_as_tables(tmp_path, capsys):
    path = tmp_path / "env.json"
    argv = ["bench", "--quick", "--only", "env", "--envs", "1,3", "--json", str(path)]
    assert main(argv) == 0
    data = json.loads(path.read_text())
    assert data["meta"]["command"] == "sosrl " + " ".join(argv)
    assert [(r["name"], r["num_envs"]) for r in data["results"]][:2] == [
        ("box_pushing", 1),
        ("box_pushing", 3),
    ]
    for r in data["results"]:
        assert_env_row(r)
    capsys.readouterr()
    assert main(["bench", "--tables", str(path)]) == 0
    tables = capsys.readouterr().out
    assert "| box_pushing | 3 |" in tables and "command: `sosrl bench --quick" in tables


def assert_env_row(r: dict) -> None:
    """An env row of `sosrl bench --json` as the bench defines it: measured rates, finite and
    positive, its overhead their quotient; a run is a world, a run-step an env step."""
    rates = (r["env_steps_per_s"], r["bare_steps_per_s"])
    assert all(math.isfinite(x) and x > 0 for x in rates), r
    assert r["overhead"] == r["bare_steps_per_s"] / r["env_steps_per_s"], r
    assert (r["runs"], r["run_steps_per_s"]) == (r["num_envs"], r["env_steps_per_s"]), r


def assert_train_row(r: dict) -> None:
    """A training row: a measured time per step, finite and positive, and run-steps/s the
    row's runs over that time."""
    assert math.isfinite(r["ms_per_step"]) and r["ms_per_step"] > 0, r
    assert r["run_steps_per_s"] == pytest.approx(r["runs"] / (r["ms_per_step"] / 1e3), rel=1e-12)


@pytest.mark.slow
def test_bench_writes_json(tmp_path, capsys):
    from sosrl.bench.breakdown import PHASES

    path = tmp_path / "bench.json"
    argv = [
        "bench",
        "--quick",
        "--envs",
        "1,4",
        "--runs",
        "1,2",
        "--agents",
        "2",
        "--json",
        str(path),
        "--breakdown",
        "--schedule",
        "--assembly-runs",
        "1",
        "--study-runs",
        "1",
    ]
    assert main(argv) == 0
    data = json.loads(path.read_text())
    rows = data["results"]
    assembly = [r for r in rows if r.get("task") == "self_assembly"]
    for r in rows:
        for field in ("name", "runs", "agents", "device", "run_steps_per_s"):
            assert field in r, (field, r)
        assert r["agents"] == (12 if r in assembly else 2), r
        assert r["device"] == "cpu"
        (assert_env_row if r["kind"] == "env" else assert_train_row)(r)
    envs = [(r["name"], r["num_envs"]) for r in rows if r["kind"] == "env"]
    assert envs == [
        (name, n)
        for name in ("box_pushing", "self_assembly_torch", "self_assembly_pymunk")
        for n in (1, 4)
    ]
    box = [r for r in rows if r["kind"] == "train" and r["task"] == "box_pushing"]
    names = [(r["name"], r["runs"]) for r in box if not r["name"].startswith("study")]
    assert names == [("stock_torchrl", 1), ("sosrl", 1), ("floor", 1), ("sosrl", 2), ("floor", 2)]
    # Self-assembly's trainer and floor at its paper team; the study row, packed and not.
    assert sorted((r["name"], r["runs"]) for r in assembly) == [("floor", 1), ("sosrl", 1)]
    study = {r["name"]: r["runs"] for r in box if r["name"].startswith("study")}
    assert study == {"study_packed": 5, "study_one_by_one": 5}  # five W_f cells of one run
    # The top level's ratios are quotients of the rows' timings (their speed is the bench's
    # to report, not a test's to judge).
    assert data["summary_runs"] == 2
    timed = {(r["name"], r["runs"]): r for r in box}
    ours, stock = timed["sosrl", 2], timed["stock_torchrl", 1]
    assert data["speedup_vs_stock"] == ours["run_steps_per_s"] / stock["run_steps_per_s"]
    assert data["fraction_of_floor"] == timed["floor", 2]["ms_per_step"] / ours["ms_per_step"]
    packed, one_by_one = timed["study_packed", 5], timed["study_one_by_one", 5]
    assert data["packed_speedup"] == pytest.approx(
        one_by_one["ms_per_step"] / packed["ms_per_step"], rel=1e-12
    )
    (step,) = data["breakdown"]  # eager only, at the summary's R
    assert (step["name"], step["runs"], step["agents"]) == ("sosrl", 2, 2)
    assert set(step["phases_ms"]) == set(PHASES)
    # Every phase is timed (charged some time), and the times are finite.
    times = [*step["phases_ms"].values(), step["step_ms"], step["floor_ms"]]
    assert all(math.isfinite(ms) and ms > 0 for ms in times), step
    assert step["outside_update_ms"] == pytest.approx(
        sum(ms for name, ms in step["phases_ms"].items() if name != "update")
    )
    # The authors' schedule at the summary's R: five rows, and its ms per env step beside the
    # floor, the floor the acting floor plus an update floor every learn_every steps (with the
    # collector, TorchRL's collector alone plus the same).
    schedule = {r["name"]: r for r in rows if r["kind"] == "schedule"}
    kinds = ("acting_floor", "acting", "collector", "update_floor", "schedule")
    assert list(schedule) == [f"authors_{k}" for k in kinds]
    assert all(r["runs"] == 2 and r["agents"] == 2 for r in schedule.values())
    (mode,) = data["schedule"]
    assert not mode["compiled"] and mode["learn_every"] == 5
    assert mode["schedule_ms"] == schedule["authors_schedule"]["ms_per_step"]
    assert mode["schedule_floor_ms"] == pytest.approx(
        mode["acting_floor_ms"] + mode["update_floor_ms"] / 5, rel=1e-12
    )
    assert mode["collector_ms"] == schedule["authors_collector"]["ms_per_step"]
    assert mode["collector_bound_ms"] == pytest.approx(
        mode["collector_ms"] + mode["update_floor_ms"] / 5, rel=1e-12
    )
    out = capsys.readouterr().out
    assert "env-steps/s" in out and "run-steps/s" in out and "phase by phase" in out
    assert "the authors' schedule" in out
    # The JSON records its command, and renders as the Markdown tables of the docs.
    assert data["meta"]["command"] == "sosrl " + " ".join(argv)
    assert main(["bench", "--tables", str(path)]) == 0
    tables = capsys.readouterr().out
    assert f"command: `sosrl {' '.join(argv)}`" in tables
    assert "| box_pushing | 4 |" in tables and "| sosrl | box_pushing, 2 | 2 |" in tables
    assert "| 5 W_f cells packed | 5 |" in tables and "`packed_speedup` =" in tables
    assert "| update: " in tables
    assert "The authors' schedule (box_pushing_authors) at R = 2:" in tables
    assert "| **the schedule** (an update every 5 env steps) |" in tables
    assert "| TorchRL's collector alone (policy and env, 5 env steps a batch) |" in tables
    (tmp_path / "bad.json").write_text("[1, 2]")
    assert main(["bench", "--tables", str(tmp_path / "bad.json")]) == 2
    assert "bad.json: not a sosrl bench JSON file" in capsys.readouterr().err


def test_bench_rejects_bad_arguments(tmp_path):
    assert main(["bench", "--envs", "0"]) == 2
    assert main(["bench", "--envs", "a,b"]) == 2
    assert main(["bench", "--json", str(tmp_path)]) == 2
    assert main(["bench", "--only", "env", "--breakdown"]) == 2
    assert main(["bench", "--device", "cuda0"]) == 2


def test_bench_learners_option_parses_and_refuses_a_bad_value_in_one_line(monkeypatch, capsys):
    import sosrl.cli.bench as bench

    assert bench._learners("iql, vdn,qmix,shared") == ["iql", "vdn", "qmix", "shared"]
    assert bench._learners("shared,iql") == ["shared", "iql"]  # timed in the order given

    def guard(*args, **kwargs):
        raise AssertionError("the benchmark started: the input was not refused before it")

    monkeypatch.setattr(bench, "_train_part", guard)
    monkeypatch.setattr(bench, "_env_part", guard)
    for value, message in (
        ("iql,coma", "--learners: must be one of ('iql', 'vdn', 'qmix', 'shared') (got 'coma')"),
        ("IQL", "--learners: must be one of"),
        ("vdn,vdn", "--learners: names a learner twice (got 'vdn')"),
        (",", "--learners: expected comma-separated learners"),
    ):
        assert main(["bench", "--only", "train", "--learners", value]) == 2, value
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, (value, err)
    assert main(["bench", "--only", "env", "--learners", "vdn"]) == 2
    err = capsys.readouterr().err
    assert "--learners: times the trainer: drop --only env" in err and err.count("\n") == 1


def train_table_line(r: dict, stock: dict, floor: dict) -> str:
    """The line of ``sosrl bench --tables`` for a box-pushing trainer row ``r``, from the rows'
    own numbers: against the stock loop and the floor it was timed in turns with."""
    learner = r["name"].removeprefix("sosrl_").removesuffix("_compiled")
    label = ", ".join(["sosrl", learner] + ["compiled"] * r["name"].endswith("_compiled"))
    return (
        f"| {label} | box_pushing, {r['agents']} | {r['runs']} | {r['run_steps_per_s']:,.0f} "
        f"| {r['ms_per_step']:.2f} | {r['run_steps_per_s'] / stock['run_steps_per_s']:.1f} "
        f"| {floor['ms_per_step'] / r['ms_per_step']:.2f} |"
    )


def test_bench_learner_rows_go_to_the_json_and_the_tables_eager_and_compiled(
    tmp_path, monkeypatch, capsys
):
    """The wiring of --learners, with the timings replaced by known ones: each learner's
    trainer is timed at the summary's R (100), compiled too, beside a floor of its own; its rows
    reach the JSON and the tables, and the summary stays that of the plain trainer rows."""
    import sosrl.cli.bench as bench
    from sosrl.bench.training import row, row_name

    calls = []

    def side_by_side(
        runs, agents=5, device="cpu", min_time=2.0, compile=False, task="box_pushing", learner=None
    ):
        calls.append((runs, compile, task, learner))
        timed = {}
        for compiled in (False, True) if compile else (False,):
            for base in ("floor", "sosrl"):
                name = row_name(base, learner, compiled)
                seconds = 1e-3 * (1 + len(calls) + 3 * len(timed))  # distinct, known
                timed[name] = row(name, runs, agents, device, seconds, task)
        return timed

    monkeypatch.setattr(bench, "require_compiler", lambda device, field: None)
    monkeypatch.setattr(
        bench, "bench_stock", lambda n, device, min_time: row("stock_torchrl", 1, n, device, 0.05)
    )
    monkeypatch.setattr(bench, "bench_side_by_side", side_by_side)
    monkeypatch.setattr(bench, "_assembly_part", lambda runs, args, min_time: [])
    monkeypatch.setattr(bench, "_study_part", lambda args, min_time: ([], {}))
    path = tmp_path / "bench.json"
    learners = ["iql", "vdn", "qmix", "shared"]
    argv = ["bench", "--only", "train", "--runs", "1,100,1000", "--agents", "3", "--compile"]
    argv += ["--learners", ",".join(learners), "--json", str(path)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert calls == [(r, True, "box_pushing", None) for r in (1, 100, 1000)] + [
        (100, True, "box_pushing", learner) for learner in learners
    ]
    data = json.loads(path.read_text())
    rows = data["results"]
    names = [(r["name"], r["runs"]) for r in rows]
    ours = [
        (row_name(base, learner, compiled), 100)
        for learner in learners
        for base in ("sosrl", "floor")
        for compiled in (False, True)
    ]
    assert names[: -len(ours)] == [("stock_torchrl", 1)] + [
        (name, r)
        for r in (1, 100, 1000)
        for name in ("sosrl", "sosrl_compiled", "floor", "floor_compiled")
    ]
    assert names[-len(ours) :] == ours
    for r in rows:
        assert_train_row(r)
        assert (r["agents"], r["task"]) == (3, "box_pushing"), r
    timed = {r["name"]: r for r in rows if r["runs"] == 100}
    stock = rows[0]
    assert data["summary_runs"] == 100  # the summary is the plain trainer's, as without
    assert data["speedup_vs_stock"] == timed["sosrl"]["run_steps_per_s"] / stock["run_steps_per_s"]
    assert (
        data["fraction_of_floor"] == timed["floor"]["ms_per_step"] / timed["sosrl"]["ms_per_step"]
    )
    capsys.readouterr()
    assert main(["bench", "--tables", str(path)]) == 0
    tables = capsys.readouterr().out
    for learner in learners:
        for compiled in (False, True):
            r = timed[row_name("sosrl", learner, compiled)]
            floor = timed[row_name("floor", learner, compiled)]  # compiled alike
            assert train_table_line(r, stock, floor) in tables.splitlines(), r
            label = "floor, beside sosrl, " + learner + ", compiled" * compiled
            assert f"| {label} | box_pushing, 3 | 100 | {floor['run_steps_per_s']:,.0f} |" in tables
            # printed as the trainer rows are: against the eager floor of its own group
            eager_floor = timed[row_name("floor", learner)]
            label = f"sosrl, {learner}" + ", compiled" * compiled
            printed = (
                f"{label:<26}{100:>6}{r['run_steps_per_s']:>14,.0f}{r['ms_per_step']:>10.2f}"
                f"{r['run_steps_per_s'] / stock['run_steps_per_s']:>10.1f}"
                f"{eager_floor['ms_per_step'] / r['ms_per_step']:>13.2f}"
            )
            assert printed in out.splitlines(), printed
        fraction = floor["ms_per_step"] / r["ms_per_step"]
        assert f"compiled floor / compiled sosrl, {learner}: {fraction:.2f}" in out


@pytest.mark.parametrize(
    "learners", [pytest.param(v, marks=pytest.mark.slow) for v in ("vdn", "iql,vdn,qmix,shared")]
)
def test_bench_times_each_learner_as_the_trainer_rows(tmp_path, monkeypatch, capsys, learners):
    """Measured: each learner's trainer timed beside its floor as the trainer rows are (the
    self-assembly and study parts are left out, to keep it short)."""
    import sosrl.cli.bench as bench

    monkeypatch.setattr(bench, "_assembly_part", lambda runs, args, min_time: [])
    monkeypatch.setattr(bench, "_study_part", lambda args, min_time: ([], {}))
    path = tmp_path / "bench.json"
    argv = ["bench", "--quick", "--only", "train", "--runs", "1", "--agents", "2"]
    argv += ["--learners", learners, "--json", str(path)]
    assert main(argv) == 0
    data = json.loads(path.read_text())
    rows = data["results"]
    for r in rows:
        assert_train_row(r)
        assert (r["agents"], r["task"], r["device"]) == (2, "box_pushing", "cpu"), r
    names = [(r["name"], r["runs"]) for r in rows]
    ours = [(f"{b}_{learner}", 1) for learner in learners.split(",") for b in ("sosrl", "floor")]
    assert names == [("stock_torchrl", 1), ("sosrl", 1), ("floor", 1), *ours]
    capsys.readouterr()
    assert main(["bench", "--tables", str(path)]) == 0
    tables = capsys.readouterr().out.splitlines()
    timed = {r["name"]: r for r in rows[1:]}
    for learner in learners.split(","):
        r, floor = timed[f"sosrl_{learner}"], timed[f"floor_{learner}"]
        assert train_table_line(r, rows[0], floor) in tables, (r, tables)


def test_train_writes_a_run_directory_with_tensorboard_logs(tmp_path, capsys):
    from helpers import EASY_LAYOUT
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    argv = [
        "train",
        *EASY_LAYOUT,
        "train.runs=2",
        "train.episodes=8",
        "train.log_every=20",
        f"train.out_dir={tmp_path}",
        "train.name=tiny",
        "--no-progress",
    ]
    assert main(argv) == 0
    run = tmp_path / "tiny"
    for name in ("config.yaml", "episodes.npz", "networks.pt", "summary.json", "trajectory.png"):
        assert (run / name).is_file(), name
    assert "greedy test" in capsys.readouterr().out
    events = EventAccumulator(str(run / "tb"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    for tag in (
        "episode/return",
        "episode/return_sem",
        "episode/success_rate",
        "episode/reward_rotation",
        "train/epsilon",
        "train/loss",
        "train/q_mean",
        "perf/run_steps_per_s",
    ):
        assert tag in tags, tag
    assert "runs/return/000" in tags and "runs/return/001" in tags
    assert "runs/reward_distance/001" in tags and "runs/reward_goal/000" in tags
    assert "greedy/trajectory" in events.Tags()["images"]
    # A second training into the same directory is refused before anything runs.
    before = (run / "networks.pt").read_bytes()
    assert main(argv) == 2
    assert "not empty" in capsys.readouterr().err
    assert (run / "networks.pt").read_bytes() == before


def test_a_resume_from_a_bad_checkpoint_fails_before_writing_anything(tmp_path, capsys):
    from sosrl.experiment import load_config
    from sosrl.rundir import write_config

    run = tmp_path / "run"
    (run / "tb").mkdir(parents=True)
    write_config(load_config("box_pushing_quick"), run)
    (run / "checkpoint.pt").write_bytes(b"truncated")
    (run / "tb" / "events.out.tfevents.1.host").write_bytes(b"what was logged")
    before = {f.name: f.read_bytes() for f in (run / "tb").iterdir()}
    assert main(["train", "--resume", str(run)]) == 2
    assert "checkpoint.pt: not a readable sosrl checkpoint" in capsys.readouterr().err
    # No new event file (whose start marker would purge the history in TensorBoard's reader).
    assert {f.name: f.read_bytes() for f in (run / "tb").iterdir()} == before


def test_run_directories_are_named_by_seed_and_claimed_once(tmp_path, monkeypatch):
    from pathlib import Path

    from sosrl.cli.train import default_run_name
    from sosrl.config import ConfigError
    from sosrl.experiment import load_config
    from sosrl.rundir import create_run_dir

    cfg = load_config("box_pushing", ["seed=7", f"train.out_dir={tmp_path}"])
    assert default_run_name(cfg).startswith("box_pushing-N5-s7-")
    assert create_run_dir(cfg, "a") == tmp_path / "a" and (tmp_path / "a" / "config.yaml").is_file()
    # Another training claims an empty directory between the check and the write: refused.
    mkdir = Path.mkdir

    def racing_mkdir(self, *args, **kwargs):
        mkdir(self, *args, **kwargs)
        (self / "config.yaml").write_text("theirs")

    monkeypatch.setattr(Path, "mkdir", racing_mkdir)
    with pytest.raises(ConfigError, match="is being used by another training"):
        create_run_dir(cfg, "b")
    assert (tmp_path / "b" / "config.yaml").read_text() == "theirs"
    assert [f.name for f in (tmp_path / "b").iterdir()] == ["config.yaml"]  # no temporary left
    # Where the file system has no hard links, an exclusive create claims it just the same.
    import os

    def no_links(src, dst):
        raise PermissionError("hard links not supported")

    monkeypatch.setattr(os, "link", no_links)
    with pytest.raises(ConfigError, match="is being used by another training"):
        create_run_dir(cfg, "c")
    monkeypatch.setattr(Path, "mkdir", mkdir)
    assert load_config(str(create_run_dir(cfg, "d") / "config.yaml")) == cfg


def test_render_self_assembly(tmp_path, capsys):
    assert main(["render", "self_assembly", "n_agents=4", "--out", str(tmp_path / "sa.png")]) == 0
    assert "random" in capsys.readouterr().out
    assert (
        main(["render", "self_assembly", "--policy", "heuristic", "--out", str(tmp_path / "x.png")])
        == 2
    )
    assert not (tmp_path / "x.png").exists()


def test_side_by_side_timing_takes_turns_and_warms_up_each_loop():
    from sosrl.bench.training import Loop, time_side_by_side

    calls: list[str] = []

    def loop(name, warmup):
        return Loop(name, 1, lambda: calls.append(name), warmup=warmup)

    loops = [loop("a", 3), loop("b", 5), loop("c", 0)]
    seconds = time_side_by_side(loops, min_time=0.0, device="cpu", rounds=3)
    assert set(seconds) == {"a", "b", "c"} and all(s > 0 for s in seconds.values())
    assert calls[:8] == ["a"] * 3 + ["b"] * 5  # every warm-up before any timing
    timed = calls[8:]
    firsts = [timed[i] for i in range(len(timed)) if i == 0 or timed[i] != timed[i - 1]]
    assert firsts == ["a", "b", "c", "b", "c", "a", "c", "a", "b"]  # the order rotates


def test_the_phase_clock_counts_each_span_to_the_phase_that_ends_it():
    from sosrl.bench.breakdown import PhaseClock

    ticks = iter([0.0, 1.0, 3.0, 10.0, 20.0, 24.0, 25.0])
    clock = PhaseClock("cpu", now=lambda: next(ticks))  # built at 0
    clock.start()  # 1: a step begins
    clock("store")  # 3
    clock("update")  # 10
    clock.start()  # 20: another loop ran from 10 to 20, which no phase is charged for
    clock("store")  # 24
    clock("target")  # 25
    assert clock.steps == 2
    assert clock.totals["store"] == 2.0 + 4.0 and clock.totals["update"] == 7.0
    assert clock.mean_ms()["target"] == 1e3 * 1.0 / 2
    clock.reset()
    assert clock.steps == 0 and not any(clock.totals.values())


@pytest.mark.slow
@needs_compiler
def test_compiled_floor_compiles_forward_and_backward_into_one_graph():
    from torch._dynamo.utils import counters

    from sosrl.bench.training import floor_loop

    loop = floor_loop(3, 2, compile=True)
    assert loop.name == "floor_compiled"
    counters.clear()
    for _ in range(3):
        loop.step()
    assert counters["stats"]["unique_graphs"] == 1  # compiled once, reused
    assert not counters["graph_break"], dict(counters["graph_break"])


def test_user_mistakes_that_reach_deep_code_are_one_line_errors(tmp_path, capsys):
    """A binary file as config, the pymunk back-end on CUDA, a broken bench JSON: each a
    one-line message naming the file or field, exit status 2, nothing written."""
    binary = tmp_path / "checkpoint.pt"
    binary.write_bytes(bytes(range(256)))
    out = tmp_path / "runs"
    cases = [
        (["train", str(binary), f"train.out_dir={out}"], "its bytes are not text"),
        (
            ["train", "self_assembly_quick", "env.backend=pymunk", "train.device=cuda"],
            "env.backend: the pymunk back-end runs on the CPU only",
        ),
        (["bench", "--tables", str(binary)], "checkpoint.pt: not a sosrl bench JSON file"),
    ]
    rows = tmp_path / "rows.json"
    rows.write_text('{"meta": {}, "results": [{"name": "sosrl"}]}')
    cases.append((["bench", "--tables", str(rows)], "rows.json: not a sosrl bench JSON file"))
    for argv, message in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, (argv, err)
    assert not out.exists()


@pytest.mark.parametrize(
    ("anywhere", "options_last"),
    [
        (
            ["train", "self_assembly_quick", "--threads", "1", "--no-progress", "train.runs=4"],
            ["train", "self_assembly_quick", "train.runs=4", "--threads", "1", "--no-progress"],
        ),
        (
            ["train", "--no-progress", "n_agents=3", "--threads", "2", "train.runs=4"],
            ["train", "n_agents=3", "train.runs=4", "--threads", "2", "--no-progress"],
        ),
        (
            ["study", "--status", "box_pushing_w_f", "--out", "x", "train.runs=2"],
            ["study", "box_pushing_w_f", "train.runs=2", "--out", "x", "--status"],
        ),
        (
            ["eval", "--noise", "0.2", "runs/a", "--sets", "3"],
            ["eval", "runs/a", "--noise", "0.2", "--sets", "3"],
        ),
    ],
)
def test_options_and_overrides_may_come_in_any_order(anywhere, options_last):
    from sosrl.cli import parse

    assert vars(parse(anywhere)) == vars(parse(options_last))
    args = parse(anywhere)
    assert args.command == anywhere[0]
    if args.command == "train":
        assert args.no_progress and "train.runs=4" in args.config


def test_an_unknown_option_anywhere_is_still_refused(capsys):
    from sosrl.cli import parse

    with pytest.raises(SystemExit) as stop:
        parse(["train", "n_agents=3", "--threds", "2"])
    assert stop.value.code == 2
    assert "unrecognized arguments: --threds" in capsys.readouterr().err


def test_a_config_file_whose_path_holds_an_equals_sign_is_the_source_not_an_override(tmp_path):
    from sosrl.cli.common import split_config_args

    cell = tmp_path / "cells" / "n_agents=3"  # a study cell's run directory
    cell.mkdir(parents=True)
    (cell / "config.yaml").write_text("n_agents: 3\n")
    path = str(cell / "config.yaml")
    assert split_config_args([path, "seed=2"]) == (path, ["seed=2"])
    relative = "cells/n_agents=3/config.yaml"  # a path, even before it is checked to exist
    assert split_config_args([relative]) == (relative, [])
    assert split_config_args(["n_agents=3", "seed=2"]) == ("box_pushing", ["n_agents=3", "seed=2"])
