"""Studies on a Dask cluster, and the leases that keep a cell to one training: a local cluster
gives what no cluster gives, a killed worker's cell resumes, two drivers train each cell once,
stale leases are taken over and fresh ones respected, the probe refuses a folder the workers
cannot see. Every address is 127.0.0.1; every cluster is closed by its test."""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from helpers import EASY_STUDY_LAYOUT

from sosrl.cli import main
from sosrl.files import write_text
from sosrl.studies.lease import (
    LEASE,
    Holder,
    Lease,
    LeaseClock,
    fresh_holder,
    is_stale,
    read_holder,
)

pytest.importorskip("distributed")  # in the dev extra: CI always runs these

STUDY = {
    "name": "cl",
    "base": "box_pushing",
    "grid": {"n_agents": [2, 3]},
    "overrides": {
        **EASY_STUDY_LAYOUT,
        "train.eps_steps": 1000,
        "train.runs": 2,
        "train.episodes": 16,
        "train.log_every": 4,
    },
    "eval": {"noise": [0.1], "team_sizes": [2], "sets": 2, "episodes": 2},
}
CELLS = ("n_agents=2", "n_agents=3")


def write_study(folder: Path, **overrides) -> str:
    study = {**STUDY, "overrides": {**STUDY["overrides"], **overrides}}
    path = folder / "study.yaml"
    path.write_text(yaml.safe_dump(study))
    return str(path)


def assert_same_cells(a: Path, b: Path) -> None:
    """Every cell's networks, episodes, summary and evaluation equal in two study dirs."""
    for cell in CELLS:
        x, y = a / "cells" / cell, b / "cells" / cell
        for name in ("summary.json", "eval/results.json"):
            assert json.loads((x / name).read_text()) == json.loads((y / name).read_text()), name
        ex, ey = np.load(x / "episodes.npz"), np.load(y / "episodes.npz")
        assert ex.files == ey.files and all(np.array_equal(ex[k], ey[k]) for k in ex.files)
        nx, ny = (torch.load(d / "networks.pt", weights_only=True) for d in (x, y))
        for key in ("weights", "biases"):
            assert all(torch.equal(p, q) for p, q in zip(nx[key], ny[key], strict=True)), key


def tensorboard_steps(run_dir: Path) -> list[int]:
    from tensorboard.backend.event_processing.plugin_event_multiplexer import EventMultiplexer

    events = EventMultiplexer()
    events.AddRunsFromDirectory(str(run_dir / "tb"))
    events.Reload()
    return [e.step for e in events.Tensors(".", "train/epsilon")]


@pytest.fixture(scope="module")
def alone(tmp_path_factory):
    """The study trained without a cluster, in this process: what every other way must give."""
    tmp = tmp_path_factory.mktemp("alone")
    assert main(["study", write_study(tmp), "--out", str(tmp), "--no-progress"]) == 0
    return tmp / "cl-quick"


def run_cli(*args: str, **kwargs) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path), "SDL_VIDEODRIVER": "dummy"}
    return subprocess.Popen(
        [sys.executable, "-m", "sosrl", *args],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        **kwargs,
    )


@pytest.mark.slow  # a Dask cluster or a second driver process
def test_local_clusters_without_a_dashboard_serve_http_on_loopback_at_free_ports():
    from sosrl.studies.cluster import connect

    def http_addresses(client):
        server = client.cluster.scheduler.http_server
        return [sock.getsockname() for sock in server._sockets.values()]

    # Two at once (a study beside a test's cluster): neither takes Dask's default port 8787.
    with connect("local:1") as first, connect("local:1") as second:
        a, b = http_addresses(first), http_addresses(second)
    assert a and b and {host for host, _ in a + b} == {"127.0.0.1"}
    assert 8787 not in {port for _, port in a + b} and set(a) != set(b)


