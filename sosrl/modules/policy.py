"""Stock TorchRL policies around :class:`~sosrl.modules.BatchedDuelingQNet`.

The Q-network is wrapped as a ``TensorDictModule`` reading ``("agents", "observation")`` and
followed by TorchRL's ``QValueModule`` (greedy action, its value), i.e. a ``QValueActor``; an
``EGreedyModule`` after it gives the exploring collection policy (SPEC §1: each agent explores
independently with the same linearly annealed ε).
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import Composite
from torchrl.envs import EnvBase
from torchrl.modules import EGreedyModule, QValueActor

from sosrl.modules.dueling import BatchedDuelingQNet, CompiledActing

OBSERVATION = ("agents", "observation")
ACTION = ("agents", "action")
ACTION_VALUE = ("agents", "action_value")
CHOSEN_ACTION_VALUE = ("agents", "chosen_action_value")


class TensorOutModule(TensorDictModule):
    """A ``TensorDictModule`` whose function returns plain tensors, set straight into the
    tensordict.

    The same result as ``TensorDictModule``: tensordict 0.14 passes each output through
    ``TensorDict.from_any``, which returns a tensor unchanged but first looks for pandas on the
    import path on every call (a call took about 120 µs with it and 30 µs without, here; the
    trainer calls its Q-modules five times per env step). Anything other than a plain tensor
    takes the stock path.
    """

    def _write_to_tensordict(
        self, tensordict: TensorDictBase, tensors, tensordict_out=None, out_keys=None
    ) -> TensorDictBase:
        plain = all(type(t) is torch.Tensor for t in tensors)
        if not plain or tensordict_out is not None or self.inplace is not True:
            return super()._write_to_tensordict(tensordict, tensors, tensordict_out, out_keys)
        keys = self.out_keys_source if out_keys is None else out_keys
        if len(keys) != len(tensors):
            raise RuntimeError(f"{len(tensors)} outputs for out_keys {keys}")
        for key, tensor in zip(keys, tensors, strict=True):
            if key != "_":
                tensordict.set(key, tensor)
        return tensordict


def q_net_for_env(
    env: EnvBase,
    hidden: Sequence[int],
    *,
    seeds: Sequence[int] | None = None,
) -> BatchedDuelingQNet:
    """Networks for ``env``, one per (world, agent): sizes read from the env's specs.

    The env's worlds are the runs (``batch_size = [R]``); its agent group gives N, the
    observation width F and the number of actions A.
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
    action_spec: Composite, eps_init: float, eps_end: float, annealing_steps: int
) -> EGreedyModule:
    """ε-greedy over ``("agents", "action")``, annealed linearly over ``annealing_steps`` calls
    of ``.step()`` (call it once per env step)."""
    return EGreedyModule(
        action_spec.clone(),
        eps_init=eps_init,
        eps_end=eps_end,
        annealing_num_steps=annealing_steps,
        action_key=ACTION,
    )


def exploring_policy(actor: QValueActor, explore: EGreedyModule) -> TensorDictSequential:
    """The collection policy: the greedy actor followed by ε-greedy exploration."""
    return TensorDictSequential(actor, explore)


def greedy_actions(net: BatchedDuelingQNet, observation: torch.Tensor) -> torch.Tensor:
    """Greedy actions ``[..., R, N]`` (long) of observations ``[..., R, N, F]``."""
    with torch.no_grad():
        return net(observation).argmax(dim=-1)
