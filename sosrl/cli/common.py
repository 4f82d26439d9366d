"""Argument helpers shared by the sub-commands."""

from __future__ import annotations

import argparse
import os
import shutil
from pathlib import Path

import torch

from sosrl.config import ConfigError, check_device
from sosrl.experiment import ExperimentConfig, load_config
from sosrl.files import check_folder
from sosrl.rundir.layout import CONFIG, EVAL, OUTPUTS, PACK_RECORD
from sosrl.studies.layout import (
    CELL_VALUES,
    ERROR_RECORD,
    SITTINGS_RECORD,
    STUDY_RECORD,
    TASK_RECORD,
)
from sosrl.studies.lease import LEASE

DEFAULT_PRESET = "box_pushing"


def add_config_arguments(p: argparse.ArgumentParser, default: str = DEFAULT_PRESET) -> None:
    p.add_argument(
        "config",
        nargs="*",
        metavar="[PRESET|CONFIG.yaml] [key=value ...]",
        help=f"a preset name or YAML file (default: {default}), then dotted overrides "
        "such as n_agents=4 env.substeps=10",
    )


def split_config_args(items: list[str], default: str = DEFAULT_PRESET) -> tuple[str, list[str]]:
    """``[SOURCE] [key=value ...]`` as the source (``default`` when none) and the overrides.
    The first item is the source when it is no ``key=value``: it has no ``=``, or what comes
    before its first ``=`` is no dotted key but a path (a study cell's
    ``cells/n_agents=10/config.yaml``)."""
    source, overrides = default, list(items)
    if overrides and _is_source(overrides[0]):
        source = overrides.pop(0)
    for item in overrides:
        if "=" not in item:
            raise ConfigError(item, item, "expected key=value after the config source")
    return source, overrides


def _is_source(item: str) -> bool:
    key = item.partition("=")[0]
    return "=" not in item or "/" in key or os.sep in key or Path(item).is_file()


def config_from_args(items: list[str], default: str = DEFAULT_PRESET) -> ExperimentConfig:
    """Split ``[SOURCE] [key=value ...]`` and load the config (``default`` when no source)."""
    return load_config(*split_config_args(items, default))


def output_path(value: str, field: str, suffix: str, force: bool = False) -> Path:
    """Check an output file path before any work: right suffix, not a folder, in a folder
    that is one (or can be made); an existing file only with ``force``, and never a file of a
    run or study directory (its config, checkpoint, networks, summary, ...)."""
    path = Path(value)
    if path.suffix.lower() != suffix:
        raise ConfigError(field, value, f"must end in {suffix}")
    if path.is_dir():
        raise ConfigError(field, value, "is a folder, not a file")
    check_folder(path.parent, field, file=value)
    if path.exists():
        if is_run_file(path):
            raise ConfigError(field, value, "is a file of a sosrl run or study; never replaced")
        if not force:
            raise ConfigError(field, value, "exists; add --force to replace it")
    return path


RUN_FILES = frozenset(
    {*OUTPUTS, CONFIG, PACK_RECORD, STUDY_RECORD, CELL_VALUES, TASK_RECORD, ERROR_RECORD, LEASE}
    | {SITTINGS_RECORD}
)
"""The files sosrl keeps in a run, pack or study directory."""


def is_run_file(path: Path) -> bool:
    """Whether ``path`` is one of the files of a run, pack or study directory, or of a run's
    ``eval/`` tables."""
    if path.name in RUN_FILES and _is_run_folder(path.parent):
        return True
    return path.parent.name == EVAL and _is_run_folder(path.parent.parent)


def _is_run_folder(folder: Path) -> bool:
    markers = (CONFIG, PACK_RECORD, STUDY_RECORD, CELL_VALUES)
    return any((folder / m).is_file() for m in markers)


def require_device(value: str, field: str) -> None:
    """Refuse, before any work, a device that is not ``cpu``/``cuda[:i]`` or not present here."""
    check_device(value, field)
    if value.startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(field, value, "CUDA is not available on this machine")
    if value.startswith("cuda:") and int(value[5:]) >= torch.cuda.device_count():
        count = torch.cuda.device_count()
        raise ConfigError(field, value, f"this machine has {count} CUDA device(s)")


def require_compiler(device: str, field: str) -> None:
    """Refuse ``torch.compile`` on a CPU without a C++ compiler (TorchInductor builds its
    kernels with one), before any work."""
    if device != "cpu":
        return
    found = os.environ.get("CXX") or any(shutil.which(c) for c in ("g++", "clang++", "c++"))
    if not found:
        raise ConfigError(field, True, "torch.compile on a CPU needs a C++ compiler; none found")
