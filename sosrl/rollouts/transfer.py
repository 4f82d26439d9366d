"""Noise-injected tests across team sizes (SPEC §4, "Scalability / robustness").

Networks trained with ``#Tr`` agents are deployed as teams of ``#Ts`` agents (see
:mod:`~sosrl.rollouts.deployment`) and tested at a noise level p. For each network set (one
trained run) ``episodes`` test episodes are played, each with its own draw of the team; all
episodes of all sets run as one batched env. A set's score is the mean episode score (box-pushing:
% of successful episodes); the result is the mean ± SEM over sets.

Which runs are the sets: :func:`network_sets` (SPEC §4: drawn from the runs whose greedy test
succeeded), or :func:`best_runs`, the authors' choice: the runs of the highest transfer scores.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, replace
from typing import Any

import torch

from sosrl.envs.registry import get_task, make_env
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.rollouts.deployment import draw_teams
from sosrl.rollouts.episode import EpisodeResult, play
from sosrl.statistics import standard_error

MAX_DEPLOYED_PARAMETERS = 64_000_000
"""Copied weights per batch of worlds; more sets are split into several batches."""


@dataclass
class TransferResult:
    """Scores of one (#Tr, #Ts, p) setting."""

    task: str
    trained: int
    tested: int
    noise: float
    episodes: int
    runs: list[int]
    """The network sets: indices of the trained runs used."""
    set_scores: list[float]
    """Mean episode score of each set, 0–100."""

    @property
    def mean(self) -> float:
        return float(torch.tensor(self.set_scores).mean()) if self.set_scores else float("nan")

    @property
    def sem(self) -> float:
        return standard_error(self.set_scores)

    def row(self) -> dict[str, Any]:
        """A table row: the setting, mean, SEM and counts."""
        d = asdict(self)
        d.pop("set_scores")
        d["runs"] = " ".join(map(str, self.runs))
        return {**d, "sets": len(self.runs), "score_mean": self.mean, "score_sem": self.sem}

    def subset(self, runs: Sequence[int]) -> TransferResult:
        """The same setting with only the sets of ``runs`` (each one of :attr:`runs`), in the
        order given."""
        score = dict(zip(self.runs, self.set_scores, strict=True))
        missing = [r for r in runs if r not in score]
        if missing:
            raise ValueError(f"runs {missing} were not tested (tested: {self.runs})")
        return replace(self, runs=list(runs), set_scores=[score[r] for r in runs])


def sets_per_batch_for(networks: BatchedDuelingQNet, n_test: int, episodes: int) -> int:
    """How many network sets to play at once so that the deployed (copied) weights stay under
    :data:`MAX_DEPLOYED_PARAMETERS`: each world holds ``n_test`` networks."""
    per_network = sum(p[0].numel() for p in networks.parameters())  # p[0]: one network's share
    return max(1, MAX_DEPLOYED_PARAMETERS // (n_test * per_network * episodes))


def network_sets(
    task: str, greedy_success: torch.Tensor, limit: int, generator: torch.Generator
) -> list[int]:
    """The runs whose networks are tested: box-pushing draws up to ``limit`` of the runs whose
    greedy test succeeded, self-assembly takes every run (up to ``limit``)."""
    runs = torch.arange(len(greedy_success))
    if get_task(task).transfer_from_successful:
        runs = runs[greedy_success.bool()]
    if len(runs) > limit:
        runs = runs[torch.randperm(len(runs), generator=generator)[:limit]].sort().values
    return runs.tolist()


def best_runs(scores: torch.Tensor | Sequence[Sequence[float]], k: int) -> list[int]:
    """The ``k`` columns of ``scores`` ``[levels, R]`` (each run's score at each noise level, in
    the order the levels are listed) that rank highest, in ascending order.

    Runs rank by their score at the first level, descending; ties by the later levels in
    order, then by the lower index (the authors' lexicographic sort, made deterministic).
    ``k`` larger than R keeps every run. The rule ranks on the very scores that are then
    reported, so their mean over the kept runs is biased upwards (see docs/evaluation.md).
    """
    table = torch.as_tensor(scores, dtype=torch.float64)
    if table.ndim != 2 or table.shape[0] < 1:
        raise ValueError(f"scores must be [levels >= 1, runs], got shape {tuple(table.shape)}")
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    if torch.isnan(table).any():
        raise ValueError("scores hold NaN, which does not rank")
    columns = table.T.tolist()  # [R][levels]
    order = sorted(range(len(columns)), key=lambda r: (*(-x for x in columns[r]), r))
    return sorted(order[:k])


@dataclass(frozen=True)
class TransferBatch:
    """One batch of a transfer test, played as one batched env: the network sets ``first …
    stop − 1`` of the tested runs, ``episodes`` worlds each, teams of ``n_test`` agents at
    noise ``noise`` under ``env_config``, played for at most ``max_steps`` steps."""

    noise: float
    n_test: int
    env_config: Any
    max_steps: int
    first: int
    stop: int
    episodes: int

    @property
    def worlds(self) -> int:
        return (self.stop - self.first) * self.episodes

    @property
    def setting(self) -> tuple[float, int]:
        return self.noise, self.n_test


def setting_batches(
    env_config: Any,
    max_steps: int,
    networks: BatchedDuelingQNet,
    sets: int,
    n_test: int,
    episodes: int,
    noise: float,
) -> list[TransferBatch]:
    """The batches one setting's ``sets`` network sets are played in, in order: as many sets
    a batch as :func:`sets_per_batch_for` allows."""
    if episodes < 1 or n_test < 1:
        raise ValueError(f"episodes and n_test must be >= 1, got {episodes}, {n_test}")
    per_batch = sets_per_batch_for(networks, n_test, episodes)
    return [
        TransferBatch(
            float(noise),
            n_test,
            env_config,
            max_steps,
            start,
            min(start + per_batch, sets),
            episodes,
        )
        for start in range(0, sets, per_batch)
    ]


@torch.no_grad()
def play_batches(
    task: str,
    networks: BatchedDuelingQNet,
    runs: Sequence[int],
    batches: Sequence[TransferBatch],
    seed: int = 0,
    device: str = "cpu",
) -> list[float]:
    """Play one setting's ``batches`` (of :func:`setting_batches`, for the sets ``runs``) and
    return each set's mean episode score: each episode draws its team
    (:func:`~sosrl.rollouts.deployment.draw_teams`), every draw from ``seed`` alone."""
    gen = torch.Generator().manual_seed(seed)
    score = get_task(task).score
    scores: list[float] = []
    for batch in batches:
        result = play_batch(task, networks, runs, batch, gen, device)
        sets = batch.stop - batch.first
        scores += score(result).reshape(sets, batch.episodes).mean(dim=1).tolist()
    return scores


def play_batch(
    task: str,
    networks: BatchedDuelingQNet,
    runs: Sequence[int],
    batch: TransferBatch,
    generator: torch.Generator,
    device: str = "cpu",
) -> EpisodeResult:
    """Play one ``batch`` of the sets ``runs``: every episode ``[W]`` of it, each with its own
    draw of the team (:func:`~sosrl.rollouts.deployment.draw_teams`): the teams, the env's
    seed and the noise drawn from ``generator``, in that order."""
    trained = networks.n_agents
    chunk = torch.tensor(list(runs[batch.first : batch.stop]))
    local = draw_teams(trained, batch.n_test, batch.worlds, generator)  # [W, #Ts] within a set
    run_of_world = chunk.repeat_interleave(batch.episodes)[:, None]
    team = networks.select(run_of_world * trained + local)
    env = make_env(
        task,
        batch.worlds,
        batch.n_test,
        batch.env_config,
        device=device,
        seed=int(torch.randint(2**31, (1,), generator=generator)),
    )
    return play(env, team.to(device), batch.max_steps, batch.noise, generator)


def transfer_test(
    task: str,
    env_config: Any,
    networks: BatchedDuelingQNet,
    runs: Sequence[int],
    n_test: int,
    episodes: int,
    noise: float,
    max_steps: int,
    seed: int = 0,
    device: str = "cpu",
) -> TransferResult:
    """Test teams of ``n_test`` agents drawn from the networks of ``runs`` (SPEC §4).

    Args:
        networks: trained networks, ``R × #Tr`` (the run directory's ``networks.pt``).
        runs: which runs' network sets to test.
        n_test: #Ts, agents per test team.
        episodes: test episodes per set; each draws its own team.
        noise: p, the probability of a random action per agent and step.
        max_steps: the step cap of an episode.
    """
    batches = setting_batches(env_config, max_steps, networks, len(runs), n_test, episodes, noise)
    scores = play_batches(task, networks, runs, batches, seed, device)
    trained = networks.n_agents
    return TransferResult(task, trained, n_test, float(noise), episodes, list(runs), scores)
