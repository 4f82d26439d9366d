"""Stock TorchRL policies around :class:`~sosrl.modules.BatchedDuelingQNet`.

The Q-network is wrapped as a ``TensorDictModule`` reading ``("agents", "observation")`` and
followed by TorchRL's ``QValueModule`` (greedy action, its value), i.e. a ``QValueActor``; an
``EGreedyModule`` after it gives the exploring collection policy (SPEC §1: each agent explores
independently with the same linearly annealed ε).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import torch
from tensordict import NestedKey, TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torchrl.data import Composite
from torchrl.envs import EnvBase
from torchrl.modules import EGreedyModule, QValueActor

from sosrl.modules.dueling import BatchedDuelingQNet, CompiledActing, Head, Init
from sosrl.modules.exploration import PerRunEGreedyModule
from sosrl.streams import run_seeds

OBSERVATION = ("agents", "observation")
ACTION = ("agents", "action")
ACTION_VALUE = ("agents", "action_value")
CHOSEN_ACTION_VALUE = ("agents", "chosen_action_value")


class TensorOutModule(TensorDictModuleBase):
    """A function of tensors as a TensorDict module: ``module(*tensors at in_keys)`` written to
    ``out_keys``, in place (one key per output; an output under the key ``"_"`` is dropped).

    It writes what ``TensorDictModule(module, in_keys, out_keys)`` writes (a test holds the two
    equal), with its own ``forward`` on tensordict's public module base: the stock
    ``TensorDictModule`` of tensordict 0.14 passes every output through ``TensorDict.from_any``,
    which looks for pandas on the import path on every call, and the trainer calls its Q-modules
    several times per env step.

    Example:
        >>> from tensordict import TensorDict
        >>> net = BatchedDuelingQNet(n_runs=4, n_agents=3, in_features=9)
        >>> q = TensorOutModule(net, in_keys=[OBSERVATION], out_keys=[ACTION_VALUE])
        >>> td = q(TensorDict({OBSERVATION: torch.zeros(4, 3, 9)}, batch_size=[4]))
        >>> td[ACTION_VALUE].shape
        torch.Size([4, 3, 6])
    """

    def __init__(
        self,
        module: Callable[..., Any],
        in_keys: Sequence[NestedKey],
        out_keys: Sequence[NestedKey],
    ):
        super().__init__()
        self.module = module
        self.in_keys = list(in_keys)
        self.out_keys = list(out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        outputs = self.module(*(tensordict.get(key) for key in self.in_keys))
        if not isinstance(outputs, tuple):
            outputs = (outputs,)
        if len(outputs) != len(self.out_keys):
            raise RuntimeError(f"{len(outputs)} outputs for out_keys {self.out_keys}")
        for key, value in zip(self.out_keys, outputs, strict=True):
            if key != "_":
                tensordict.set(key, value)
        return tensordict


def q_net_for_env(
    env: EnvBase,
    hidden: Sequence[int],
    *,
    seeds: Sequence[int] | None = None,
    init: Init = "torch",
) -> BatchedDuelingQNet:
    """Networks for ``env``, one per (world, agent): sizes read from the env's specs.

    The env's worlds are the runs (``batch_size = [R]``); its agent group gives N, the
    observation width F and the number of actions A. ``seeds`` and ``init`` (``train.init``:
    ``"torch"`` or ``"tf1"``) are :class:`~sosrl.modules.dueling.BatchedDuelingQNet`'s.
    """
    if len(env.batch_size) != 1:
        raise ValueError(f"expected an env batched over runs, batch_size={tuple(env.batch_size)}")
    obs_spec = env.observation_spec[OBSERVATION]
    act_spec = env.full_action_spec[ACTION]
    runs, agents, features = obs_spec.shape
    return BatchedDuelingQNet(
        runs,
        agents,
        features,
        hidden,
        int(act_spec.space.n),
        seeds=seeds,
        device=env.device,
        dtype=obs_spec.dtype,
        init=init,
    )


def q_actor(net: BatchedDuelingQNet | CompiledActing, action_spec: Composite) -> QValueActor:
    """The greedy policy: Q-values into ``("agents", "action_value")``, argmax into
    ``("agents", "action")`` and its value into ``("agents", "chosen_action_value")``.

    ``action_spec`` is the env's full action spec (``env.full_action_spec``). ``net`` may be
    a :class:`~sosrl.modules.dueling.CompiledActing` around the networks, for collection.
    """
    module = TensorOutModule(net, in_keys=[OBSERVATION], out_keys=[ACTION_VALUE])
    return QValueActor(
        module,
        spec=action_spec.clone(),
        action_key=ACTION,
        action_value_key=ACTION_VALUE,
        chosen_action_value_key=CHOSEN_ACTION_VALUE,
        action_space="categorical",
    )


def exploration(
    action_spec: Composite,
    eps_init: float,
    eps_end: float,
    annealing_steps: int,
    seeds: Sequence[int] | None = None,
    anneal_after: int | None = None,
) -> PerRunEGreedyModule:
    """ε-greedy over ``("agents", "action")``, annealed linearly over ``annealing_steps`` calls
    of ``.step()`` (call it once per env step, or give ``anneal_after``: the module then anneals
    itself after each call past that many); run ``r`` (the spec's leading dimension) draws
    from a stream of its own seeded by ``seeds[r]`` (default: :func:`~sosrl.streams.run_seeds`
    of seed 0)."""
    if seeds is None:
        seeds = run_seeds(0, action_spec.shape[0])
    return PerRunEGreedyModule(
        action_spec.clone(),
        eps_init,
        eps_end,
        annealing_steps,
        seeds=seeds,
        action_key=ACTION,
        anneal_after=anneal_after,
    )


def exploring_policy(actor: QValueActor, explore: EGreedyModule) -> TensorDictSequential:
    """The collection policy: the greedy actor followed by ε-greedy exploration."""
    return TensorDictSequential(actor, explore)


def greedy_actions(
    net: BatchedDuelingQNet, observation: torch.Tensor, head: Head | None = None
) -> torch.Tensor:
    """Greedy actions ``[..., R, N]`` (long) of observations ``[..., R, N, F]`` (``head``: the
    networks' folded last layer, :meth:`~sosrl.modules.dueling.BatchedDuelingQNet.folded_head`)."""
    with torch.no_grad():
        return net(observation, head).argmax(dim=-1)
