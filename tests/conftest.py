import os

import pytest
import torch

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

from sosrl.envs.box_pushing import BoxPushingConfig, BoxPushingEnv
from sosrl.envs.box_pushing.dynamics import BoxPushingParams


@pytest.fixture(autouse=True)
def _one_thread():
    # Two-core CI machines: one intra-op thread keeps the suite's timing steady.
    torch.set_num_threads(1)


def params64(cfg: BoxPushingConfig | None = None) -> BoxPushingParams:
    """Box-pushing constants in float64, for hand-computed checks."""
    return BoxPushingParams.from_config(cfg or BoxPushingConfig(), "cpu", torch.float64)


def make_env(num_envs=1, n_agents=1, **cfg) -> BoxPushingEnv:
    return BoxPushingEnv(num_envs, n_agents, BoxPushingConfig(**cfg), dtype=torch.float64, seed=0)


def pose(x, y, deg):
    import math

    return torch.tensor([[x, y, math.radians(deg)]], dtype=torch.float64)
