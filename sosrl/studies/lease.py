"""A cell's lease: one training of a cell at a time, however many drivers and workers.

A task that trains a cell first takes the cell's lease, ``cell.lock`` in its run directory: a
small YAML file naming the holder (host, pid, the process's start) with a random token, the
time it was taken and the holder's staleness timeout. While the holder trains, a thread of its
process touches the file (its modification time) every quarter of that timeout: the heartbeat.
The file itself is never rewritten, so a reader never sees half of it. A second task for the
same cell (a task re-queued while a slow worker still trains it, or a second driver started on
the same study) finds the lease fresh. It waits until the lease is released, and then finds the
cell done, or until the lease goes stale.

A lease is **stale** when its holder is gone (:func:`is_stale`, the one judgement):
- on the judge's own host, no process of that pid and start exists;
- on any host, the file has been silent (no heartbeat) for longer than the longer of the two
  timeouts, the holder's and the judge's. A waiter measures the silence as the time it has seen
  the file unchanged (the same content, modification time and size) on its own monotonic clock,
  so clocks that disagree between hosts do not matter. A glance (``--status``,
  :func:`fresh_holder`) cannot watch: it takes the heartbeat's age by its own clock.

A stale lease is taken over under a short take-over lock (``cell.lock.takeover``, created whole
under a name that must not exist: :func:`sosrl.files.create_new`). Under that lock, the waiter
checks that the lease is still exactly the file it judged stale, removes it, and creates its
own. The holder it judges is read from that same observation of the file, never from a
separate read, so of several waiters one takes over, and a fresh lease is never removed.

Every clock a lease reads, its waits and the heartbeat's stamp go through a :class:`LeaseClock`
(the system's by default), so that a test can move time by hand instead of sleeping.

A holder that stalls for longer than the timeout (a hung or cut-off host) and then comes back
finds its lease taken over (:attr:`Lease.lost`). It cannot be stopped from outside, and its
training writes the same results (deterministic on CPU, atomic files). The task reports it.
"""

from __future__ import annotations

import math
import os
import socket
import threading
import time
import uuid
from dataclasses import asdict, dataclass
from pathlib import Path

import yaml

from sosrl.files import create_new, process_alive

LEASE = "cell.lock"
"""In a cell's run directory while a task trains it."""
STALE_AFTER = 120.0
"""Seconds without a heartbeat after which a lease counts as abandoned (the default)."""


@dataclass(frozen=True)
class Holder:
    """What a lease file says: who holds it, since when, and after how long it counts as
    abandoned."""

    host: str
    pid: int
    proc_start: str
    """The process's start (``/proc/<pid>/stat``, Linux): a pid reused by another process
    does not pass for the holder."""
    token: str
    start: float
    """When the lease was taken (the holder's wall clock, :meth:`LeaseClock.time`)."""
    stale_after: float
    """The holder's timeout: waiters wait at least this long for a heartbeat."""

    def text(self) -> str:
        return yaml.safe_dump(asdict(self), sort_keys=False)


class LeaseClock:
    """The clocks a lease reads and its waits: the system's. A test passes a subclass whose
    time it moves by hand (as :class:`~sosrl.bench.breakdown.PhaseClock` takes its ``now``)."""

    def time(self) -> float:
        """Wall-clock seconds (``time.time()``): when a lease is taken, a heartbeat's age."""
        return time.time()

    def monotonic(self) -> float:
        """A waiter's watch (``time.monotonic()``): how long it has seen a lease unchanged."""
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        """A waiter's pause between tries."""
        time.sleep(seconds)

    def wait(self, stop: threading.Event, seconds: float) -> bool:
        """The heartbeat's pause: ``seconds``, or less when ``stop`` is set; whether it is."""
        return stop.wait(seconds)

    def stamp(self, path: Path) -> None:
        """A heartbeat: the file's modification time set to now."""
        os.utime(path)

    def age(self, path: Path) -> float:
        """Seconds since the file's last heartbeat, by this clock (inf when it is gone)."""
        try:
            return self.time() - path.stat().st_mtime
        except OSError:
            return math.inf


SYSTEM_CLOCK = LeaseClock()


