"""Training checkpoints: the whole state of a :class:`~sosrl.trainers.learner.Learner`.

A checkpoint holds the online, target and final networks, the optimizer, the replay memories and
their sampler's count of draws, the exploration schedule and its count of calls, the
target-copy counter, the worlds' state and reset counts, the collector's carrier (the data of
the step to come), the episode log, the evaluation hooks' results so far and the step counter.
Every random draw of a training is a function of its run's seed and such a count
(:mod:`sosrl.streams`), so no generator state is saved. Restoring
it into a freshly built learner for the same config continues the training exactly: on CPU a
killed and resumed run ends bit-identical to an uninterrupted one. Files are written atomically
and contain only tensors, numbers, strings and containers of them, so they load with
``torch.load(..., weights_only=True)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDict

from sosrl.config import to_dict
from sosrl.errors import (
    LOAD_ERRORS,
    ArtifactError,
    CheckpointConfigError,
    CheckpointVersionError,
)
from sosrl.experiment import ExperimentConfig
from sosrl.files import save_torch
from sosrl.torchrl_compat import collector_next_input
from sosrl.trainers.learner import Learner

FORMAT = "sosrl.checkpoint/6"
"""Version 6: the runs still stepped (``runs``; the env, networks, memories and collector hold
those alone). Version 5: the configs it was trained under (version 4: the replay memories'
filled rows only, random streams' counts in place of generator states, every cell of a pack's
evaluations and end)."""

READS = (FORMAT, "sosrl.checkpoint/5")
"""The formats this version resumes: a version-5 file steps all its runs."""

KEYS = (
    "format",
    "configs",
    "env_steps",
    "loss",
    "final",
    "optim",
    "explore",
    "target_counter",
    "buffer",
    "env",
    "carrier",
    "carrier_keys",
    "log",
    "log_since",
    "evaluations",
    "finished_at",
)
"""What every checkpoint holds (and, from version 6, ``runs``); :func:`read_checkpoint` refuses a
file that lacks any."""

NOT_TRAINED = (
    "out_dir",
    "name",
    "log_every",
    "log_per_run",
    "checkpoint_every",
    "eval_video",
    "drop_finished",
)
"""``train`` fields that change where a run lies, what it logs, when it saves or when its
finished runs stop being stepped, not what it trains: a run directory (or a study) moved
elsewhere, or logged more often, resumes."""


def trained_config(cfg: ExperimentConfig) -> dict[str, Any]:
    """Plain data of what ``cfg`` trains: its whole config but :data:`NOT_TRAINED`."""
    data = to_dict(cfg)
    for key in NOT_TRAINED:
        data["train"].pop(key)
    return data


def save_checkpoint(learner: Learner, path: str | Path) -> Path:
    """Write ``learner``'s state to ``path`` (atomically: a crash leaves the old file)."""
    state = {
        "format": FORMAT,
        "configs": [trained_config(cfg) for cfg in learner.pack.cells],
        **learner_state(learner),
    }
    return save_torch(state, path)


def learner_state(learner: Learner) -> dict[str, Any]:
    """Everything a training holds, as plain tensors, numbers and containers: what a
    checkpoint saves beside its format and configs, and what
    :func:`~sosrl.trainers.compact.compacted` carries into a learner of fewer runs."""
    carrier = collector_next_input(learner.collector)  # the data of the next policy call
    return {
        "env_steps": learner.env_steps,
        "runs": learner.runs.clone(),
        "loss": learner.loss.state_dict(),  # online and target networks
        "final": learner.final.state_dict(),
        "optim": learner.optim.state_dict(),
        "explore": learner.explore.state_dict(),
        "target_counter": learner.target.counter,
        "buffer": learner.buffer.state_dict(),
        "env": learner.env.checkpoint_state(),
        "carrier": carrier.to_dict(),
        "carrier_keys": [
            list(k) if isinstance(k, tuple) else [k] for k in carrier.keys(True, True)
        ],
        "log": learner.log.state_dict(),
        "log_since": learner.log_since,
        "evaluations": learner.evaluations,
        "finished_at": [-1 if s is None else s for s in learner.finished_at],
    }


def read_checkpoint(path: str | Path, mmap: bool = False) -> dict:
    """The state saved in ``path``, checked to be a sosrl checkpoint of this format (an
    :class:`~sosrl.errors.ArtifactError` naming the file otherwise; a
    :class:`~sosrl.errors.CheckpointVersionError` for another version's). Loaded with
    ``weights_only=True``; with ``mmap`` its tensors are mapped, not read."""
    path = Path(path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)
    except torch.OutOfMemoryError:
        raise
    except LOAD_ERRORS as err:  # a missing, truncated, foreign or hostile file
        raise ArtifactError(
            path, f"not a readable sosrl checkpoint ({type(err).__name__})"
        ) from None
    if not isinstance(state, dict) or state.get("format") not in READS:
        found = state.get("format") if isinstance(state, dict) else None
        if isinstance(found, str) and found.startswith("sosrl.checkpoint/"):
            raise CheckpointVersionError(
                path,
                f"checkpoint format {found} was written by another sosrl version; "
                f"this one reads {FORMAT}",
            )
        raise ArtifactError(path, f"not a sosrl checkpoint (format {FORMAT} expected)")
    missing = [k for k in KEYS if k not in state]
    if missing:
        raise ArtifactError(path, f"not a whole sosrl checkpoint: it lacks {', '.join(missing)}")
    return state


