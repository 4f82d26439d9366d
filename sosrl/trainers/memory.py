"""How much memory a training needs, estimated before it starts, and how much there is.

The estimate counts what grows with the runs: every run's replay memories (``N`` memories of
``train.buffer_size`` packed transitions), twice (a checkpoint copies them while it is written,
and a resume reads them back beside the storage), its networks (online, target and final, their
gradients and Adam's two moments), and its episode log. A pack of cells is sized from it
(``sosrl study --pack-max`` defaults to the runs that fit in half the memory available).
"""

from __future__ import annotations

import itertools
import os
import resource
from collections.abc import Sequence
from pathlib import Path

import torch

from sosrl.config import ConfigError
from sosrl.envs.registry import make_env
from sosrl.experiment import ExperimentConfig
from sosrl.trainers.replay import transition_width

FLOAT = 4
"""Bytes of a float32."""
NETWORK_COPIES = 6
"""Online, target and final weights, the gradients, Adam's two moments."""
REPLAY_COPIES = 2
"""The replay storage, and its copy while a checkpoint is written (or read back)."""


def bytes_per_run(cfg: ExperimentConfig) -> int:
    """The memory one run of ``cfg`` needs, in bytes (an estimate, on the high side)."""
    return sum(memory_parts(cfg).values())


def memory_parts(cfg: ExperimentConfig) -> dict[str, int]:
    """:func:`bytes_per_run` by the field that sizes each part: ``train.buffer_size`` (the
    replay memories), ``train.hidden`` (the networks) and ``train.episodes`` (the episode
    log)."""
    env = make_env(cfg.task, 1, cfg.n_agents, cfg.env)  # one world: the sizes from its specs
    features = env.observation_spec["agents", "observation"].shape[-1]
    actions = int(env.full_action_spec["agents", "action"].space.n)
    components = sum(1 for k in env.observation_spec["info"].keys() if k.startswith("reward_"))
    tc, agents = cfg.train, cfg.n_agents
    replay = REPLAY_COPIES * agents * tc.buffer_size * transition_width(features) * FLOAT
    sizes = [features, *tc.hidden, 1 + actions]
    params = sum(a * b + b for a, b in itertools.pairwise(sizes))
    networks = agents * params * FLOAT * NETWORK_COPIES
    log = tc.episodes * ((1 + components) * FLOAT + 4 + 1)  # values, length, outcome
    return {"train.buffer_size": replay, "train.hidden": networks, "train.episodes": log}


def deployed_bytes(per_network: int, worlds: int, n_test: int) -> int:
    """The weights a test batch of ``worlds`` worlds of ``n_test`` agents copies, for networks
    of ``per_network`` parameters each (:mod:`~sosrl.rollouts.transfer` caps it)."""
    return per_network * worlds * n_test * FLOAT


def check_fits(configs: Sequence[ExperimentConfig]) -> None:
    """Refuse, before anything is built, a training of ``configs`` (one, or a pack's cells)
    whose estimated memory exceeds what the machine (or its CUDA device) has available: a
    :class:`~sosrl.errors.ConfigError` naming the field that sizes the largest part."""
    parts: dict[str, int] = {}
    for cfg in configs:
        for field, size in memory_parts(cfg).items():
            parts[field] = parts.get(field, 0) + size * cfg.train.runs
    need, have = sum(parts.values()), available_bytes(configs[0].train.device)
    if need <= have:
        return
    runs = sum(cfg.train.runs for cfg in configs)
    one_run = max(bytes_per_run(cfg) for cfg in configs)
    # Too many runs, or runs too large: name what the user would change.
    field = "train.runs" if one_run * 10 <= have else max(parts, key=parts.__getitem__)
    value = {
        "train.runs": runs,
        "train.buffer_size": configs[0].train.buffer_size,
        "train.hidden": list(configs[0].train.hidden),
        "train.episodes": configs[0].train.episodes,
    }[field]
    what = ", ".join(f"{_NAMES[k]} {_size(v)}" for k, v in parts.items())
    raise ConfigError(
        field,
        value,
        f"a training of {runs} runs needs about {_size(need)} ({what}), more than the "
        f"{_size(have)} available on {configs[0].train.device}"
        + (f"; about {have // one_run:,} runs fit" if field == "train.runs" else ""),
    )


_NAMES = {
    "train.buffer_size": "replay memories",
    "train.hidden": "networks",
    "train.episodes": "episode log",
}


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024:
            return f"{n:,.0f} {unit}" if unit == "B" else f"{n:,.1f} {unit}"
        n /= 1024
    return f"{n:,.1f} TiB"


def available_bytes(device: str = "cpu") -> int:
    """Memory free for a training on ``device``: CUDA's free memory, or the machine's
    available memory (``MemAvailable``; the physical memory where that is not known)."""
    if device.startswith("cuda"):
        return int(torch.cuda.mem_get_info(torch.device(device))[0])
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def runs_that_fit(cfg: ExperimentConfig, share: float = 0.5) -> int:
    """How many runs of ``cfg`` fit in ``share`` of the memory available (at least one)."""
    return max(1, int(share * available_bytes(cfg.train.device) // bytes_per_run(cfg)))


def resident_bytes() -> int:
    """This process's resident memory now (``/proc/self/statm``; its peak where that is not
    readable)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
        return pages * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