def _parse(text: bytes) -> Holder | None:
    try:
        return Holder(**yaml.safe_load(text.decode("utf-8")))
    except (UnicodeDecodeError, yaml.YAMLError, TypeError, ValueError):
        return None


def read_holder(folder: str | Path) -> Holder | None:
    """The lease in ``folder``, or None when there is none (or it is not a lease file)."""
    try:
        return _parse((Path(folder) / LEASE).read_bytes())
    except OSError:
        return None


def _seen(path: Path) -> tuple | None:
    """What a waiter sees of a lease file: its content and its heartbeat (modification time),
    or None when there is no file."""
    try:
        stat = path.stat()
        text = path.read_bytes()
    except OSError:
        return None
    return text, stat.st_mtime_ns, stat.st_size


def _held(observed: tuple) -> tuple[Holder, float] | None:
    """The holder of a lease file as ``observed`` (:func:`_seen`) and how long it held it:
    from its taking to the file's last heartbeat (None when the file is no lease)."""
    holder = _parse(observed[0])
    if holder is None:
        return None
    return holder, max(0.0, observed[1] / 1e9 - holder.start)


def _proc_start(pid: int) -> str:
    """A process's start time in clock ticks since boot, '' where there is no /proc."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return ""
    return stat.rsplit(")", 1)[1].split()[19]  # field 22; the name in () may hold spaces


def holder_alive(holder: Holder) -> bool | None:
    """Whether the holder's process runs: True/False on its own host, None elsewhere (then
    only the heartbeat tells). A pid now another process's (another start) is not the holder."""
    if holder.host != socket.gethostname():
        return None
    if not process_alive(holder.pid):
        return False
    return not holder.proc_start or _proc_start(holder.pid) == holder.proc_start


def is_stale(holder: Holder | None, silent_for: float, stale_after: float) -> bool:
    """Whether a lease is stale (see the module docstring): its holder is known to be gone, or
    its file has been silent for ``silent_for`` seconds, longer than the longer of the
    holder's timeout and the judge's ``stale_after``. ``holder`` None: a file that cannot be
    read as a lease (cut short by a crash), judged by its silence alone."""
    if holder is not None and holder_alive(holder) is False:
        return True
    wait = max(stale_after, holder.stale_after if holder is not None else 0.0)
    return silent_for > wait


def fresh_holder(
    folder: str | Path, stale_after: float = STALE_AFTER, clock: LeaseClock = SYSTEM_CLOCK
) -> Holder | None:
    """The holder of the lease in ``folder`` while it is fresh, judged at a glance by
    :func:`is_stale` (None when there is no lease, or it is stale). A glance cannot watch the
    file: its silence is the heartbeat's age by this host's clock, which another host's clock
    may skew (fine for a display; taking a lease over never compares clocks)."""
    holder = read_holder(folder)
    if holder is None or is_stale(holder, clock.age(Path(folder) / LEASE), stale_after):
        return None
    return holder


def check_timeout(stale_after: float) -> float:
    """``stale_after`` as a float, checked to be a finite number of seconds > 0."""
    value = float(stale_after)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"a lease timeout must be a finite number of seconds > 0 (got {value})")
    return value


