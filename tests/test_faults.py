"""Faults during a training: a run killed at any moment (between steps, inside a checkpoint's
write, between its final outputs) is completed by ``sosrl train --resume`` with the
uninterrupted result and no temporary file left behind; a full disk during a checkpoint fails
with one line and leaves the previous checkpoint as it was; two identical trainings write the
same checkpoint bytes.

The killed trainings run in subprocesses; the faults inside writes come from a small driver
(:data:`DRIVER`) that wraps :func:`sosrl.files.atomic_write` and then runs the ``sosrl``
command line as ``python -m sosrl`` does."""

import json
import os
import random
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import EASY_LAYOUT

from sosrl.cli import main
from sosrl.modules import load_networks
from sosrl.trainers.checkpoint import read_checkpoint

TINY = [
    *EASY_LAYOUT,
    "train.runs=2",
    "train.episodes=6",
    "train.checkpoint_every=25",
    "train.eval_every=3",
    "train.log_every=10",
]
"""About 240 env steps: nine checkpoints and the final one, two evaluations and the last."""
OUTPUTS = ("episodes.npz", "networks.pt", "trajectory.png", "summary.json")

DRIVER = r'''
"""sosrl's command line with a fault in the FAULT_AT-th atomic write of a file named
FAULT_FILE: "before" (SIGKILL before the write starts), "partial" (SIGKILL after half of the
file's bytes are on disk), "fill" (after that write, fill the file system but for half of the
file's size). With "fill", the target's bytes are copied to FAULT_KEEP before each write of it."""
import io
import os
import shutil
import signal
import sys
from pathlib import Path

import sosrl.cli
import sosrl.files

target = os.environ["FAULT_FILE"]
at = int(os.environ["FAULT_AT"])
mode = os.environ["FAULT_MODE"]
real = sosrl.files.atomic_write
count = 0


def die():
    os.kill(os.getpid(), signal.SIGKILL)


def atomic_write(path, write):
    global count
    path = Path(path)
    if path.name != target:
        return real(path, write)
    count += 1
    if mode == "fill":
        if path.is_file():
            shutil.copyfile(path, os.environ["FAULT_KEEP"])
        done = real(path, write)
        if count == at:
            fs = os.statvfs(path)
            free = fs.f_bavail * fs.f_frsize - path.stat().st_size // 2
            with open(os.environ["FAULT_BALLAST"], "wb") as ballast:
                while free > 0:
                    ballast.write(bytes(min(free, 1 << 20)))
                    free -= 1 << 20
        return done
    if count != at:
        return real(path, write)
    if mode == "before":
        die()

    def half_then_die(file):
        buf = io.BytesIO()
        write(buf)
        data = buf.getvalue()
        file.write(data[: len(data) // 2])
        file.flush()
        os.fsync(file.fileno())
        die()

    return real(path, half_then_die)


for module in list(sys.modules.values()):  # sosrl.envs.drawing imports it by name
    if getattr(module, "atomic_write", None) is real:
        module.atomic_write = atomic_write

sys.exit(sosrl.cli.main(sys.argv[1:]))
'''


def child_env(**extra: str) -> dict[str, str]:
    return {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(sys.path),
        "SDL_VIDEODRIVER": "dummy",
        **extra,
    }


def train_argv(out_dir: Path, name: str, *extra: str) -> list[str]:
    return [
        "train",
        *TINY,
        *extra,
        f"train.out_dir={out_dir}",
        f"train.name={name}",
        "--no-progress",
        "--threads",
        "1",
    ]


def temp_files(folder: Path) -> list[Path]:
    """The temporary files of :func:`sosrl.files.atomic_write` anywhere under ``folder``."""
    return [p for p in folder.rglob("*") if p.name.endswith(".tmp")]


def assert_same_outputs(reference: Path, run: Path) -> None:
    """``run``'s episodes, networks and summary equal ``reference``'s; every output exists."""
    for name in OUTPUTS:
        assert (run / name).is_file(), f"{run / name} missing"
    a, b = np.load(reference / "episodes.npz"), np.load(run / "episodes.npz")
    assert a.files == b.files
    for key in a.files:
        assert np.array_equal(a[key], b[key]), key
    nets = [load_networks(d / "networks.pt") for d in (reference, run)]
    for p, q in zip(nets[0].parameters(), nets[1].parameters(), strict=True):
        assert torch.equal(p, q)
    summary = [json.loads((d / "summary.json").read_text()) for d in (reference, run)]
    assert summary[0] == summary[1]


def write_driver(folder: Path) -> Path:
    driver = folder / "fault_driver.py"
    driver.write_text(DRIVER)
    return driver


