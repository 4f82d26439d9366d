"""Recorded episodes of a trained team: one frame per step (SPEC §4).

:func:`record` plays episodes of one run's networks with the deployment rule of the evaluation
(greedy, each agent acting at random with probability ``noise``; a test team of another size
draws its agents from the run's networks, as the transfer test does) in a world of its own,
and draws every step with the env's renderer (the same drawing as ``sosrl render``). The
frames become a file in :mod:`sosrl.viewing.animation`, a TensorBoard video in
:mod:`sosrl.viewing.video`, or a window in :mod:`sosrl.viewing.window`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
import torch

from sosrl.envs.registry import make_env
from sosrl.envs.step import Outcome
from sosrl.experiment import ExperimentConfig, episode_env
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.rollouts.deployment import draw_teams
from sosrl.rollouts.episode import play


@dataclass
class Recording:
    """The frames ``[H, W, 3]`` of each episode (with the sensor's sectors lit, and without),
    what each step gave, and how each episode ended."""

    episodes: list[list[np.ndarray]]
    outcomes: list[str]
    lengths: list[int]
    plain: list[list[np.ndarray]] = field(default_factory=list)
    """The same frames without the lit sectors."""
    notes: list[list[list[str]]] = field(default_factory=list)
    """Per episode and frame: lines of text (step, reward terms, outcome, each agent's push)."""

    @property
    def frames(self) -> list[np.ndarray]:
        return [f for episode in self.episodes for f in episode]


def team_of(
    networks: BatchedDuelingQNet, run: int, n_agents: int, generator: torch.Generator
) -> BatchedDuelingQNet:
    """A team of ``n_agents`` from run ``run``'s networks, ``1 × n_agents``: the run's own
    agents when the size is the trained one, else agents drawn from them (SPEC §4)."""
    trained = networks.n_agents
    if n_agents == trained:
        local = torch.arange(trained)[None]
    else:
        local = draw_teams(trained, n_agents, 1, generator)
    return networks.select(run * trained + local)


def record(
    cfg: ExperimentConfig,
    networks: BatchedDuelingQNet,
    run: int,
    n_agents: int,
    episodes: int,
    noise: float = 0.0,
    seed: int = 0,
    scale: float = 1.0,
    max_steps: int = 0,
) -> Recording:
    """Play ``episodes`` episodes of run ``run``'s team of ``n_agents`` and draw each step;
    each ends at the team's episode limit, or at ``max_steps`` env steps where that is not 0
    (the greedy test's cap, ``train.greedy_max_steps``)."""
    gen = torch.Generator().manual_seed(seed)
    env_cfg = episode_env(cfg, n_agents)
    if max_steps:
        env_cfg = dataclasses.replace(env_cfg, max_steps=max_steps)
    out = Recording([], [], [])
    for e in range(episodes):
        team = team_of(networks, run, n_agents, gen)
        env = make_env(cfg.task, 1, n_agents, env_cfg, seed=seed + e)
        frames: list[np.ndarray] = []
        plain: list[np.ndarray] = []
        notes: list[list[str]] = []

        def draw(env, step: int, td, e: int = e, frames=frames, plain=plain, notes=notes) -> None:
            caption = f"run {run}, N = {n_agents}, p = {noise:g}: episode {e + 1}, step {step}"
            frames.append(env.render(0, scale=scale, caption=caption))
            plain.append(env.render(0, scale=scale, caption=caption, sectors=False))
            notes.append(_notes(td, step))

        result = play(env, team, env_cfg.max_steps, noise, gen, on_step=draw)
        out.episodes.append(frames)
        out.plain.append(plain)
        out.notes.append(notes)
        out.outcomes.append(Outcome(int(result.outcome[0])).name.lower())
        out.lengths.append(int(result.length[0]))
    return out


PUSHES = ("1", "2", "3", "4", "5", "6")
"""The push regions' names (SPEC §2 table: action k is region k + 1)."""


def _notes(td, step: int) -> list[str]:
    """The overlay's lines for one step's data (world 0)."""
    info = td.get("info")
    terms = [
        f"{k.removeprefix('reward_')} {float(info.get(k)[0]):+.2f}"
        for k in info.keys()
        if isinstance(k, str) and k.startswith("reward_")
    ]
    outcome = Outcome(int(info.get("outcome")[0])).name.lower()
    region = td.get(("agents", "region"), None) if step else None
    pushes = "" if region is None else " ".join(PUSHES[int(r)] for r in region[0])
    return [
        f"step {step}" + (f"   {outcome}" if outcome != "running" else ""),
        "   ".join(terms) if step else "start",
        f"pushes (region per agent): {pushes}" if pushes else "",
    ]
