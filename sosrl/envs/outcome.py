"""How an episode ended, shared by both tasks (SPEC §2 and §3, "Episode end")."""

from __future__ import annotations

from enum import IntEnum

import torch


class Outcome(IntEnum):
    """Episode outcome codes as stored in ``("info", "outcome")``.

    ``RUNNING`` marks a step that did not end the episode. ``SUCCESS`` is box-pushing's goal line
    and self-assembly's target contact; ``COLLISION`` is a wall or obstacle contact;
    ``TIME_LIMIT`` is truncation at ``max_steps`` (not a termination).
    """

    RUNNING = 0
    SUCCESS = 1
    COLLISION = 2
    TIME_LIMIT = 3


def outcome_codes(
    success: torch.Tensor, collided: torch.Tensor, truncated: torch.Tensor
) -> torch.Tensor:
    """:class:`Outcome` codes ``[E]`` (long) from the step's flags; a collision wins a tie."""
    outcome = torch.where(truncated, int(Outcome.TIME_LIMIT), int(Outcome.RUNNING))
    outcome = torch.where(success, int(Outcome.SUCCESS), outcome)
    return torch.where(collided, int(Outcome.COLLISION), outcome).long()