def run_with_fault(tmp_path: Path, argv: list[str], **fault: str) -> subprocess.CompletedProcess:
    """``sosrl ARGV`` in a subprocess with the driver's fault (see :data:`DRIVER`)."""
    return subprocess.run(
        [sys.executable, str(write_driver(tmp_path)), *argv],
        env=child_env(**{f"FAULT_{k.upper()}": v for k, v in fault.items()}),
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The tiny training, uninterrupted, in this process."""
    out = tmp_path_factory.mktemp("reference")
    assert main(train_argv(out, "whole")) == 0
    return out / "whole"


# -- kills at random moments ------------------------------------------------------------------
@pytest.mark.slow
def test_a_training_killed_at_random_moments_resumes_to_the_uninterrupted_result(tmp_path):
    # About 400 env steps and 16 checkpoints; the interpreter's imports take half of its time.
    extra = ("train.episodes=10",)
    start = time.monotonic()
    whole = subprocess.run(
        [sys.executable, "-m", "sosrl", *train_argv(tmp_path, "whole", *extra)],
        env=child_env(),
        capture_output=True,
        timeout=300,
    )
    wall = time.monotonic() - start
    assert whole.returncode == 0, whole.stderr
    draws = random.Random(20240611)
    phases = []
    for trial in range(12):
        name = f"killed{trial}"
        run = tmp_path / name
        at = draws.uniform(0.0, wall)
        proc = subprocess.Popen(
            [sys.executable, "-m", "sosrl", *train_argv(tmp_path, name, *extra)],
            env=child_env(),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            proc.wait(timeout=at)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGKILL)
        proc.wait()
        if not (run / "config.yaml").is_file():  # killed before it claimed its directory
            phases.append("unclaimed")
            assert main(train_argv(tmp_path, name, *extra)) == 0, f"trial {trial} at {at:.2f} s"
        else:
            if (run / "summary.json").is_file():
                phases.append("finished")
            elif (run / "checkpoint.pt").is_file():
                phases.append("checkpointed")
            else:
                phases.append("claimed")
            code = main(["train", "--resume", str(run), "--no-progress", "--threads", "1"])
            assert code == 0, f"trial {trial} killed at {at:.2f} s ({phases[-1]})"
        assert_same_outputs(tmp_path / "whole", run)
        assert not temp_files(run), f"trial {trial} at {at:.2f} s ({phases[-1]})"
    print(f"uninterrupted: {wall:.1f} s; the trials were killed when {phases}")
    assert "checkpointed" in phases, phases  # at least one kill landed amid the training


# -- kills inside writes ----------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("k", [1, 2, 3])
def test_a_kill_inside_the_kth_checkpoint_write_resumes_to_the_uninterrupted_result(
    tmp_path, reference, k
):
    done = run_with_fault(
        tmp_path, train_argv(tmp_path, "killed"), file="checkpoint.pt", at=str(k), mode="partial"
    )
    assert done.returncode == -signal.SIGKILL, done.stderr  # the fault fired
    run = tmp_path / "killed"
    assert (run / "config.yaml").is_file() and not (run / "summary.json").exists()
    assert [p.name.split(".")[1] for p in temp_files(run)] == ["checkpoint"]  # its half
    if k == 1:
        assert not (run / "checkpoint.pt").exists()
    else:
        assert read_checkpoint(run / "checkpoint.pt")["env_steps"] == 25 * (k - 1)
    assert main(["train", "--resume", str(run), "--no-progress"]) == 0
    assert_same_outputs(reference, run)
    assert not temp_files(run), temp_files(run)


@pytest.mark.slow
@pytest.mark.parametrize("output", ["trajectory.png", "summary.json"])
def test_a_kill_between_the_final_outputs_is_completed_by_resume(tmp_path, reference, output):
    done = run_with_fault(
        tmp_path, train_argv(tmp_path, "killed"), file=output, at="1", mode="before"
    )
    assert done.returncode == -signal.SIGKILL, done.stderr
    run = tmp_path / "killed"
    written = OUTPUTS[: OUTPUTS.index(output)]
    assert [n for n in OUTPUTS if (run / n).exists()] == list(written)
    assert main(["train", "--resume", str(run), "--no-progress"]) == 0
    assert_same_outputs(reference, run)
    assert not temp_files(run), temp_files(run)


# -- a full disk ------------------------------------------------------------------------------
BIG = ["train.hidden=[512,512]"]
"""Networks whose checkpoint is about 20 MB: more than a small file system holds."""


def small_disk(tmp_path: Path) -> Path:
    """The folder a test mounts a small tmpfs on, in a mount namespace of its own (``unshare
    -rm``); the test is skipped where the machine allows none."""
    if shutil.which("unshare") is None:
        pytest.skip("needs unshare(1) for a small file system of its own")
    disk = tmp_path / "disk"
    disk.mkdir()
    trial = subprocess.run(
        ["unshare", "-rm", "sh", "-c", f"mount -t tmpfs -o size=4m none {disk}"],
        capture_output=True,
    )
    if trial.returncode != 0:
        pytest.skip(f"no mount namespaces here: {trial.stderr.decode().strip()}")
    return disk


def assert_one_line_write_error(code: int, stderr: str, path: Path) -> None:
    """Status 1 and, last, the one line of :class:`~sosrl.errors.WriteError` for ``path``."""
    assert "Traceback" not in stderr, stderr
    assert code == 1, stderr
    last = stderr.strip().splitlines()[-1]
    assert last == f"sosrl train: error: {path}: cannot write it: No space left on device", stderr


@pytest.mark.slow  # a mount namespace and a training in a subprocess
def test_a_full_disk_during_a_checkpoint_fails_in_one_line_and_keeps_the_last_one(tmp_path):
    disk = small_disk(tmp_path)
    seen = tmp_path / "seen"  # outside the tmpfs: what the namespace leaves behind
    seen.mkdir()
    driver = write_driver(tmp_path)
    argv = shlex.join(train_argv(disk / "runs", "full"))
    script = (
        f"mount -t tmpfs -o size=4m none {disk} && "
        f"{sys.executable} {driver} {argv} 2> {seen}/stderr; "
        f"echo $? > {seen}/rc; rm -f {disk}/ballast; cp -a {disk}/runs/full {seen}/full"
    )
    env = child_env(
        FAULT_FILE="checkpoint.pt",
        FAULT_AT="1",
        FAULT_MODE="fill",
        FAULT_KEEP=str(seen / "before.pt"),
        FAULT_BALLAST=str(disk / "ballast"),
    )
    subprocess.run(["unshare", "-rm", "sh", "-c", script], env=env, timeout=300, check=True)
    run = seen / "full"
    code = int((seen / "rc").read_text())
    stderr = (seen / "stderr").read_text()
    assert code != 0, stderr
    assert not (run / "summary.json").exists()
    # The previous checkpoint as it was before the failing write: whole and readable.
    assert (run / "checkpoint.pt").read_bytes() == (seen / "before.pt").read_bytes()
    assert read_checkpoint(run / "checkpoint.pt")["env_steps"] == 25
    assert not temp_files(run), temp_files(run)
    # The contract: status 1 and one line naming the file or the full disk, no traceback.
    lines = stderr.strip().splitlines()
    assert "Traceback" not in stderr, stderr
    assert code == 1, stderr
    assert lines[-1].startswith("sosrl train: error:"), stderr
    assert "checkpoint.pt" in lines[-1] or "No space left on device" in lines[-1], stderr


def in_namespace(script: str, seen: Path) -> tuple[int, str]:
    """Run ``script`` in a mount namespace of its own; the exit status and stderr it left in
    ``seen`` (``rc``, ``stderr``)."""
    subprocess.run(["unshare", "-rm", "sh", "-c", script], env=child_env(), timeout=300, check=True)
    return int((seen / "rc").read_text()), (seen / "stderr").read_text()


def train_on_small_disk(tmp_path: Path, size: str, name: str, *extra: str) -> tuple[int, str, str]:
    """A new training ``name`` into ``runs/`` on a tmpfs of ``size``: its exit status, its
    stderr, and what it left in ``runs/``."""
    disk, seen = small_disk(tmp_path), tmp_path / "seen"
    seen.mkdir()
    argv = shlex.join(train_argv(disk / "runs", name, *extra))
    script = (
        f"mount -t tmpfs -o size={size} none {disk} && "
        f"{sys.executable} -m sosrl {argv} 2> {seen}/stderr; "
        f"echo $? > {seen}/rc; ls -A {disk}/runs > {seen}/left"
    )
    return *in_namespace(script, seen), (seen / "left").read_text()


def resume_on_small_disk(tmp_path: Path, run: Path, room: int) -> tuple[int, str, Path]:
    """``sosrl train --resume`` of a copy of ``run`` on a tmpfs of its size and ``room``
    bytes more: its exit status, its stderr, and a copy of the run directory it left."""
    disk, seen = small_disk(tmp_path), tmp_path / "seen"
    seen.mkdir()
    used = sum(p.stat().st_size for p in run.rglob("*") if p.is_file())
    script = (
        f"mount -t tmpfs -o size={(used + room) // 1024}k none {disk} && "
        f"cp -a {run} {disk}/run && "
        f"{sys.executable} -m sosrl train --resume {disk}/run --no-progress 2> {seen}/stderr; "
        f"echo $? > {seen}/rc; cp -a {disk}/run {seen}/run"
    )
    return *in_namespace(script, seen), seen / "run"


@pytest.mark.slow  # a mount namespace and a training in a subprocess
def test_a_new_training_whose_first_checkpoint_does_not_fit_fails_in_one_line(tmp_path):
    code, stderr, left = train_on_small_disk(tmp_path, "4m", "big", *BIG)
    disk = tmp_path / "disk"
    assert_one_line_write_error(code, stderr, disk / "runs" / "big" / "checkpoint.pt")
    # Nothing to resume, so nothing is left (no temporary file either): the same command
    # runs again once there is room.
    assert left == "", stderr
    assert f"stopped before its first checkpoint: {disk / 'runs' / 'big'} removed" in stderr


@pytest.mark.slow  # a mount namespace and a training in a subprocess
def test_a_resume_whose_next_checkpoint_does_not_fit_fails_in_one_line_and_keeps_it(tmp_path):
    stopped = run_with_fault(
        tmp_path, train_argv(tmp_path, "stopped", *BIG), file="checkpoint.pt", at="2", mode="before"
    )
    assert stopped.returncode == -signal.SIGKILL, stopped.stderr  # killed after the first one
    before = (tmp_path / "stopped" / "checkpoint.pt").read_bytes()
    # Room for the run directory and its checkpoint, not for the next checkpoint beside it.
    code, stderr, run = resume_on_small_disk(tmp_path, tmp_path / "stopped", len(before) // 3)
    assert_one_line_write_error(code, stderr, tmp_path / "disk" / "run" / "checkpoint.pt")
    assert (run / "checkpoint.pt").read_bytes() == before  # the previous one, whole
    assert read_checkpoint(run / "checkpoint.pt")["env_steps"] == 25
    assert not temp_files(run), temp_files(run)
    assert not (run / "summary.json").exists()


# -- the same training, the same checkpoint ---------------------------------------------------
def test_two_identical_trainings_write_byte_identical_checkpoints(tmp_path, reference):
    assert main(train_argv(tmp_path, "again")) == 0
    again = (tmp_path / "again" / "checkpoint.pt").read_bytes()
    assert again == (reference / "checkpoint.pt").read_bytes()


CHATTY = ["train.log_every=1", "train.checkpoint_every=0", "train.eval_every=0"]
"""A TensorBoard scalar every env step and no checkpoint before the end: the log is the first
file that a small disk refuses."""


@pytest.mark.slow  # a mount namespace and a training in a subprocess
def test_a_full_disk_that_the_tensorboard_log_meets_first_fails_in_one_line(tmp_path):
    code, stderr, left = train_on_small_disk(
        tmp_path, "96k", "chatty", *CHATTY, "train.episodes=400"
    )
    # TensorBoard's writer thread met it first: no thread's traceback, one line naming the log
    assert_one_line_write_error(code, stderr, tmp_path / "disk" / "runs" / "chatty" / "tb")
    assert "Exception in thread" not in stderr, stderr
    assert left == "", stderr  # nothing to resume: nothing left


@pytest.mark.slow  # a mount namespace and a training in a subprocess
def test_a_resume_whose_tensorboard_log_meets_a_full_disk_keeps_its_checkpoint(tmp_path):
    stopped = run_with_fault(
        tmp_path, train_argv(tmp_path, "stopped"), file="checkpoint.pt", at="2", mode="before"
    )
    assert stopped.returncode == -signal.SIGKILL, stopped.stderr  # killed after the first one
    before = (tmp_path / "stopped" / "checkpoint.pt").read_bytes()
    config = tmp_path / "stopped" / "config.yaml"  # logging and saving keys may change
    text = config.read_text()
    chatty = text.replace("log_every: 10", "log_every: 1").replace(
        "checkpoint_every: 25", "checkpoint_every: 0"
    )
    assert chatty != text
    config.write_text(chatty)
    code, stderr, run = resume_on_small_disk(tmp_path, tmp_path / "stopped", 16 * 1024)
    assert_one_line_write_error(code, stderr, tmp_path / "disk" / "run" / "tb")
    assert "Exception in thread" not in stderr, stderr
    assert (run / "checkpoint.pt").read_bytes() == before  # the last one, whole