# -- leases ---------------------------------------------------------------------------------
class FakeClock(LeaseClock):
    """A lease's clocks moved by hand, so that no lease test sleeps. A waiter's sleep moves
    them on at once; a heartbeat's wait ends when they pass its time, and every move returns
    once the heartbeats it made due have beaten; a heartbeat stamps the file with this time."""

    def __init__(self, now: float = 1.7e9):
        self.now = now
        self.during_sleep: list = []
        """What others do while a waiter sleeps (a holder elsewhere beating, say)."""
        self.waits = 0
        """Heartbeat waits begun."""
        self._changed = threading.Condition()
        self._until: dict[threading.Thread, float] = {}  # heartbeats waiting, till when
        self._beating: set[threading.Thread] = set()  # heartbeats woken, not waiting again

    def time(self) -> float:
        return self.now

    def monotonic(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.advance(seconds)
        for act in self.during_sleep:
            act()

    def advance(self, seconds: float) -> None:
        with self._changed:
            self.now += seconds
            self._changed.notify_all()
            self._until_true(
                lambda: (
                    all(until > self.now for until in self._until.values())
                    and not any(thread.is_alive() for thread in self._beating)
                )
            )

    def wait(self, stop: threading.Event, seconds: float) -> bool:
        me = threading.current_thread()
        with self._changed:
            self._beating.discard(me)
            self._until[me] = self.now + seconds
            self.waits += 1
            self._changed.notify_all()
            self._until_true(lambda: stop.is_set() or self.now >= self._until[me])
            del self._until[me]
            if not stop.is_set():
                self._beating.add(me)
            self._changed.notify_all()
            return stop.is_set()

    def stamp(self, path: Path) -> None:
        ns = round(self.now * 1e9)
        os.utime(path, ns=(ns, ns))

    def heartbeats_waiting(self, waits: int) -> None:
        """Return once ``waits`` heartbeat waits have begun (a new lease's first, say)."""
        with self._changed:
            self._until_true(lambda: self.waits >= waits)

    def _until_true(self, done) -> None:
        # Threads that end do not notify: look again every few ms, for at most 10 s.
        deadline = time.monotonic() + 10
        while not done():
            assert time.monotonic() < deadline, "a heartbeat did not answer the clock"
            self._changed.wait(0.005)


def plant(folder: Path, **fields) -> Holder:
    """A lease file of someone else's in ``folder`` (another host unless told)."""
    values = {
        "host": "elsewhere",
        "pid": 1,
        "proc_start": "",
        "token": "theirs",
        "start": time.time(),
        "stale_after": 0.1,
        **fields,
    }
    holder = Holder(**values)
    write_text(folder / LEASE, holder.text())
    return holder


def ended_pid() -> int:
    """The pid of a process of this host that has ended."""
    code = "import os; print(os.getpid())"
    return int(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True).stdout)


def test_a_fresh_lease_is_respected_and_released_leases_are_free(tmp_path):
    clock = FakeClock()
    with Lease(tmp_path, stale_after=30, clock=clock) as first:
        clock.heartbeats_waiting(1)
        assert read_holder(tmp_path).token == first.token
        second = Lease(tmp_path, stale_after=30, poll=2.5, clock=clock)
        assert not second.try_acquire()
        began = clock.now
        assert not second.acquire(timeout=120)  # four timeouts: the holder beat all along
        assert clock.now - began == 120 and clock.waits == 1 + 120 / 7.5
        assert read_holder(tmp_path).token == first.token and not first.lost
    assert not (tmp_path / LEASE).exists()
    assert second.try_acquire()
    second.release()
    # A silent lease of another host's is respected for the longer of the two timeouts, the
    # holder's (3 s) or the waiter's (3 s): taken at the first try after it.
    for theirs, mine in ((3.0, 0.5), (0.5, 3.0)):
        plant(tmp_path, stale_after=theirs)
        waiter = Lease(tmp_path, stale_after=mine, poll=0.25, clock=clock)
        began = clock.now
        assert waiter.acquire(timeout=10)
        assert clock.now - began == 3.25
        waiter.release()


