"""A run directory's files, and how one is claimed for a new training.

Layout (``<train.out_dir>/<train.name>/``):

* ``config.yaml`` — the resolved config, written before training starts; it claims the folder;
* ``checkpoint.pt`` — the whole training state, every ``train.checkpoint_every`` steps and at
  the end (:mod:`sosrl.trainers.checkpoint`);
* ``episodes.npz`` — per-run, per-episode return, reward terms, length, outcome;
* ``networks.pt`` — every run's final networks (:func:`sosrl.modules.load_networks`);
* ``trajectory.png`` — the motion trace of a greedy episode (a successful one where there is one);
* ``summary.json`` — the greedy test of every run and its score, the evaluation hooks' results;
  written last, so that it marks a finished training;
* ``tb/`` — TensorBoard logs;
* ``eval/`` — the tables of ``sosrl eval`` (``results.csv`` and ``.json``).
"""

from __future__ import annotations

import fcntl
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from sosrl.config import ConfigError, dump_yaml, read_yaml
from sosrl.errors import ArtifactError, InputError
from sosrl.experiment import ExperimentConfig, resolved
from sosrl.files import check_folder, create_new, make_folder, stale_temporaries, write_text

CONFIG = "config.yaml"
CHECKPOINT = "checkpoint.pt"
EPISODES = "episodes.npz"
NETWORKS = "networks.pt"
TRAJECTORY = "trajectory.png"
SUMMARY = "summary.json"
TENSORBOARD = "tb"
EVAL = "eval"
EVAL_TABLE = "results"
"""``eval/results.csv`` and ``.json``: the tables of ``sosrl eval`` and of a study's cells."""
PACK_RECORD = "pack.yaml"
"""In a pack directory (cells trained as one): the run directories it trains, and nothing of
a run's own but the pack's ``checkpoint.pt`` and ``tb/`` (the training's throughput)."""


def create_run_dir(cfg: ExperimentConfig, name: str) -> Path:
    """Make ``<train.out_dir>/<name>`` and write its ``config.yaml``; refuse a folder that
    already holds files, or one another training claims at the same moment."""
    return _claim(Path(cfg.train.out_dir) / name, name, CONFIG, dump_yaml(resolved(cfg)))


def create_pack_dir(out_dir: str | Path, name: str, runs: list[str]) -> Path:
    """Make ``<out_dir>/<name>``, the directory of several runs trained as one (each a run
    directory inside it, named in ``runs``), and write its ``pack.yaml``; refused as
    :func:`create_run_dir` refuses."""
    return _claim(Path(out_dir) / name, name, PACK_RECORD, _pack_record(runs))


def write_pack_record(pack_dir: Path, runs: list[str]) -> None:
    """Write (or replace) ``pack_dir``'s ``pack.yaml``: it trains the run directories
    ``runs``, each a path relative to ``pack_dir``."""
    write_text(pack_dir / PACK_RECORD, _pack_record(runs))


def _pack_record(runs: list[str]) -> str:
    return dump_yaml({"runs": [str(r) for r in runs]})


def read_pack_record(pack_dir: Path) -> list[Path]:
    """The run directories a pack directory trains (:func:`write_pack_record`)."""
    try:
        record = read_yaml((pack_dir / PACK_RECORD).read_text())
        runs = [pack_dir / str(name) for name in record["runs"]]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise ArtifactError(
            pack_dir / PACK_RECORD, f"not a pack record ({type(err).__name__})"
        ) from None
    return runs


OUTPUTS = (CHECKPOINT, EPISODES, NETWORKS, TRAJECTORY, SUMMARY)
"""The files a training writes into its run directory (a pack directory: the checkpoint)."""
FINAL_OUTPUTS = (EPISODES, NETWORKS, TRAJECTORY, SUMMARY)
"""A finished run's outputs, made from its final checkpoint: a ``--resume`` makes those that
are missing, and a run with all of them has finished."""


@contextmanager
def training_lock(folder: Path) -> Iterator[None]:
    """Hold ``folder`` (a run or pack directory) for one training at a time: a second
    ``sosrl train --resume`` of a directory that is training is refused at once. The lock is
    the kernel's (``flock`` on the folder), so it goes with its process, however that ends;
    on a file system without locks the folder is not guarded."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InputError(f"{folder} is being trained by another process right now") from None
        except OSError:
            pass  # no locks on this file system
        yield
    finally:
        os.close(fd)


def remove_leftovers(folder: Path, fresh: bool) -> None:
    """Clear what a killed training left in ``folder``: the temporary files of writes cut
    short (:func:`sosrl.files.atomic_write`); with ``fresh`` (a training that starts again
    from the beginning, having never reached a checkpoint), its TensorBoard logs too, which
    the new start logs again."""
    for tmp in stale_temporaries(folder, (*OUTPUTS, CONFIG, PACK_RECORD)):
        tmp.unlink(missing_ok=True)
    if fresh:
        shutil.rmtree(folder / TENSORBOARD, ignore_errors=True)


def _claim(folder: Path, name: str, marker: str, text: str) -> Path:
    check_folder(folder.parent, "train.out_dir")
    if folder.exists() and not folder.is_dir():
        raise ConfigError("train.name", name, f"{folder} is a file, not a run directory")
    if folder.exists():  # a claim killed before its marker appeared left only this
        for tmp in stale_temporaries(folder, (marker,)):
            tmp.unlink(missing_ok=True)
    if folder.exists() and any(folder.iterdir()):
        raise ConfigError("train.name", name, f"run directory {folder} exists and is not empty")
    make_folder(folder)
    # The directory is claimed by its marker appearing, whole, under a name that must not exist
    # yet: of two trainings started into one directory at once, one fails here.
    try:
        create_new(folder / marker, text)
    except FileExistsError:
        busy = f"run directory {folder} is being used by another training"
        raise ConfigError("train.name", name, busy) from None
    return folder


def write_config(cfg: ExperimentConfig, run_dir: Path) -> Path:
    """``config.yaml``: the resolved config (atomically), written before training starts."""
    return write_text(run_dir / CONFIG, dump_yaml(resolved(cfg)))
