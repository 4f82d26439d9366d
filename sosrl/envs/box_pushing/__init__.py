"""Box-pushing (SPEC §2): N agents push a long box past an obstacle to a goal line."""

from sosrl.envs.box_pushing.config import BoxPushingConfig
from sosrl.envs.box_pushing.env import BoxPushingEnv

__all__ = ["BoxPushingConfig", "BoxPushingEnv"]
