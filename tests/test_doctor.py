"""A run directory's life: a failed start leaves nothing, a start without a checkpoint trains
again, one training per directory, and ``sosrl doctor`` finds what is broken and its repair."""

import shlex
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml
from helpers import EASY_LAYOUT, EASY_STUDY_LAYOUT

import sosrl.doctor
import sosrl.rundir.training
from sosrl.cli import main
from sosrl.errors import ArtifactError, CheckpointConfigError, CheckpointVersionError
from sosrl.rundir.layout import training_lock

TINY = [*EASY_LAYOUT, "train.runs=2", "train.episodes=6", "train.checkpoint_every=50"]
OUTPUTS = ("episodes.npz", "networks.pt", "trajectory.png", "summary.json")


def train(out: Path, name: str) -> Path:
    argv = ["train", *TINY, f"train.out_dir={out}", f"train.name={name}", "--no-progress"]
    assert main(argv) == 0
    return out / name


@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    return train(tmp_path_factory.mktemp("runs"), "done")


@pytest.fixture
def run(finished, tmp_path) -> Path:
    """A copy of the finished run of this test's own."""
    return Path(shutil.copytree(finished, tmp_path / "run"))


def files(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def repair(lines: list[str]) -> None:
    """Carry out the doctor's repair commands (``rm -f`` and ``sosrl ...``)."""
    for line in lines:
        argv = shlex.split(line)
        if argv[0] == "rm":
            for name in argv[2:]:
                Path(name).unlink(missing_ok=True)
        else:
            assert argv[0] == "sosrl", line
            assert main([*argv[1:], "--no-progress"]) == 0, line


def doctor(folder: Path, capsys) -> tuple[int, list[str]]:
    capsys.readouterr()
    status = main(["doctor", str(folder)])
    out = capsys.readouterr().out.splitlines()
    steps = out[out.index("to repair:") + 1 :] if "to repair:" in out else []
    return status, out, [s.strip() for s in steps]


def test_a_start_that_fails_leaves_nothing_and_the_same_command_runs_again(
    tmp_path, monkeypatch, capsys
):
    def broken(*args, **kwargs):
        raise RuntimeError("out of luck at the first step")

    monkeypatch.setattr(sosrl.rundir.training, "train_pack_of", broken)
    argv = ["train", *TINY, f"train.out_dir={tmp_path}", "train.name=x", "--no-progress"]
    with pytest.raises(RuntimeError, match="out of luck"):
        main(argv)
    assert not (tmp_path / "x").exists()
    assert "removed" in capsys.readouterr().err
    monkeypatch.undo()
    assert main(argv) == 0
    assert all((tmp_path / "x" / name).is_file() for name in OUTPUTS)


def test_a_claim_killed_before_its_config_appeared_does_not_block_the_same_command(tmp_path):
    gone = _dead_pid()
    (tmp_path / "x").mkdir()
    (tmp_path / "x" / f".config.yaml.{gone}-0bad.tmp").write_text("seed: 0\n")
    argv = ["train", *TINY, f"train.out_dir={tmp_path}", "train.name=x", "--no-progress"]
    assert main(argv) == 0
    assert not list((tmp_path / "x").glob(".*.tmp"))


def _dead_pid() -> int:
    """The pid of a process that has ended."""
    proc = subprocess.Popen(["true"])
    proc.wait()
    return proc.pid


def test_a_run_without_a_checkpoint_yet_is_trained_again_from_the_beginning(run, finished):
    for name in (*OUTPUTS, "checkpoint.pt"):
        (run / name).unlink()
    shutil.rmtree(run / "tb")
    (run / "tb").mkdir()
    (run / "tb" / "events.out.tfevents.1.killed").write_bytes(b"logged before the kill")
    (run / ".checkpoint.pt.123-abcd.tmp").write_bytes(b"a write cut short")
    assert main(["train", "--resume", str(run), "--no-progress"]) == 0
    for name in ("episodes.npz", "networks.pt", "summary.json", "checkpoint.pt"):
        assert (run / name).read_bytes() == (finished / name).read_bytes(), name
    assert not (run / "tb" / "events.out.tfevents.1.killed").exists()
    assert not list(run.glob(".*.tmp"))


def test_a_run_directory_trains_in_one_process_at_a_time(run, capsys):
    (run / "summary.json").unlink()
    before = files(run)
    with training_lock(run):
        assert main(["train", "--resume", str(run), "--no-progress"]) == 2
    assert "is being trained by another process" in capsys.readouterr().err
    assert files(run) == before


def test_doctor_passes_a_finished_run(finished, capsys):
    status, out, steps = doctor(finished, capsys)
    assert status == 0 and out[-1] == "nothing to repair" and not steps


def test_doctor_names_what_is_broken_and_its_repair_restores_the_run(run, finished, capsys):
    (run / "networks.pt").write_bytes(b"junk")
    (run / "trajectory.png").unlink()
    (run / ".summary.json.77-beef.tmp").write_bytes(b"{")
    status, out, steps = doctor(run, capsys)
    assert status == 1
    text = "\n".join(out)
    assert "broken   networks.pt: not a sosrl networks file" in text
    assert "missing  trajectory.png" in text
    assert "leftover .summary.json.77-beef.tmp" in text
    assert steps[-1] == f"sosrl train --resume {run}"
    repair(steps)
    assert doctor(run, capsys)[0] == 0
    for name in ("episodes.npz", "networks.pt", "summary.json"):
        assert (run / name).read_bytes() == (finished / name).read_bytes(), name


def test_doctor_says_to_restore_an_edited_config_and_keeps_the_checkpoint(run, capsys):
    text = (run / "config.yaml").read_text()
    (run / "config.yaml").write_text(text.replace("lr: 0.001", "lr: 0.01"))
    (run / "summary.json").unlink()
    status, out, steps = doctor(run, capsys)
    assert status == 1
    assert any("checkpoint.pt: was trained under another config" in line for line in out)
    assert any("train.lr 0.001 -> 0.01" in line for line in out)
    assert steps == [f"restore the config.yaml of {run}: the config it was trained under"]
    assert main(["train", "--resume", str(run), "--no-progress"]) == 2  # refused the same way


def test_doctor_refuses_a_folder_that_is_no_run(tmp_path, capsys):
    assert main(["doctor", str(tmp_path)]) == 2
    assert "not a run, pack or study directory" in capsys.readouterr().err
    assert main(["doctor", str(tmp_path / "missing")]) == 2


def test_doctor_finds_a_studys_broken_cells_and_the_rerun_repairs_them(tmp_path, capsys):
    study = {
        "name": "small",
        "grid": {"env.w_f": [0.0, 1.0]},
        "overrides": {**EASY_STUDY_LAYOUT, "n_agents": 2, "train.runs": 2, "train.episodes": 6},
        "eval": {"noise": [0.1], "sets": 2, "episodes": 2},
    }
    path = tmp_path / "small.yaml"
    path.write_text(yaml.safe_dump(study))
    out = tmp_path / "studies"
    assert main(["study", str(path), "--out", str(out), "--no-progress"]) == 0
    study_dir = out / "small-quick"
    assert doctor(study_dir, capsys)[0] == 0
    cells = sorted((study_dir / "cells").iterdir())
    good = {c.name: files(c / "eval") for c in cells}
    (cells[0] / "eval" / "results.json").write_text("[{")
    (cells[1] / "episodes.npz").write_bytes(b"PK\x03\x04 truncated")
    status, lines, steps = doctor(study_dir, capsys)
    assert status == 1
    text = "\n".join(lines)
    assert f"broken   cells/{cells[0].name}/eval/results.json" in text
    assert f"broken   cells/{cells[1].name}/episodes.npz" in text
    assert steps[-1] == f"sosrl study STUDY.yaml --scale quick --out {out}"  # not a preset
    repair([*steps[:-1], steps[-1].replace("STUDY.yaml", str(path))])
    assert doctor(study_dir, capsys)[0] == 0
    assert {c.name: files(c / "eval") for c in cells} == good


def test_doctor_repairs_a_pack_of_runs_trained_as_one(tmp_path, capsys):
    argv = ["train", *TINY, "env.w_f=[0,1]", f"train.out_dir={tmp_path}", "train.name=p"]
    assert main([*argv, "--no-progress"]) == 0
    pack = tmp_path / "p"
    good = {name: files(pack / name) for name in ("env.w_f=0", "env.w_f=1")}
    (pack / "env.w_f=1" / "summary.json").write_text("{")
    (pack / "env.w_f=0" / "trajectory.png").unlink()
    status, lines, steps = doctor(pack, capsys)
    assert status == 1 and lines[0] == f"pack directory {pack}"
    assert "  broken   env.w_f=1/summary.json: not a sosrl summary (JSONDecodeError)" in lines
    assert "  missing  env.w_f=0/trajectory.png" in lines
    assert steps == [f"rm -f {pack / 'env.w_f=1' / 'summary.json'}", f"sosrl train --resume {pack}"]
    repair(steps)
    assert doctor(pack, capsys)[0] == 0
    for name, before in good.items():
        after = files(pack / name)
        assert {k: v for k, v in after.items() if not k.startswith("tb")} == {
            k: v for k, v in before.items() if not k.startswith("tb")
        }


def test_a_finished_run_without_its_checkpoint_is_not_trained_again(run, capsys):
    (run / "checkpoint.pt").unlink()
    assert doctor(run, capsys)[0] == 0  # finished: only a resume needs the checkpoint
    (run / "trajectory.png").unlink()
    before = files(run)
    status, _, steps = doctor(run, capsys)
    assert status == 1 and steps[0].startswith("none: its outputs come from the final checkpoint")
    assert main(["train", "--resume", str(run), "--no-progress"]) == 2
    assert "has outputs (episodes.npz, ...) but no checkpoint.pt" in capsys.readouterr().err
    assert files(run) == before


def test_doctor_keeps_a_checkpoint_of_another_version_and_names_a_busy_directory(run, capsys):
    import torch

    state = torch.load(run / "checkpoint.pt", weights_only=True)
    torch.save({**state, "format": "sosrl.checkpoint/4"}, run / "checkpoint.pt")
    assert doctor(run, capsys)[0] == 0  # finished: the old checkpoint is not needed
    (run / "summary.json").unlink()
    status, _, steps = doctor(run, capsys)
    assert status == 1
    assert steps == [f"finish it with the sosrl version that wrote {run / 'checkpoint.pt'}"]
    with training_lock(run):
        status, lines, steps = doctor(run, capsys)
    assert status == 1 and "busy" in lines[1] and not steps


@pytest.mark.parametrize(
    "error, finished_repairs, unfinished_repair",
    [
        # trained under another config: kept, finished or not, until config.yaml is restored
        (CheckpointConfigError, ["restore the config.yaml of {run}"], "restore the config.yaml"),
        # another version's: not needed by a finished run; that version finishes an unfinished one
        (CheckpointVersionError, [], "finish it with the sosrl version that wrote"),
        # any other refusal is a broken checkpoint, whatever its message says: the messages
        # of the two above, given to a plain ArtifactError, change nothing
        (ArtifactError, [], "none: its outputs come from"),
    ],
)
def test_the_doctors_repair_of_a_checkpoint_follows_the_type_of_its_error(
    run, monkeypatch, error, finished_repairs, unfinished_repair
):
    def refused(path, configs):
        message = "was trained under another config; checkpoint format sosrl.checkpoint/4"
        raise error(path, message if error is ArtifactError else "why, in no particular words")

    monkeypatch.setattr(sosrl.doctor, "check_belongs", refused)
    report = sosrl.doctor.examine(run)
    prefixes = [p.format(run=run) for p in finished_repairs]
    assert len(report.repairs) == len(prefixes), report.repairs
    assert all(r.startswith(p) for r, p in zip(report.repairs, prefixes, strict=True))
    assert report.healthy == (error is CheckpointVersionError)
    (run / "summary.json").unlink()
    (repair_step,) = sosrl.doctor.examine(run).repairs
    assert repair_step.startswith(unfinished_repair), repair_step


def test_logging_and_saving_keys_may_change_before_a_resume(run, finished):
    text = (run / "config.yaml").read_text()
    edited = text.replace("log_every: 100", "log_every: 7").replace(
        "checkpoint_every: 50", "checkpoint_every: 0"
    )
    assert edited != text
    (run / "config.yaml").write_text(edited)
    (run / "summary.json").unlink()
    assert main(["train", "--resume", str(run), "--no-progress"]) == 0
    assert (run / "networks.pt").read_bytes() == (finished / "networks.pt").read_bytes()
