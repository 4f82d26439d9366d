"""Test episodes of trained teams (SPEC §4), below the trainer: greedy and noise-injected
episodes (:mod:`~sosrl.rollouts.episode`), the deployment rule that draws a test team from a
trained one (:mod:`~sosrl.rollouts.deployment`), transfer tests across team sizes
(:mod:`~sosrl.rollouts.transfer`), and the tests of SPEC §4 read from a training's config
(:mod:`~sosrl.rollouts.protocol`), which the trainer's hooks and a run's evaluation share.

Example:
    >>> result = play(env, networks, max_steps=500, noise=0.1, generator=gen)  # doctest: +SKIP
    >>> result.success.float().mean()  # doctest: +SKIP
"""

from sosrl.rollouts.deployment import draw_teams
from sosrl.rollouts.episode import EpisodeResult, greedy_test, play
from sosrl.rollouts.protocol import (
    cpu_copy,
    greedy_batch,
    greedy_test_of,
    transfer_batches,
    transfer_env,
    transfer_tests,
)
from sosrl.rollouts.transfer import (
    TransferBatch,
    TransferResult,
    best_runs,
    network_sets,
    transfer_test,
)

__all__ = [
    "EpisodeResult",
    "TransferBatch",
    "TransferResult",
    "best_runs",
    "cpu_copy",
    "draw_teams",
    "greedy_batch",
    "greedy_test",
    "greedy_test_of",
    "network_sets",
    "play",
    "transfer_batches",
    "transfer_env",
    "transfer_test",
    "transfer_tests",
]