class Lease:
    """The lease of one cell (``folder/cell.lock``), taken by :meth:`acquire` (waiting while
    another holder's lease is fresh) and kept fresh by a heartbeat thread until
    :meth:`release`. Use it as a context manager."""

    def __init__(
        self,
        folder: str | Path,
        *,
        stale_after: float = STALE_AFTER,
        poll: float = 1.0,
        clock: LeaseClock = SYSTEM_CLOCK,
    ):
        self.path = Path(folder) / LEASE
        self.stale_after = check_timeout(stale_after)
        self.poll = float(poll)
        self.clock = clock
        self.token = uuid.uuid4().hex
        self.lost = False
        """Set when the heartbeat found the lease gone or another's: it was taken over."""
        self.abandoned: tuple[Holder, float] | None = None
        """After taking over a stale lease: its holder and the seconds it held the lease, from
        its taking to its last heartbeat (up to a heartbeat's interval short of the holder's
        work; the holder's clock for both ends). None when the lease was free or unreadable."""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # -- taking it ----------------------------------------------------------------------------
    def try_acquire(self, seen: dict | None = None) -> bool:
        """Take the lease if it is free or stale, without waiting. ``seen`` (what this waiter
        saw of the lease file → when it first saw it) carries the observations of earlier
        tries."""
        seen = {} if seen is None else seen
        if not self._create():
            observed = _seen(self.path)
            if observed is None:
                return False  # gone meanwhile: the next try creates it
            current = _parse(observed[0])
            # Ours after all: the create went through though the file system said otherwise
            # (NFS can); else another's, to wait for or to take over when stale.
            if current is None or current.token != self.token:
                if not (self._stale_now(observed, current, seen) and self._take_over(seen)):
                    return False
        self._thread = threading.Thread(target=self._beat, name=f"lease {self.path}", daemon=True)
        self._thread.start()
        return True

    def _create(self) -> bool:
        """Create this lease's file, whole, if there is none; whether it did."""
        pid = os.getpid()
        now = self.clock.time()
        me = Holder(socket.gethostname(), pid, _proc_start(pid), self.token, now, self.stale_after)
        try:
            create_new(self.path, me.text())
        except FileExistsError:
            return False
        return True

    def acquire(self, timeout: float | None = None) -> bool:
        """Take the lease, waiting while another holder's is fresh; False after ``timeout``
        seconds without it (None: wait as long as it takes)."""
        seen: dict = {}
        until = None if timeout is None else self.clock.monotonic() + timeout
        while not self.try_acquire(seen):
            if until is not None and self.clock.monotonic() >= until:
                return False
            self.clock.sleep(self.poll)
        return True

    def _stale_now(self, observed: tuple, holder: Holder | None, seen: dict) -> bool:
        """Whether the lease file as ``observed`` (``holder``: read from that observation) is
        stale, by :func:`is_stale`, its silence the time this waiter has seen it unchanged;
        what was judged is kept in ``seen["judged"]`` for :meth:`_take_over`."""
        now = self.clock.monotonic()
        seen.setdefault(observed, now)
        seen["judged"] = observed
        return is_stale(holder, now - seen[observed], self.stale_after)

    def _take_over(self, seen: dict) -> bool:
        """Replace the lease judged stale by this one, under the take-over lock; False when
        another waiter holds that lock, or the lease changed since it was judged."""
        guard = self.path.with_name(f"{LEASE}.takeover")
        try:
            create_new(guard, self.token)
        except FileExistsError:
            self._clear_stale_guard(guard, seen)
            return False
        try:
            if _seen(self.path) != seen.get("judged"):
                return False  # it beat, or another took over meanwhile
            self.path.unlink(missing_ok=True)
            if not self._create():
                return False  # a task that found no lease at all came first
            self.abandoned = _held(seen["judged"])
            return True
        finally:
            guard.unlink(missing_ok=True)

    def _clear_stale_guard(self, guard: Path, seen: dict) -> None:
        """A take-over lock left by a waiter that died within its few lines is removed once it
        has stood unchanged for the timeout."""
        observed = _seen(guard)
        if observed is None:
            return
        key = ("guard", observed)
        first = seen.setdefault(key, self.clock.monotonic())
        if self.clock.monotonic() - first > self.stale_after:
            aside = guard.with_name(f".{guard.name}.{self.token}")
            try:
                os.rename(guard, aside)
            except OSError:
                return
            aside.unlink(missing_ok=True)

    # -- holding it ---------------------------------------------------------------------------
    def _beat(self) -> None:
        every = self.stale_after / 4
        while not self.clock.wait(self._stop, every):
            current = read_holder(self.path.parent)
            if current is None or current.token != self.token:
                self.lost = True  # taken over: never touch the new holder's lease
                return
            try:
                self.clock.stamp(self.path)  # the heartbeat: the file's time, not its content
            except OSError:
                self.lost = True
                return

    def release(self) -> None:
        """Stop the heartbeat and remove the lease, if it is still this one's."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        current = read_holder(self.path.parent)
        if current is not None and current.token == self.token:
            self.path.unlink(missing_ok=True)

    def __enter__(self) -> Lease:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()
