"""What several test modules share: small builders and the easy layout (import from here, not
from ``conftest``)."""

import math
import shutil

import pytest
import torch

from sosrl.cli import main
from sosrl.envs.box_pushing import BoxPushingConfig, BoxPushingEnv
from sosrl.envs.box_pushing.dynamics import BoxPushingParams

EASY_LAYOUT = [
    "n_agents=2",
    "env.obstacles=[]",
    "env.box_start=[130, 240, 0]",
    "env.goal=[330, 240]",
    "env.goal_line_x=330",
    "env.max_steps=60",
    "train.eps_end=0.05",
    "train.eps_steps=3000",
    "train.log_every=100",
]
"""No obstacle and the goal line 87.5 px away: a team of two learns it in ~150 episodes."""
EASY_STUDY_LAYOUT = {
    "env.obstacles": [],
    "env.box_start": [130, 240, 0],
    "env.goal": [330, 240],
    "env.goal_line_x": 330,
    "env.max_steps": 60,
    "train.eps_end": 0.05,
}
"""The easy layout as a study's overrides (its cells add their runs, episodes, ε)."""

needs_compiler = pytest.mark.skipif(
    shutil.which("c++") is None and shutil.which("g++") is None,
    reason="torch.compile on a CPU needs a C++ compiler (TorchInductor); none is on PATH",
)
"""For tests that compile: they skip, with the reason, on a machine without a C++ compiler."""


def params64(cfg: BoxPushingConfig | None = None) -> BoxPushingParams:
    """Box-pushing constants in float64, for hand-computed checks."""
    return BoxPushingParams.from_config(cfg or BoxPushingConfig(), "cpu", torch.float64)


def make_env(num_envs=1, n_agents=1, **cfg) -> BoxPushingEnv:
    """Box-pushing worlds in float64 with the given config values, seeded."""
    return BoxPushingEnv(num_envs, n_agents, BoxPushingConfig(**cfg), dtype=torch.float64, seed=0)


def pose(x, y, deg):
    """One pose ``[1, 3]`` (float64) from degrees."""
    return torch.tensor([[x, y, math.radians(deg)]], dtype=torch.float64)


def assert_packed_as_alone(argv: list[str], key: str, values: tuple, folder) -> list:
    """Train ``argv`` (a ``sosrl train`` command line writing into ``folder``) with ``key`` set
    to the list ``values`` (one packed training) and with each value alone; assert that every
    cell's networks, episodes and summary are byte-identical both ways. Returns the run
    directories of the trainings alone."""
    listed = ",".join(str(v) for v in values)
    assert main([*argv, f"{key}=[{listed}]", "train.name=packed"]) == 0
    alone = []
    for i, value in enumerate(values):
        assert main([*argv, f"{key}={value}", f"train.name=alone{i}"]) == 0
        packed, single = folder / "packed" / f"{key}={value}", folder / f"alone{i}"
        for name in ("episodes.npz", "networks.pt", "summary.json"):
            assert (packed / name).read_bytes() == (single / name).read_bytes(), (value, name)
        alone.append(single)
    return alone


def assert_same_training(a, b) -> None:
    """Two trainings' results (``TrainResult``) are the same to the bit: final networks,
    every episode record, the greedy test, the env steps and the hooks' values."""
    for x, y in zip(a.networks.parameters(), b.networks.parameters(), strict=True):
        assert torch.equal(x, y)
    for name in ("returns", "lengths", "outcomes", "count"):
        assert torch.equal(getattr(a.episodes, name), getattr(b.episodes, name)), name
    for name, values in a.episodes.terms.items():
        assert torch.equal(values, b.episodes.terms[name]), name
    assert torch.equal(a.greedy.outcome, b.greedy.outcome)
    assert torch.equal(a.greedy.returns, b.greedy.returns)
    assert a.env_steps == b.env_steps
    assert a.evaluations == b.evaluations
