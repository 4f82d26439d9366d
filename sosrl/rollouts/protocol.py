"""The tests of SPEC §4 played on a training's networks, read from its config: the greedy test
(quality of knowledge) and noise-injected transfer tests to chosen team sizes.

The trainer's evaluation hooks (:mod:`sosrl.trainers.hooks`) and a finished run's evaluation
(:mod:`sosrl.rundir.evaluate`) both go through these functions, so a test played while
training and one played afterwards on the same networks, seed and settings are the same test.

Example:
    >>> result = greedy_test_of(cfg, networks, seed=0)  # doctest: +SKIP
    >>> gen = torch.Generator().manual_seed(0)
    >>> runs = network_sets(cfg.task, result.success, 10, gen)  # doctest: +SKIP
    >>> [r.mean for r in transfer_tests(cfg, networks, runs, [2, 4], [0.1], 20)]  # doctest: +SKIP
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Iterator, Sequence
from typing import Any

import torch

from sosrl.envs.registry import make_env
from sosrl.experiment import ExperimentConfig, episode_env, greedy_env
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.rollouts.episode import EpisodeResult, greedy_test
from sosrl.rollouts.transfer import TransferBatch, TransferResult, play_batches, setting_batches


def greedy_test_of(
    cfg: ExperimentConfig, networks: BatchedDuelingQNet, seed: int, device: str = "cpu"
) -> EpisodeResult:
    """The greedy test (SPEC §4) of ``networks`` (``R × N``, on ``device``): one episode of
    each run's team in a world of its own, the worlds' start seeded by ``seed``, its time limit
    ``train.greedy_max_steps`` env steps where that is set (:func:`greedy_env`)."""
    batch = greedy_batch(cfg)
    env = make_env(cfg.task, batch.worlds, batch.n_test, batch.env_config, device=device, seed=seed)
    return greedy_test(env, networks, batch.max_steps)


def greedy_batch(cfg: ExperimentConfig) -> TransferBatch:
    """The greedy test of ``cfg``'s runs as one batch: a world a run, each run's own team, no
    noise, the time limit of :func:`greedy_env`."""
    env_cfg = greedy_env(cfg)
    return TransferBatch(0.0, cfg.n_agents, env_cfg, env_cfg.max_steps, 0, cfg.train.runs, 1)


def cpu_copy(net: BatchedDuelingQNet) -> BatchedDuelingQNet:
    """A CPU copy of ``net``: ``Module.to`` moves in place, and the trainer's networks must stay
    where they are (the loss and the optimizer hold the same tensors)."""
    return net.select(torch.arange(net.n_networks).reshape(net.n_runs, net.n_agents)).cpu()


def transfer_env(cfg: ExperimentConfig, n_test: int, max_steps: int = 0) -> Any:
    """The env config of a transfer test of ``n_test`` agents: the trained team's episode
    limit for that team (:func:`~sosrl.experiment.episode_env`), or ``max_steps`` env steps
    where it is > 0 (the authors' noise test: 201)."""
    env_cfg = episode_env(cfg, n_test)  # the time limit of a team of n_test
    return dataclasses.replace(env_cfg, max_steps=max_steps) if max_steps else env_cfg


def transfer_batches(
    cfg: ExperimentConfig,
    networks: BatchedDuelingQNet,
    sets: int,
    team_sizes: Sequence[int],
    noise: Sequence[float],
    episodes: int,
    max_steps: int = 0,
) -> Iterator[TransferBatch]:
    """Every batch of the transfer tests of ``sets`` network sets of ``networks`` at every
    noise level and test team size, noise levels outer, in the order :func:`transfer_tests`
    plays them (and ``sosrl study --estimate`` prices them)."""
    for p in noise:
        for n_test in team_sizes:
            env_cfg = transfer_env(cfg, n_test, max_steps)
            steps = env_cfg.max_steps
            yield from setting_batches(env_cfg, steps, networks, sets, n_test, episodes, p)


def transfer_tests(
    cfg: ExperimentConfig,
    networks: BatchedDuelingQNet,
    runs: Sequence[int],
    team_sizes: Sequence[int],
    noise: Sequence[float],
    episodes: int,
    max_steps: int = 0,
    seed: int = 0,
    device: str = "cpu",
) -> Iterator[TransferResult]:
    """The transfer test (SPEC §4) of the network sets ``runs`` of ``networks`` (``R × #Tr``)
    at every noise level and test team size, noise levels outer; each result is yielded as
    soon as it is played. Every setting draws from ``seed`` alone, so a setting's result does
    not depend on which other settings are played beside it."""
    if not runs:  # no set to play: every setting's result holds none
        for p in noise:
            for n_test in team_sizes:
                yield TransferResult(cfg.task, networks.n_agents, n_test, p, episodes, [], [])
        return
    batches = transfer_batches(cfg, networks, len(runs), team_sizes, noise, episodes, max_steps)
    for (p, n_test), setting in itertools.groupby(batches, key=lambda b: b.setting):
        scores = play_batches(cfg.task, networks, runs, list(setting), seed, device)
        yield TransferResult(cfg.task, networks.n_agents, n_test, p, episodes, list(runs), scores)
