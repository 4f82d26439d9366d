"""ε-greedy exploration with a random stream per run (SPEC §1): TorchRL's ``EGreedyModule``,
drawing from :mod:`sosrl.streams` instead of the global generator.

Every agent of every run explores on its own: at each call, with probability ε, it takes a
uniform random action instead of the greedy one, ε annealed linearly by ``step()`` exactly as
``EGreedyModule`` anneals it. The draws of run ``r`` are a function of that run's seed, the
agent and the number of calls so far, so they are the same whatever other runs share the
tensors (a training of R = 3 and one of R = 5 explore alike in their first three runs) and on
any device; a checkpoint keeps the count of calls (``state_dict``), no generator state.

A trainer whose collector calls the policy several env steps ahead of the trainer's own step
(:mod:`sosrl.trainers.batches`) cannot anneal ε between those calls, so the module can anneal
itself: with ``anneal_after=n``, every call past the ``n``-th anneals ε by one step after its
draws, which is the trainer's schedule (SPEC §1: ε anneals after every env step past
``train.learning_starts``) whatever the collector's batch.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from tensordict import NestedKey, TensorDictBase
from torchrl.data import Categorical, Composite
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import EGreedyModule

from sosrl.streams import Stream


class PerRunEGreedyModule(EGreedyModule):
    """``EGreedyModule`` over actions ``[R, ...]`` whose leading dimension is the runs, each
    run drawing from its own stream.

    Args:
        spec: the action spec (a ``Composite`` holding ``action_key``, as the env's
            ``full_action_spec``); the action must be ``Categorical``.
        eps_init, eps_end, annealing_num_steps: the linear schedule of ε, as
            ``EGreedyModule``'s (``step(frames)`` anneals it).
        seeds: one seed per run, ``[R]``.
        action_key: where the greedy action is read and the explored one written.
        anneal_after: when given, each call past this many anneals ε by one step after it
            draws (``step(1)``); None (the default): ε moves only when ``step()`` is called.

    Example:
        >>> explore = PerRunEGreedyModule(env.full_action_spec, 1.0, 0.005, 100_000,
        ...                               seeds=run_seeds(0, 8), action_key=("agents", "action"))
        >>> policy = TensorDictSequential(q_actor(net, env.full_action_spec), explore)
    """

    def __init__(
        self,
        spec: Composite,
        eps_init: float = 1.0,
        eps_end: float = 0.1,
        annealing_num_steps: int = 1000,
        *,
        seeds: Sequence[int],
        action_key: NestedKey = "action",
        anneal_after: int | None = None,
    ):
        # ε's buffers where the actions are: a collector on that device acts with this very
        # module, where it would act with a copy (its own ε, its own count of calls) of a
        # module holding a tensor elsewhere.
        super().__init__(
            spec,
            float(eps_init),
            float(eps_end),
            annealing_num_steps,
            action_key=action_key,
            device=spec.device,
        )
        action_spec = spec[action_key] if isinstance(spec, Composite) else spec
        if not isinstance(action_spec, Categorical):
            raise TypeError(f"needs a Categorical action spec, got {type(action_spec).__name__}")
        self.n_actions = int(action_spec.space.n)
        self.seeds = [int(s) for s in seeds]
        self.calls = 0
        """Calls so far: the counter of every run's stream."""
        self.anneal_after = anneal_after
        self._stream: Stream | None = None

    def _stream_for(self, action: torch.Tensor) -> Stream:
        runs, per_run = action.shape[0], math.prod(action.shape[1:])
        if runs != len(self.seeds):
            raise ValueError(f"actions of {runs} runs for {len(self.seeds)} seeds")
        stream = self._stream
        if stream is None or stream.lanes != 2 * per_run or stream.keys.device != action.device:
            # Two numbers per agent: whether it explores, and its random action.
            stream = self._stream = Stream("explore", self.seeds, 2 * per_run, action.device)
        return stream

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if exploration_type() not in (ExplorationType.RANDOM, None):
            return tensordict  # deterministic or mode: the greedy action stands
        action = tensordict.get(self.action_key)
        bits = self._stream_for(action).bits(self.calls)  # [R, 2·per_run]
        self.calls += 1
        per_run = bits.shape[1] // 2
        explores = (bits[:, :per_run] >> 8).to(torch.float32) * (1.0 / (1 << 24)) < self.eps
        if self.anneal_after is not None and self.calls > self.anneal_after:
            self.step(1)  # for the next call: this one has drawn with ε as it was
        random = bits[:, per_run:] % self.n_actions
        chosen = torch.where(explores.reshape(action.shape), random.reshape(action.shape), action)
        tensordict.set(self.action_key, chosen.to(action.dtype))
        return tensordict

    def get_extra_state(self) -> dict[str, Any]:
        return {"calls": self.calls}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        self.calls = int(state["calls"])