def check_belongs(path: str | Path, configs: Sequence[ExperimentConfig]) -> int:
    """Refuse to resume the checkpoint ``path`` under ``configs`` (a run's config, or a pack's
    cells') unless it was trained under exactly those: a
    :class:`~sosrl.errors.CheckpointConfigError` naming the keys that differ (seed, task, sizes
    and hyper-parameters alike) and both values. Returns the checkpoint's step. Memory-mapped,
    so the replay memories are not read: a cheap check before a resume opens anything for
    writing."""
    state = read_checkpoint(path, mmap=True)
    saved = state["configs"]
    if not isinstance(saved, list) or len(saved) != len(configs):
        count = len(saved) if isinstance(saved, list) else "no"
        raise ArtifactError(path, f"holds {count} cells' configs, not {len(configs)}")
    for i, (old, cfg) in enumerate(zip(saved, configs, strict=True)):
        defaults = trained_config(type(cfg)(env=type(cfg.env)()))  # of keys a newer sosrl adds
        changed = _differences(old, trained_config(cfg), defaults)
        if changed:
            cell = f" (cell {i})" if len(configs) > 1 else ""
            shown = ", ".join(f"{k} {a!r} -> {b!r}" for k, a, b in changed[:6])
            more = f" and {len(changed) - 6} more" if len(changed) > 6 else ""
            raise CheckpointConfigError(
                path,
                f"was trained under another config than config.yaml's{cell}: {shown}{more}; "
                "restore config.yaml, or start a new run",
            )
    try:
        return int(state["env_steps"])
    except (TypeError, ValueError):
        raise ArtifactError(path, "checkpoint without a step count") from None


def _differences(a: Any, b: Any, defaults: Any, prefix: str = "") -> list[tuple[str, Any, Any]]:
    """The dotted keys whose values differ between two plain configs ``a`` (saved) and ``b``,
    with both values; a key ``a`` lacks counts as its value in ``defaults`` (a checkpoint of an
    older sosrl, before the key existed, trained under its default)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        defaults = defaults if isinstance(defaults, dict) else {}
        for key in dict.fromkeys([*a, *b]):
            name = f"{prefix}{key}"
            old = a.get(key, defaults.get(key, "(none)"))
            if key not in b:
                out.append((name, old, "(none)"))
            else:
                out.extend(_differences(old, b[key], defaults.get(key), f"{name}."))
        return out
    return [] if a == b else [(prefix.rstrip("."), a, b)]


def checkpoint_step(path: str | Path) -> int:
    """The env step a checkpoint was written at; an ``ArtifactError`` when ``path`` is no readable
    checkpoint (see :func:`read_checkpoint`). Memory-mapped, so the replay memories are not
    read: a cheap check before a resume opens anything for writing."""
    state = read_checkpoint(path, mmap=True)
    try:
        return int(state["env_steps"])
    except (KeyError, TypeError, ValueError):
        raise ArtifactError(path, "checkpoint without a step count") from None


def checkpoint_runs(path: str | Path) -> torch.Tensor | None:
    """The runs a checkpoint still steps (``[R']`` long), None when it steps all of them (a
    version-5 file); memory-mapped, read before the learner is built."""
    runs = read_checkpoint(path, mmap=True).get("runs")
    return None if runs is None else torch.as_tensor(runs, dtype=torch.long).clone()


def load_checkpoint(learner: Learner, path: str | Path) -> None:
    """Restore a checkpoint into a learner freshly built from the same config, for the runs
    the checkpoint steps (:func:`checkpoint_runs`)."""
    path = Path(path)
    state = read_checkpoint(path)
    try:
        restore_state(learner, state)
    except torch.OutOfMemoryError:
        raise  # not the file's fault
    except (RuntimeError, KeyError, ValueError, TypeError, AttributeError, IndexError) as err:
        # shapes, keys or types of another config, or an edited file; the message on one line
        # (torch's and tensordict's shape errors go on to print every tensor)
        lines = str(err).strip().splitlines() or [type(err).__name__]
        detail = lines[0].removesuffix("TensorDict(").strip()
        detail = detail if len(detail) <= 160 else detail[:160] + " …"
        raise ArtifactError(
            path, f"does not fit the trainer this config builds: {detail or type(err).__name__}"
        ) from None


def restore_state(learner: Learner, state: dict[str, Any]) -> None:
    """Set ``learner`` (built for the runs ``state`` steps) to what :func:`learner_state` gave."""
    device = learner.env.device
    runs = state.get("runs")
    if runs is not None and not torch.equal(torch.as_tensor(runs), learner.runs):
        raise ValueError(
            f"a state of runs {runs.tolist()} for a learner of {learner.runs.tolist()}"
        )
    learner.loss.load_state_dict(state["loss"])
    learner.final.load_state_dict(state["final"])
    learner.optim.load_state_dict(state["optim"])
    learner.explore.load_state_dict(state["explore"])
    learner.buffer.load_state_dict(state["buffer"])  # copied into the storage's device
    learner.env.load_checkpoint_state(state["env"])
    learner.log.load_state_dict(state["log"])
    learner.target.counter = int(state["target_counter"])
    learner.env_steps = int(state["env_steps"])
    learner.log_since = state["log_since"]
    evaluations = state["evaluations"]
    if len(evaluations) != len(learner.pack.cells):
        raise ValueError(f"{len(evaluations)} cells' evaluations, not {len(learner.pack.cells)}")
    learner.evaluations = [[dict(e) for e in cell] for cell in evaluations]
    learner.finished_at = [None if s < 0 else int(s) for s in state["finished_at"]]
    carrier = collector_next_input(learner.collector)
    saved = TensorDict.from_dict(state["carrier"], batch_size=carrier.batch_size)
    for key in state["carrier_keys"]:
        key = tuple(key) if len(key) > 1 else key[0]
        carrier.set(key, saved.get(key).to(device))
