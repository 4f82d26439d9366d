"""A test batch priced from the episode lengths of another scale's trained networks.

A batch of the tests plays its ``W`` worlds until its slowest episode ends, and once at most
half of the worlds it steps are still open it steps only those
(:func:`~sosrl.rollouts.episode.play`). What it costs therefore rests on how long its episodes
last, which only trained networks can say: without them the estimate prices every world to the
step cap, an upper bound (3–6× what the paper study's tests took, docs/studies.md, "Wall
time").

Where the same cell has been trained at another scale of the study (the scale
:func:`~sosrl.studies.estimate.spread.smaller_scale_log` picks: the one whose runs played the
most episodes), its networks play a sample of each setting (:func:`sample_lengths`: about
:data:`SAMPLE_WORLDS` worlds of the same team size, noise, layout and step cap, spread over
that scale's runs, however the setting's sets are split into batches), and each batch is priced
as ``W`` worlds whose episodes last the sample's lengths, drawn by their quantiles, stepped as
:func:`~sosrl.rollouts.episode.play` steps them (:func:`stepped_worlds`): each step at the
cost of the worlds it steps, linear between one world's and ``W``'s, both timed
(:func:`~sosrl.studies.estimate.spread.per_step_at`). Left out: ``play`` draws a noisy test's
random actions for all ``W`` worlds at every step, also once it steps fewer.

The other scale's networks, usually a smaller scale's, are trained otherwise than the ones the
tests will play, so their episodes may be longer (more time-outs) or shorter (earlier
collisions): an extrapolation, not a bound.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from sosrl.errors import InputError
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.rollouts.episode import COMPACT_FROM
from sosrl.rollouts.transfer import TransferBatch, play_batch
from sosrl.rundir.layout import CONFIG, NETWORKS
from sosrl.rundir.read import read_networks, read_run_config
from sosrl.studies.estimate.spread import at_runs, per_step_at, smaller_scale_log

SAMPLE_WORLDS = 128
"""Worlds a setting's sample plays (its sets × episodes a set, at least this many)."""

SAMPLE_SEED = 0
"""The seed of every sample's draws (teams, env, noise)."""


def smaller_scale_networks(
    study_dir: Path, cell_id: str, like: BatchedDuelingQNet
) -> tuple[BatchedDuelingQNet, Path] | None:
    """The trained networks of the cell ``cell_id`` at the smaller scale whose episode log
    prices its training (:func:`~sosrl.studies.estimate.spread.smaller_scale_log`), and that
    cell's directory; None where there is none, its networks cannot be read, or they differ
    from ``like`` (networks of this scale's cell) in agents, inputs, widths or actions."""
    log = smaller_scale_log(study_dir, cell_id)
    if log is None:
        return None
    cell = log.parent
    try:
        networks = read_networks(cell / NETWORKS, read_run_config(cell / CONFIG))
    except InputError:  # no networks, or not what its config makes: the bound stands
        return None
    sizes = ("n_agents", "in_features", "hidden", "n_actions")
    if any(getattr(networks, k) != getattr(like, k) for k in sizes):
        return None  # another layout or network: its episodes say nothing of these tests
    return networks, cell


def sample_of(batch: TransferBatch, runs: int) -> TransferBatch:
    """The sample of ``batch``'s setting that ``runs`` trained runs play: each run a set (up
    to :data:`SAMPLE_WORLDS` of them), each set enough episodes for :data:`SAMPLE_WORLDS`
    worlds in all; the same for every batch of the setting."""
    sets = max(1, min(runs, SAMPLE_WORLDS))
    return replace(batch, first=0, stop=sets, episodes=math.ceil(SAMPLE_WORLDS / sets))


def sample_lengths(task: str, networks: BatchedDuelingQNet, batch: TransferBatch) -> np.ndarray:
    """The episode lengths ``[S]`` of ``networks`` playing the sample of ``batch``'s setting
    (:func:`sample_of`), as the tests play it (:func:`~sosrl.rollouts.transfer.play_batch`)."""
    sample = sample_of(batch, networks.n_runs)
    generator = torch.Generator().manual_seed(SAMPLE_SEED)
    result = play_batch(task, networks, range(networks.n_runs), sample, generator)
    return result.length.numpy()


def stepped_worlds(
    lengths: np.ndarray, worlds: int, compacts: bool = True
) -> list[tuple[int, int]]:
    """``[(steps, worlds stepped)]``, stretch by stretch, of a batch of ``worlds`` worlds whose
    episodes last ``lengths`` (``[S]``, drawn as ``worlds`` by their quantiles,
    :func:`~sosrl.studies.estimate.spread.at_runs`), stepped as
    :func:`~sosrl.rollouts.episode.play` steps them: all until at most half of those stepped
    are open (an env of at least :data:`~sosrl.rollouts.episode.COMPACT_FROM` worlds), then
    the open ones, and so on until the last episode ends; every world to the end where the
    env's worlds cannot be copied (``compacts`` False: pymunk's)."""
    ends = at_runs(np.asarray(lengths, dtype=np.float64), worlds)  # sorted
    if not compacts:
        return [(int(ends[-1]), worlds)]
    out: list[tuple[int, int]] = []
    width = worlds
    for step in range(1, int(ends[-1]) + 1):
        if out and out[-1][1] == width:
            out[-1] = (out[-1][0] + 1, width)
        else:
            out.append((1, width))
        still = worlds - int(np.searchsorted(ends, step, side="right"))  # episodes past `step`
        if width >= COMPACT_FROM and 2 * still <= width:
            width = still
    return out


def stepping_seconds(stretches: list[tuple[int, int]], at_full: float, at_one: float) -> float:
    """Seconds of the ``stretches`` of :func:`stepped_worlds` (the first one stepping every world),
    a step of ``w`` worlds linear between one world's ``at_one`` and all worlds' ``at_full``."""
    full = stretches[0][1] if stretches else 1
    return sum(n * per_step_at(w, full, at_full, at_one) for n, w in stretches)
