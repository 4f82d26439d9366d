"""Deep Q-learning of many runs in one process (SPEC §1): independent learners, VDN, QMIX and
shared networks (`train.learner`)."""

from sosrl.trainers.loop import TrainResult, train

__all__ = ["TrainResult", "train"]
