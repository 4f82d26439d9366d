"""Files written whole or not at all: every file sosrl writes goes through :func:`atomic_write`.

A file is written to a temporary file beside it, flushed to disk, then moved over the target in
one ``os.replace``: a reader (or a run killed mid-write) sees the previous file or the new one,
never a part of one. When the write fails — a full disk, a permission error, an exception in the
writer — the temporary file is removed and the previous file is left as it was; the file
system's refusal is raised as :class:`~sosrl.errors.WriteError`, naming the file.

The helpers below are :func:`atomic_write` for the formats sosrl uses: text and JSON, tables as
CSV and JSON, ``torch.save`` payloads, compressed NumPy archives.
"""

from __future__ import annotations

import csv
import io
import json
import os
import sys
import uuid
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import torch

from sosrl.errors import ConfigError, WriteError


def atomic_write(path: str | Path, write: Callable[[BinaryIO], None]) -> Path:
    """Write ``path`` through ``write(file)``, atomically (see the module docstring).

    ``write`` receives a binary file open for writing. The temporary file is created in the
    target's folder (so that the final move stays on one file system) with the permissions an
    ordinary new file gets. A write the file system refuses is the ``WriteError``, whatever
    ``write`` does with the ``OSError``: writers that turn it into an error of their own
    (torch's zip writer: ``RuntimeError: ... unexpected pos``; pygame's PNG writer), or go on
    past it, fail as those that let it through do (:class:`_Refusals`).
    """
    path = Path(path)
    tmp = _temporary(path)
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except OSError as err:
        raise WriteError(path, err) from None
    try:
        with os.fdopen(fd, "wb") as file:
            sink = _Refusals(file)
            try:
                write(sink)
            except Exception:
                if sink.refused is None:
                    raise
            if sink.refused is not None:  # what the writer made of it, or went on past
                raise sink.refused
            file.flush()
            os.fsync(file.fileno())
        os.replace(tmp, path)
    except BaseException as err:
        tmp.unlink(missing_ok=True)
        if isinstance(err, OSError) and err.errno is not None:
            raise WriteError(path, err) from None
        raise
    return path


def check_folder(value: str | Path, field: str, file: str | None = None) -> Path:
    """Refuse, before any work, a folder to write into that is a file or lies under one (a
    :class:`~sosrl.errors.ConfigError` for ``field``); one that does not exist yet is fine.
    With ``file``, the folder is that output file's, and the error names the file."""
    path = probe = Path(value)
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        where = "is a file" if probe == path and file is None else f"lies in {probe}, a file"
        raise ConfigError(field, file or str(value), f"{where}, not a folder")
    return path