def test_a_beating_lease_is_fresh_however_old_its_clock_says_it_is(tmp_path):
    clock = FakeClock()
    path = tmp_path / LEASE
    hour_behind = round((clock.now - 3600) * 1e9)
    plant(tmp_path, start=clock.now - 3600)  # a holder whose clock is an hour behind

    def beat():  # the holder's heartbeat, stamped by its own clock, an hour behind
        nonlocal hour_behind
        hour_behind += 50_000_000
        os.utime(path, ns=(hour_behind, hour_behind))

    clock.during_sleep.append(beat)
    assert not Lease(tmp_path, stale_after=0.3, poll=0.125, clock=clock).acquire(timeout=6)
    assert read_holder(tmp_path).token == "theirs"
    # The same file, silent, is taken over after the timeout.
    clock.during_sleep.clear()
    lease = Lease(tmp_path, stale_after=0.3, poll=0.125, clock=clock)
    assert lease.acquire(timeout=6)
    lease.release()


def test_a_stale_lease_is_taken_over(tmp_path):
    clock = FakeClock()
    # This host, a process that has ended: stale at once.
    plant(tmp_path, host=socket.gethostname(), pid=ended_pid(), stale_after=3600)
    lease = Lease(tmp_path, stale_after=3600, clock=clock)
    assert lease.try_acquire()
    assert read_holder(tmp_path).token == lease.token
    lease.release()
    # Another host whose lease has not changed for the timeout, by the waiter's clock: taken
    # at the first try after 0.5 s, however far ahead the holder's clock was.
    plant(tmp_path, start=clock.now + 3600)
    lease = Lease(tmp_path, stale_after=0.5, poll=0.25, clock=clock)
    began = clock.now
    assert lease.acquire(timeout=5)
    assert clock.now - began == 0.75
    assert read_holder(tmp_path).token == lease.token
    lease.release()
    # A lease file cut short by a crash goes stale like a silent one.
    (tmp_path / LEASE).write_text("host: vm\npid: 1")
    lease = Lease(tmp_path, stale_after=0.5, poll=0.25, clock=clock)
    began = clock.now
    assert lease.acquire(timeout=5)
    assert clock.now - began == 0.75 and read_holder(tmp_path).token == lease.token
    lease.release()


def test_a_lease_taken_over_says_whose_it_was_and_how_long_it_was_held(tmp_path):
    clock = FakeClock()
    lease = Lease(tmp_path, stale_after=3600, clock=clock)
    assert lease.try_acquire() and lease.abandoned is None  # a free lease: nobody's before
    lease.release()
    # A killed holder of this host that took the lease at 1,000 s and beat last at 1,060 s.
    dead = plant(tmp_path, host=socket.gethostname(), pid=ended_pid(), start=1000.0)
    os.utime(tmp_path / LEASE, (1060.0, 1060.0))
    lease = Lease(tmp_path, stale_after=3600, clock=clock)
    assert lease.try_acquire()
    held_by, seconds = lease.abandoned
    assert held_by == dead and seconds == pytest.approx(60.0)
    lease.release()
    (tmp_path / LEASE).write_text("host: vm\npid: 1")  # cut short: nobody to name
    lease = Lease(tmp_path, stale_after=0.5, poll=0.25, clock=clock)
    assert lease.acquire(timeout=5) and lease.abandoned is None
    lease.release()


