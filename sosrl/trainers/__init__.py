"""Independent deep Q-learning of many runs in one process (SPEC §1)."""

from sosrl.trainers.iql import TrainResult, train

__all__ = ["TrainResult", "train"]
