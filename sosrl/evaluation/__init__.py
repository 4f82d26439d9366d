"""Judging trained teams (SPEC §4)."""

from sosrl.evaluation.greedy import GreedyResult, greedy_test

__all__ = ["GreedyResult", "greedy_test"]
