"""The project's own errors: bad input from the user, as opposed to a bug.

An :class:`InputError` is something the user can fix — a config value, a command-line argument,
a file handed to sosrl. The ``sosrl`` command prints it as one line and exits with status 2.
A :class:`WriteError` is the machine's: a file could not be written (a full disk, a permission);
it is one line too, with exit status 1. Any other exception is a bug and shows its traceback.
``InputError`` derives from ``ValueError``, so callers that catch that keep working.
"""

from __future__ import annotations

import pickle
import struct
import zipfile
from pathlib import Path
from typing import Any

LOAD_ERRORS = (
    OSError,
    EOFError,
    RuntimeError,
    ValueError,
    KeyError,
    IndexError,
    TypeError,
    AttributeError,
    struct.error,
    pickle.UnpicklingError,
    zipfile.BadZipFile,
)
"""What ``torch.load`` raises for a file that is missing, truncated, not a torch file, or holds
more than plain data (``weights_only``): bytes that are no torch file reach its unpickler, which
fails in many ways (a ``KeyError`` for a memo it never stored, ...); a memory error is not among
them."""


class InputError(ValueError):
    """Bad input from the user (a value, an argument or a file); the message says what and
    where."""


class ConfigError(InputError):
    """A config value or argument is unknown, of the wrong type or out of range.

    The message always starts with the dotted name of the field and shows the value.
    """

    def __init__(self, field: str, value: Any, reason: str):
        self.field = field
        self.value = value
        self.reason = reason
        super().__init__(f"{field}: {reason} (got {value!r})")


class ArtifactError(InputError):
    """A file sosrl reads (a checkpoint, networks, a summary, a table, a study file) is missing,
    unreadable, or does not fit what it should hold. The message starts with the file's path."""

    def __init__(self, path: str | Path, reason: str):
        self.path = Path(path)
        super().__init__(f"{path}: {reason}")


class CheckpointVersionError(ArtifactError):
    """A checkpoint of another sosrl version: its format is not the one this version reads.
    The file is whole; the version that wrote it can finish its training."""


class CheckpointConfigError(ArtifactError):
    """A checkpoint trained under other configs than its run directory's ``config.yaml`` (one
    edited since): resuming it would train something else. The file is whole; restoring
    ``config.yaml`` lets it resume."""


class WriteError(Exception):
    """A file or folder sosrl writes could not be written: a full disk, a permission, a
    read-only file system. The file it would have replaced is intact, and no temporary file is
    left (:func:`sosrl.files.atomic_write`). The message starts with the path."""

    def __init__(self, path: str | Path, err: OSError):
        self.path = Path(path)
        self.errno = err.errno
        reason = err.strerror or type(err).__name__
        super().__init__(f"{path}: cannot write it: {reason}")
