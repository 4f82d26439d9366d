"""The collector's batches of ``k`` env steps, applied one env step at a time.

Between two updates nothing that acting reads changes: with an update after every
``train.learn_every``-th env step (SPEC §1; the authors' schedule: every 5th), the networks the
policy acts with are the same for the ``learn_every`` env steps from one update to the next. So
the trainer's ``Collector`` may collect those steps in one batch ``[R, k]``, ``k =
learn_every``, instead of one batch ``[R, 1]`` an env step: the collector's own work per batch
(stacking the steps, its post-processing), the replay write and the episode log's reading of
the batch are then paid once for ``k`` steps (docs/performance.md, "Collecting the steps
between two updates at once").

Everything else still happens one env step at a time, in the same order
(:func:`~sosrl.trainers.loop.iteration`): the step count, the episode log, the env-step budget,
the final networks of runs that end, the evaluation hooks, the update after the batch's last
step, the target copies. ε anneals in the exploration module itself, after each of its calls
(``anneal_after``), since the collector calls it ``k`` steps ahead of the trainer. Training is
therefore the same, to the bit, for any ``k`` (tests/test_collect_batches.py).

Batches start right after an update, so they must not straddle one: ``k`` divides
``learn_every``. A batch is also whole wherever the trainer's state is saved or logged:
checkpoints (every ``train.checkpoint_every`` env steps) and TensorBoard writes (every
``train.log_every``, which log ε). Where ``learn_every`` does not divide those, batches are one
env step (:func:`steps_per_batch`). The finished runs are dropped only between two batches
(:func:`whole`; a look every :data:`~sosrl.trainers.compact.CHECK_EVERY` env steps, which ``k``
divides wherever it divides ``log_every``'s default). Only where a training ends inside a batch
(its last run finished, or ``train.env_steps`` reached, at a step that is not a batch's last)
have its env, ε and memories collected the rest of that batch, up to ``k − 1`` env steps never
applied, in the final checkpoint (which no resume reads further: the training is over).
"""

from __future__ import annotations

from dataclasses import dataclass

from tensordict import TensorDictBase

from sosrl.experiment import TrainConfig
from sosrl.trainers.episodes import StepColumns


def steps_per_batch(tc: TrainConfig) -> int:
    """The env steps a collector batch of a training under ``tc`` holds: ``learn_every``
    where it divides the periods at which the trainer's state is saved or logged (see the
    module docstring), else 1."""
    return tc.learn_every if fits(tc.learn_every, tc) else 1


def fits(k: int, tc: TrainConfig) -> bool:
    """Whether batches of ``k`` env steps are whole at every update, checkpoint and
    TensorBoard write of a training under ``tc``."""
    periods = (tc.learn_every, tc.checkpoint_every, tc.log_every)
    return k >= 1 and all(period % k == 0 for period in periods)  # checkpoint_every 0: none


def whole(collected: Collected | None) -> bool:
    """Whether the trainer stands between two collector batches (or before the first)."""
    return collected is None or collected.done


@dataclass
class Collected:
    """One collector batch ``[R', k]`` and how far the trainer has applied it."""

    batch: TensorDictBase
    columns: StepColumns
    """What the episode log reads of it, read once (``EpisodeLog.columns``)."""
    applied: int = 0
    """Its env steps applied so far."""

    @property
    def steps(self) -> int:
        """``k``: its env steps."""
        return self.batch.shape[-1]

    @property
    def done(self) -> bool:
        """Whether every one of its env steps has been applied."""
        return self.applied >= self.steps