def tries_at_once(waiters: list[Lease]) -> list[bool | None]:
    """Each waiter's ``try_acquire()``, all started together: threads released by a barrier."""
    start = threading.Barrier(len(waiters), timeout=30)
    taken: list[bool | None] = [None] * len(waiters)

    def attempt(i: int) -> None:
        start.wait()
        taken[i] = waiters[i].try_acquire()

    threads = [threading.Thread(target=attempt, args=(i,)) for i in range(len(waiters))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return taken


def test_of_several_waiters_on_one_stale_lease_exactly_one_takes_it_over(tmp_path):
    # Eight waiters at once on the lease of a process that has ended, in rounds: each round,
    # one takes it over and holds it, and the other seven find it fresh. (A waiter that judged
    # a holder read apart from the file it then replaced made two holders in about one round
    # in 30 here: 40 rounds show such a race most times.)
    dead = ended_pid()
    for round_ in range(40):
        folder = tmp_path / str(round_)
        folder.mkdir()
        plant(folder, host=socket.gethostname(), pid=dead)
        waiters = [Lease(folder, stale_after=60) for _ in range(8)]
        taken = tries_at_once(waiters)
        try:
            assert taken.count(True) == 1 and taken.count(False) == 7, (round_, taken)
            winner = waiters[taken.index(True)]
            assert read_holder(folder).token == winner.token and not winner.lost
            assert not (folder / f"{LEASE}.takeover").exists()
        finally:
            for w in waiters:
                w.release()


def test_a_held_lease_beats_and_gives_way_when_taken_over(tmp_path):
    clock = FakeClock()
    lease = Lease(tmp_path, stale_after=1.0, clock=clock)
    assert lease.try_acquire()
    clock.heartbeats_waiting(1)
    first = (tmp_path / LEASE).stat().st_mtime_ns
    clock.advance(0.125)
    assert (tmp_path / LEASE).stat().st_mtime_ns == first  # no beat before a quarter timeout
    clock.advance(0.125)
    assert (tmp_path / LEASE).stat().st_mtime_ns == round(clock.now * 1e9)  # it beat
    plant(tmp_path)  # taken over by another (as if this one had been judged stale)
    theirs = (tmp_path / LEASE).stat().st_mtime_ns
    assert not lease.lost
    clock.advance(0.25)  # the next beat finds the lease another's
    assert lease.lost and clock.waits == 2
    assert (tmp_path / LEASE).stat().st_mtime_ns == theirs  # and leaves it untouched
    lease.release()  # leaves the new holder's lease alone
    assert read_holder(tmp_path).token == "theirs"


def test_a_glance_at_a_lease_judges_it_as_a_waiter_does(tmp_path):
    # What `--status` shows as running: a lease fresh by the one judgement, its silence being
    # the heartbeat's age by this host's clock.
    clock = FakeClock()
    path = tmp_path / LEASE
    assert fresh_holder(tmp_path, 1.0, clock) is None  # no lease
    plant(tmp_path, stale_after=3.0)
    clock.stamp(path)
    for age, fresh in ((0.5, True), (2.5, True), (3.5, False)):  # the longer timeout: 3 s
        clock.now = path.stat().st_mtime + age
        assert (fresh_holder(tmp_path, 1.0, clock) is not None) is fresh, age
        assert is_stale(read_holder(tmp_path), age, 1.0) is not fresh
    clock.stamp(path)
    assert fresh_holder(tmp_path, 5.0, clock).token == "theirs"
    clock.now += 4.0
    assert fresh_holder(tmp_path, 5.0, clock) is not None  # the judge's timeout is longer
    # This host: a process that has ended is stale at once; a living one that has gone
    # silent, after the timeout (as a waiter takes it over).
    plant(tmp_path, host=socket.gethostname(), pid=ended_pid(), stale_after=3600)
    clock.stamp(path)
    assert fresh_holder(tmp_path, 3600, clock) is None
    alive = plant(tmp_path, host=socket.gethostname(), pid=os.getpid(), stale_after=1.0)
    clock.stamp(path)
    assert fresh_holder(tmp_path, 1.0, clock) == alive
    clock.now += 1.5
    assert fresh_holder(tmp_path, 1.0, clock) is None


def test_a_lease_timeout_must_be_finite_and_positive(tmp_path):
    for bad in (0, -1, float("inf"), float("nan")):
        with pytest.raises(ValueError, match="finite number of seconds > 0"):
            Lease(tmp_path, stale_after=bad)


# -- the study on a cluster -----------------------------------------------------------------
@pytest.mark.slow  # a Dask cluster or a second driver process
def test_a_study_on_a_local_cluster_gives_what_it_gives_without(alone, tmp_path, capsys):
    path = write_study(tmp_path)
    assert main(["study", path, "--out", str(tmp_path), "--cluster", "local:2"]) == 0
    out = capsys.readouterr().out
    assert "2 trainings on 2 workers, largest first" in out
    assert out.index("n_agents=3: greedy") < out.index("study done")
    assert_same_cells(alone, tmp_path / "cl-quick")
    # --status reads it all back: done, with scores; no training.
    assert main(["study", path, "--out", str(tmp_path), "--status"]) == 0
    status = capsys.readouterr().out
    assert "n_agents=2  done" in status and "16/16" in status and "2 cells: 2 done" in status
    assert "nothing left to train" in status and "s ago" in status


def test_status_shows_running_done_and_new_cells_and_writes_nothing(alone, tmp_path, capsys):
    study_dir = shutil.copytree(alone, tmp_path / "cl-quick")
    path = write_study(tmp_path)
    running = study_dir / "cells" / "n_agents=2"
    (running / "summary.json").unlink()
    shutil.rmtree(running / "eval")
    lease = Lease(running)  # this process, as if it trained the cell
    assert lease.try_acquire()
    try:
        assert main(["study", path, "--out", str(tmp_path), "--status"]) == 0
        status = capsys.readouterr().out
        assert f"n_agents=2  running on {socket.gethostname()}:{os.getpid()}" in status
        assert "16/16" in status  # the episodes in its checkpoint
        assert "n_agents=3  done" in status and "2 cells: 1 done, 1 running" in status
        assert "nothing left to train" in status  # its evaluation is all that is left
    finally:
        lease.release()
    shutil.rmtree(running)
    assert main(["study", path, "--out", str(tmp_path), "--status"]) == 0
    status = capsys.readouterr().out
    assert "n_agents=2  new" in status and "0/16" in status and "1 done, 1 new" in status
    assert "s of training left" in status  # estimated from the done cell's time
    assert not running.exists()  # --status writes nothing


@pytest.mark.parametrize(
    "cluster",
    [[], pytest.param(["--cluster", "local:2"], marks=pytest.mark.slow)],
    ids=["alone", "local:2"],
)
def test_a_failed_cell_is_reported_and_the_others_go_on(alone, tmp_path, capsys, cluster):
    cells = tmp_path / "cl-quick" / "cells"
    broken = cells / "n_agents=3"  # its training fails where it runs: a checkpoint gone bad
    broken.mkdir(parents=True)
    shutil.copy(alone / "cells" / "n_agents=3" / "config.yaml", broken / "config.yaml")
    (broken / "checkpoint.pt").write_bytes(b"not a checkpoint")
    path = write_study(tmp_path)
    assert main(["study", path, "--out", str(tmp_path), *cluster]) == 1
    captured = capsys.readouterr()
    assert "1 of 2 trainings failed" in captured.err
    assert "n_agents=3: ArtifactError:" in captured.err and "checkpoint.pt" in captured.err
    assert "n_agents=3: FAILED, ArtifactError" in captured.out  # said when it happened
    assert (cells / "n_agents=2" / "eval" / "results.json").is_file()  # the other went on
    trace = (broken / "error.txt").read_text()
    assert "Traceback" in trace and "not a readable sosrl checkpoint" in trace
    # Fixed and run again: the failed cell trains, its error record goes.
    (broken / "checkpoint.pt").unlink()
    assert main(["study", path, "--out", str(tmp_path), "--no-progress", *cluster]) == 0
    assert not (broken / "error.txt").exists()
    assert_same_cells(alone, tmp_path / "cl-quick")


@pytest.mark.slow  # a Dask cluster or a second driver process
def test_two_drivers_on_one_study_train_every_cell_once(alone, tmp_path):
    path = write_study(tmp_path)
    # One on a local cluster, one without: the leases are the same either way.
    extra = (["--cluster", "local:1"], [])
    drivers = [run_cli("study", path, "--out", str(tmp_path), *x) for x in extra]
    outputs = [d.communicate(timeout=300)[0] for d in drivers]
    assert [d.returncode for d in drivers] == [0, 0], outputs
    for cell in CELLS:
        # One process wrote the cell's logs (training and evaluation), as many as alone.
        events = list((tmp_path / "cl-quick" / "cells" / cell / "tb").glob("events.*"))
        assert len({e.name.rsplit(".", 2)[1] for e in events}) == 1, (cell, events)  # pid
        assert len(events) == len(list((alone / "cells" / cell / "tb").glob("events.*")))
        # One driver trained it; the other found it done (when it reached it before the end).
        assert sum(o.count(f"{cell}: greedy") for o in outputs) == 1, outputs
        assert sum(o.count(f"{cell}: done by another task") for o in outputs) <= 1, outputs
    assert_same_cells(alone, tmp_path / "cl-quick")


@pytest.mark.slow  # a Dask cluster or a second driver process
def test_a_killed_workers_cell_resumes_from_its_checkpoint(alone, tmp_path):
    path = write_study(tmp_path, **{"train.checkpoint_every": 100})
    study_dir = tmp_path / "cl-quick"
    driver = run_cli("study", path, "--out", str(tmp_path), "--cluster", "local:2")
    victim, deadline = None, time.time() + 180
    while victim is None:
        assert time.time() < deadline and driver.poll() is None, "no checkpoint to kill at"
        for cell in CELLS:
            run_dir = study_dir / "cells" / cell
            holder = read_holder(run_dir)
            if holder and (run_dir / "checkpoint.pt").is_file():
                if not (run_dir / "summary.json").exists():
                    victim = (cell, holder.pid)
        time.sleep(0.02)
    os.kill(victim[1], signal.SIGKILL)
    out = driver.communicate(timeout=300)[0]
    assert driver.returncode == 0, out
    record = yaml.safe_load((study_dir / "cells" / victim[0] / "task.yaml").read_text())
    assert record["resumed"] is True and record["pid"] != victim[1]
    assert_same_cells(alone, study_dir)
    for cell in CELLS:  # each logged step once, as in the uninterrupted study
        assert tensorboard_steps(study_dir / "cells" / cell) == tensorboard_steps(
            alone / "cells" / cell
        )


@pytest.mark.slow  # a Dask cluster or a second driver process
def test_the_probe_refuses_a_study_directory_the_workers_cannot_see(tmp_path, capsys):
    """A worker in a mount namespace of its own, where the study's folder is an empty tmpfs:
    the same path, another folder (a node-local /tmp on a cluster)."""
    distributed = pytest.importorskip("distributed")
    if shutil.which("unshare") is None:
        pytest.skip("needs unshare(1) for a worker that sees other files")
    out = tmp_path / "out"
    out.mkdir()
    trial = subprocess.run(
        ["unshare", "-rm", "sh", "-c", f"mount -t tmpfs none {out}"], capture_output=True
    )
    if trial.returncode != 0:
        pytest.skip(f"no mount namespaces here: {trial.stderr.decode().strip()}")
    with distributed.LocalCluster(
        n_workers=0, host="127.0.0.1", dashboard_address=None, scheduler_port=0
    ) as cluster:
        address = cluster.scheduler_address
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
        worker = subprocess.Popen(
            [
                "unshare",
                "-rm",
                "sh",
                "-c",
                f"mount -t tmpfs none {out} && exec {sys.executable} -m "
                f"distributed.cli.dask_worker {address} --host 127.0.0.1 --nthreads 1 "
                "--no-dashboard --no-nanny",
            ],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            code = main(["study", write_study(tmp_path), "--out", str(out), "--cluster", address])
        finally:
            worker.terminate()
            worker.wait(timeout=30)
    assert code == 2
    err = capsys.readouterr().err
    assert "do not see the study directory" in err and str(out / "cl-quick") in err
    assert not (out / "cl-quick" / "cells" / "n_agents=2" / "config.yaml").exists()
