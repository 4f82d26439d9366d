"""Finished runs dropped from a training: a run that has played its episodes costs nothing more.

A training runs until its slowest run has played its budget (SPEC §4: every run trains for
``train.episodes`` episodes), and at the paper's budget its runs end far apart: the slowest
needs several times the env steps of the median one (docs/performance.md, "The slowest run of a
paper-sized cell"). Stepping a finished run changes nothing of its result — its final networks
were kept when its last budgeted episode ended, and its later episodes are not recorded — so once
no more than ``train.drop_finished`` of the runs stepped are still training,
:func:`compacted` rebuilds the learner for the unfinished ones alone and carries every one of
their rows over: worlds, online and target networks, optimizer moments, memories, exploration
and mini-batch counts, the collector's next input. The episode log, the final networks and the
evaluations keep all runs.

Every random draw of a run is a function of its own seed and a count (:mod:`sosrl.streams`), and
every operation of a step is elementwise over runs or batched per network, so each remaining run
goes on exactly as it would have among all of them: on CPU the result is bit-identical to the
training that steps every run to the end (tests hold it). Compiled (``train.compile``), it is
the same to float rounding only: the kernels TorchInductor generates for fewer runs may sum in
another order (docs/performance.md, "Finished runs dropped").

Which rows of the state are a run's is read from the state itself (:func:`take_runs`): the
learner of ``R'`` runs is built first, and a tensor whose size along one dimension is ``m·R``
in the training and ``m·R'`` in the new learner holds ``m`` rows per run there.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDict

from sosrl.trainers.batches import whole
from sosrl.trainers.checkpoint import learner_state, restore_state
from sosrl.trainers.learner import Learner, build_learner
from sosrl.trainers.pack import can_pack

CHECK_EVERY = 5_000
"""Env steps between two looks at the finished runs. A rebuild costs about as much as a few
thousand env steps (with ``train.compile``, a compilation of some seconds), so a short training
rebuilds at most a few times, while a long one's tail, where one slow run goes on for hundreds
of thousands of steps, starts at most this late. A step count, not a clock: where the drops
come is a function of the training alone."""


def should_drop(learner: Learner) -> bool:
    """Whether the finished runs should be dropped after this step: a multiple of
    :data:`CHECK_EVERY` that ends a collector batch (:mod:`~sosrl.trainers.batches`; every
    multiple, where the batch's steps divide it), some of the runs stepped have finished, some
    have not, and the unfinished are at most ``train.drop_finished`` of those stepped (never
    with ``drop_finished`` 0, nor on the pymunk back-end, whose worlds cannot be moved to
    another env)."""
    share = learner.pack.base.train.drop_finished
    if learner.env_steps % CHECK_EVERY or share <= 0 or not can_pack(learner.pack.base):
        return False
    if not whole(learner.pending):  # the collector's batch is not all applied yet
        return False
    training = int((~learner.log.finished[learner.runs]).sum())
    return 0 < training < len(learner.runs) and training <= share * len(learner.runs)


def compacted(learner: Learner) -> Learner:
    """A learner of ``learner``'s unfinished runs alone, in the state they are in: it trains
    them on as ``learner`` would have (the old one is shut down and must not be used)."""
    keep = (~learner.log.finished[learner.runs]).nonzero().squeeze(-1)  # among the runs stepped
    state = learner_state(learner)
    learner.collector.shutdown()
    if learner.pack.base.train.compile:
        # The new sizes compile afresh, as a training of that many runs would (and not as
        # dynamic-shape kernels that Dynamo makes of a function seen at a second size).
        torch.compiler.reset()
    smaller = build_learner(learner.pack, learner.runs[keep])
    template = learner_state(smaller)
    # What the new learner makes only once it runs, the template cannot show: Adam's moments
    # (shaped like their parameters) and the collector's next input (batched over runs).
    template["optim"] = _moments_like(learner.optim, smaller.optim)
    carrier = TensorDict.from_dict(state["carrier"], batch_size=[len(learner.runs)])
    state["carrier"] = template["carrier"] = carrier[keep].to_dict()
    restore_state(smaller, take_runs(state, template, keep, len(learner.runs)))
    return smaller


def _moments_like(old: torch.optim.Optimizer, new: torch.optim.Optimizer) -> dict[str, Any]:
    """The template of ``new``'s state dict once it has stepped as ``old`` has: an optimizer
    makes its per-parameter state (Adam's moments) at its first step, so a fresh one has none
    to be shaped like; each of ``old``'s tensors shaped like its parameter gets ``new``'s
    parameter's shape."""
    params = [
        (p, q)
        for g, h in zip(old.param_groups, new.param_groups, strict=True)
        for p, q in zip(g["params"], h["params"], strict=True)
    ]
    moments = {}
    for i, (p, q) in enumerate(params):
        if p in old.state:
            moments[i] = {
                k: torch.empty_like(q) if torch.is_tensor(v) and v.shape == p.shape else v
                for k, v in old.state[p].items()
            }
    return {"state": moments, "param_groups": new.state_dict()["param_groups"]}


def take_runs(state: Any, template: Any, keep: torch.Tensor, runs: int) -> Any:
    """``state`` (of a learner stepping ``runs`` runs) cut down to the runs ``keep`` (``[R']``
    indices among them), shaped like ``template`` (the same state of a learner of ``R'`` runs).

    Containers are walked alike. A tensor that has, in exactly one dimension, ``m·runs``
    entries in ``state`` and ``m·R'`` in ``template`` keeps the ``m`` entries of each kept run
    there; a list of ``m·runs`` items against ``m·R'`` likewise, and an int ``m·runs`` against
    ``m·R'`` (a size) becomes ``m·R'``. Anything else is taken from ``state``: what is the same
    in both (the episode log, the final networks) and the counters (0 in the new learner).
    """
    kept = len(keep)
    if isinstance(state, dict):
        return {
            k: take_runs(v, template[k], keep, runs) if k in template else v
            for k, v in state.items()
        }
    if isinstance(state, torch.Tensor):
        axes = [
            d
            for d, (a, b) in enumerate(zip(state.shape, template.shape, strict=True))
            if a != b and a % runs == 0 and b % kept == 0 and a // runs == b // kept
        ]
        if len(axes) > 1:
            raise ValueError(f"a state tensor {tuple(state.shape)} with two run axes")
        if not axes:
            return state
        (axis,) = axes
        per_run = state.shape[axis] // runs
        rows = (keep[:, None] * per_run + torch.arange(per_run)).reshape(-1)
        return state.index_select(axis, rows.to(state.device))
    if isinstance(state, (list, tuple)):
        if len(state) == len(template):
            return type(state)(
                take_runs(v, t, keep, runs) for v, t in zip(state, template, strict=True)
            )
        per_run = len(state) // runs
        if per_run and len(state) == per_run * runs and len(template) == per_run * kept:
            return [state[r * per_run + i] for r in keep.tolist() for i in range(per_run)]
    if _is_count(state) and _is_count(template) and template and state * kept == template * runs:
        return template  # a size of m per run (the replay buffer's batch of m·R')
    return state  # a counter, a string, or what the new learner has not made yet


def _is_count(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)
