"""Evaluation hooks: tests the trainer runs on the current networks while it trains.

A hook is any callable taking a :class:`HookContext` and returning ``{tag: value}``; the trainer
calls its hooks every ``train.eval_every`` episodes (counted by the slowest run) and once at the
end on the final networks, and logs what they return to TensorBoard. The stock hooks compute the
greedy score (SPEC §4 quality of knowledge) and noise-injected transfer scores for chosen team
sizes, so a user watches knowledge quality and transferability evolve. Hooks draw only on their
own generators: turning them on does not change the training.

Example:
    >>> def mean_first_weight(ctx):
    ...     return {"custom/w0": float(ctx.networks.weights[0].mean())}
    >>> result = train(cfg, hooks=[mean_first_weight])  # doctest: +SKIP
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import torch

from sosrl.envs.registry import get_task
from sosrl.experiment import ExperimentConfig
from sosrl.modules.dueling import BatchedDuelingQNet
from sosrl.rollouts.protocol import (
    cpu_copy,
    greedy_batch,
    greedy_test_of,
    transfer_batches,
    transfer_tests,
)
from sosrl.rollouts.transfer import TransferBatch, network_sets


@dataclass
class HookContext:
    """What a hook sees."""

    cfg: ExperimentConfig
    networks: BatchedDuelingQNet
    """The networks to test, ``R × N``: the online ones during training, the final at the end."""
    env_steps: int
    episodes: int
    """Episodes completed by every run."""
    final: bool
    logger: Any = None
    """The cell's TensorBoard writer, for hooks that log more than scalars (None: no log)."""


EvalHook = Callable[[HookContext], dict[str, float]]


class GreedyScoreHook:
    """The greedy test of every run: % of runs that succeed (box-pushing's score)."""

    def __init__(self, seed: int = 0):
        self.seed = seed

    def batches(self, cfg: ExperimentConfig, networks: BatchedDuelingQNet) -> list[TransferBatch]:
        """What a call plays (how ``sosrl study --estimate`` prices it)."""
        return [greedy_batch(cfg)]

    def __call__(self, ctx: HookContext) -> dict[str, float]:
        cfg = ctx.cfg
        result = greedy_test_of(cfg, cpu_copy(ctx.networks), self.seed)
        return {"eval/greedy_score": float(get_task(cfg.task).score(result).mean())}


class TransferHook:
    """Noise-injected transfer scores for ``team_sizes`` (SPEC §4) from the current networks.

    Box-pushing takes its network sets from the runs whose greedy test succeeds now (computed
    here), up to ``sets``; ``episodes`` test episodes per set. Returns ``<prefix>/sets``, the
    number of network sets tested, and ``<prefix>/tsNN`` per team size, left out while no set
    qualifies (``<prefix>`` is ``eval/transfer_p<noise>``).
    """

    def __init__(
        self,
        team_sizes: Sequence[int],
        noise: float = 0.1,
        sets: int = 10,
        episodes: int = 20,
        seed: int = 0,
    ):
        self.team_sizes, self.noise = tuple(team_sizes), noise
        self.sets, self.episodes, self.seed = sets, episodes, seed

    def batches(self, cfg: ExperimentConfig, networks: BatchedDuelingQNet) -> list[TransferBatch]:
        """What a call plays at most (``sets`` sets qualifying): its greedy test, then the
        transfer tests."""
        sets = min(self.sets, cfg.train.runs)
        tests = transfer_batches(cfg, networks, sets, self.team_sizes, [self.noise], self.episodes)
        return [greedy_batch(cfg), *tests]

    def __call__(self, ctx: HookContext) -> dict[str, float]:
        cfg = ctx.cfg
        nets = cpu_copy(ctx.networks)
        success = greedy_test_of(cfg, nets, self.seed).success
        runs = network_sets(cfg.task, success, self.sets, torch.Generator().manual_seed(self.seed))
        prefix = f"eval/transfer_p{self.noise:g}"
        out: dict[str, float] = {f"{prefix}/sets": float(len(runs))}
        if not runs:  # no run's networks qualify yet: nothing is measured, not a score of 0
            return out
        played = transfer_tests(
            cfg, nets, runs, self.team_sizes, [self.noise], self.episodes, seed=self.seed
        )
        out.update({f"{prefix}/ts{r.tested:02d}": r.mean for r in played})
        return out


def stock_hooks(cfg: ExperimentConfig) -> list[EvalHook]:
    """The hooks ``train.eval_*`` asks for (none when ``train.eval_every`` is 0)."""
    tc = cfg.train
    if not tc.eval_every:
        return []
    hooks: list[EvalHook] = [GreedyScoreHook(seed=cfg.seed)]
    if tc.eval_team_sizes:
        hooks.append(
            TransferHook(
                tc.eval_team_sizes, tc.eval_noise, tc.eval_sets, tc.eval_episodes, seed=cfg.seed
            )
        )
    return hooks


def run_hooks(hooks: Sequence[EvalHook], ctx: HookContext) -> dict[str, float]:
    """Call every hook and log what they return at ``ctx.env_steps`` to ``ctx.logger``."""
    values: dict[str, float] = {}
    for hook in hooks:
        values.update(hook(ctx))
    if ctx.logger is not None:
        for tag, value in values.items():
            ctx.logger.add_scalar(tag, value, ctx.env_steps)
    return values