def make_folder(path: str | Path) -> Path:
    """``mkdir -p path``; the file system's refusal as :class:`~sosrl.errors.WriteError`."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise WriteError(path, err) from None
    return path


def _temporary(path: Path) -> Path:
    """A fresh hidden name beside ``path`` for a file being written."""
    return path.with_name(f".{path.name}.{os.getpid()}-{uuid.uuid4().hex[:8]}.tmp")


def stale_temporaries(folder: Path, names: Sequence[str]) -> list[Path]:
    """The temporary files in ``folder`` of writes of ``names`` that a process killed midway
    left behind: those whose writer (the pid in the name) is gone from this host."""
    stale = []
    for name in names:
        for tmp in folder.glob(f".{name}.*.tmp"):
            pid = tmp.name[len(name) + 2 :].split("-", 1)[0]
            if not (pid.isdigit() and _alive(int(pid))):
                stale.append(tmp)
    return stale


def _alive(pid: int) -> bool:
    """Whether the writer of a temporary file may still be writing it."""
    return pid != os.getpid() and process_alive(pid)  # this one writes nothing as it clears up


def process_alive(pid: int) -> bool:
    """Whether a process ``pid`` runs on this host. One that has ended but is not yet reaped by
    its parent (a zombie, ``Z`` in ``/proc/<pid>/stat``) does not; where ``/proc`` does not
    show it (no ``/proc``, or another user's process hidden), the kernel is asked
    (``kill(pid, 0)``: a process it refuses to signal exists)."""
    if pid <= 0:
        return False  # 0 and negative pids name process groups, not a process
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        try:
            os.kill(pid, 0)
        except (ProcessLookupError, OverflowError):  # none, or a pid no process can have
            return False
        except PermissionError:
            return True
        return True
    return state != "Z"


def create_new(path: str | Path, text: str) -> Path:
    """Create ``path`` with ``text``, whole, only if it does not exist yet.

    Of several processes creating the same path at once exactly one succeeds; the others get
    ``FileExistsError``. The file appears whole: it is written under a temporary name and
    hard-linked into place (atomic, and refused for an existing target); on a file system
    without hard links, an exclusive create is the fallback.
    """
    path = Path(path)
    tmp = _temporary(path)
    data = text.encode("utf-8")
    try:  # the temporary file written whole first (not through atomic_write: one name only)
        with open(tmp, "xb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise WriteError(path, err) from None
    try:
        try:
            os.link(tmp, path)
        except FileExistsError:
            raise
        except OSError:  # no hard links here
            with open(path, "xb") as f:
                f.write(data)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_text(path: str | Path, text: str) -> Path:
    """``text`` (UTF-8) into ``path``, atomically."""
    data = text.encode("utf-8")
    return atomic_write(path, lambda f: f.write(data))


def write_json(path: str | Path, data: Any) -> Path:
    """``data`` as indented JSON into ``path``, atomically."""
    return write_text(path, json.dumps(data, indent=2) + "\n")


def save_torch(obj: Any, path: str | Path) -> Path:
    """``torch.save(obj)`` into ``path``, atomically; the same data gives the same bytes. A
    full disk is a :class:`~sosrl.errors.WriteError` (see :func:`atomic_write`), streamed to
    the file, not first copied into memory (a checkpoint holds the replay memories)."""
    data = _canonical(obj)
    return atomic_write(path, lambda f: torch.save(data, f))


class _Refusals:
    """The file :func:`atomic_write` hands its writer: the file itself, but it remembers the
    first ``OSError`` its writes and flushes raised (``refused``), for the writer may make
    something else of it."""

    def __init__(self, file: BinaryIO):
        self._file = file
        self.refused: OSError | None = None

    def write(self, data: Any) -> int:
        try:
            return self._file.write(data)
        except OSError as err:
            if self.refused is None:
                self.refused = err
            raise

    def flush(self) -> None:
        try:
            self._file.flush()
        except OSError as err:
            if self.refused is None:
                self.refused = err
            raise

    def __getattr__(self, name: str) -> Any:
        return getattr(self._file, name)


def _canonical(obj: Any) -> Any:
    """``obj`` with fresh containers and every string interned. Pickle writes a second
    reference to an object it has seen as a back-reference, so its bytes depend on which equal
    strings happen to be one object (a ``"cpu"`` read from YAML, or the literal torch tags
    storages with); equal strings made one object, and no container shared, the bytes depend
    on the data alone."""
    if isinstance(obj, str):
        return sys.intern(str(obj))
    if isinstance(obj, dict):
        return {_canonical(k): _canonical(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_canonical(v) for v in obj]
    if isinstance(obj, tuple) and type(obj) is tuple:
        return tuple(_canonical(v) for v in obj)
    return obj


def save_npz(path: str | Path, arrays: dict[str, np.ndarray]) -> Path:
    """``arrays`` as a compressed ``.npz`` archive into ``path``, atomically."""
    return atomic_write(path, lambda f: np.savez_compressed(f, **arrays))


def write_table(rows: Sequence[dict[str, Any]], path_stem: str | Path) -> tuple[Path, Path]:
    """``rows`` as ``<stem>.csv`` and ``<stem>.json`` (columns in order of first appearance),
    each written atomically; returns both paths."""
    if not rows:
        raise ValueError("no rows to write")
    stem = Path(path_stem)
    columns = list(dict.fromkeys(k for row in rows for k in row))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns)
    writer.writeheader()
    writer.writerows(rows)
    csv_path = write_text(stem.with_suffix(".csv"), buf.getvalue())
    json_path = write_json(stem.with_suffix(".json"), list(rows))
    return csv_path, json_path
