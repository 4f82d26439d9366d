"""The pieces of independent deep Q-learning (SPEC §1), each a small factory over TorchRL.

``DQNLoss`` with a TD(0) target on the multi-agent keys, ``HardUpdate`` target copies, Adam over
the stacked weights and the per-network gradient step (eager or compiled).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import TypeVar

import torch
import torch._dynamo
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.modules import QValueActor
from torchrl.objectives import DQNLoss, HardUpdate, ValueEstimators

from sosrl.experiment import TrainConfig
from sosrl.modules.dueling import BatchedDuelingQNet, max_q
from sosrl.modules.policy import ACTION_VALUE, CHOSEN_ACTION_VALUE, TensorOutModule
from sosrl.trainers.replay import gather_rows, unpack_transitions

T = TypeVar("T")


MULTI_AGENT_KEYS = {
    "action_value": ("agents", "action_value"),
    "action": ("agents", "action"),
    "value": ("agents", "chosen_action_value"),
    "reward": ("agents", "reward"),
    "done": ("agents", "done"),
    "terminated": ("agents", "terminated"),
}
"""``DQNLoss`` keys of a multi-agent group ``"agents"`` (per-agent reward and done flags)."""


def loss_value_network(actor: QValueActor, double_dqn: bool) -> TensorDictModuleBase:
    """The value network ``DQNLoss`` evaluates: the actor's Q-module, then ``max_a Q`` as the
    chosen value.

    DQN's target needs ``max_a Q_target(s', a)`` and its loss ``Q(s, a)`` at the stored action,
    never the greedy action itself, so the ``argmax`` of ``QValueModule`` (the costliest step of
    the actor on a CPU) is left out. Double DQN needs the online greedy action: the full actor.
    """
    if double_dqn:
        return actor
    q_module = actor[0]  # the TensorDictModule around the Q-network
    head = TensorOutModule(max_q, in_keys=[ACTION_VALUE], out_keys=[CHOSEN_ACTION_VALUE])
    return TensorDictSequential(q_module, head)


def make_loss(actor: QValueActor, cfg: TrainConfig) -> DQNLoss:
    """``DQNLoss`` on the multi-agent keys, unreduced, with a TD(0) target (γ from ``cfg``)."""
    loss = DQNLoss(
        loss_value_network(actor, cfg.double_dqn),
        action_space="categorical",
        loss_function=cfg.loss,
        delay_value=True,
        double_dqn=cfg.double_dqn,
        reduction="none",
    )
    loss.set_keys(**MULTI_AGENT_KEYS)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=cfg.gamma)
    return loss


def make_target_updater(loss: DQNLoss, every: int) -> HardUpdate:
    """A ``HardUpdate`` that copies on every ``every``-th call of ``.step()``.

    torchrl's ``value_network_update_interval=I`` copies on every (I + 1)-th call, hence the −1.
    """
    return HardUpdate(loss, value_network_update_interval=every - 1)


def make_update(
    loss: DQNLoss,
    optim: torch.optim.Optimizer,
    batch_size: int,
    runs: int,
    agents: int,
    compile: bool = False,
    *,
    unpack: Callable[[torch.Tensor], TensorDictBase] = unpack_transitions,
    reduce: Callable[[torch.Tensor], torch.Tensor] | None = None,
) -> Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]:
    """One gradient step of every network on its own mini-batch, as a function of the replay
    storage and a draw of indices: the trainer's update.

    The returned ``update(stored, rows, cols)`` reads every network's mini-batch ``[B, R, N]``
    from the packed transitions ``stored`` ``[buffer_size, R·N, 2F + 4]`` at the indices
    ``(rows, cols)`` that the buffer's sampler drew (:func:`~sosrl.trainers.replay.gather_rows`),
    unpacks it into the TensorDict ``DQNLoss`` reads, and takes one Adam step of every network;
    it returns the per-network losses ``[R·N]``. The TD losses are averaged over each network's
    own mini-batch and summed over networks, so each network's gradient is that of its own loss
    alone (no mean over runs rescales it, and no global norm clipping couples them).

    Another learner (SPEC §1 "Learners") passes how its mini-batch is read (``unpack``, e.g. a
    team's joint transitions) and how the loss's output is reduced to one mean per trained
    network or run (``reduce``, of the loss's ``"loss"``; default: per network, over ``B``).

    With ``compile``, the read, unpacking, the loss and its backward pass go through
    ``torch.compile`` (TorchInductor, which needs a C++ compiler on a CPU), as TorchRL's own
    reference scripts offer, after a one-off compilation of some seconds at the first update.
    The backward pass is traced into the same graph as the loss (Dynamo's
    ``trace_autograd_ops``; without it Dynamo breaks the graph at ``backward()``), and the inputs
    are plain tensors rather than a TensorDict, whose guards cost more to check. Adam stays
    eager (its fused kernel is not traced). Results agree with the eager update to float
    rounding.
    """

    def loss_and_gradients(
        stored: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor
    ) -> torch.Tensor:
        batch = unpack(gather_rows(stored, rows, cols, runs, agents))
        per_network = reduce(loss(batch)["loss"])
        per_network.sum().backward()
        return per_network.detach()

    if reduce is None:

        def reduce(td_loss: torch.Tensor) -> torch.Tensor:
            return batch_mean(td_loss.reshape(batch_size, -1))

    forward_backward = compile_with_backward(loss_and_gradients) if compile else loss_and_gradients

    def update(stored: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor) -> torch.Tensor:
        optim.zero_grad(set_to_none=True)
        losses = forward_backward(stored, rows, cols)
        optim.step()
        return losses

    return update


def batch_mean(x: torch.Tensor) -> torch.Tensor:
    """The mean ``[...]`` of ``x`` ``[B, ...]`` over its first, batch axis, column by column.

    A CPU mean over a leading axis sums the columns side by side, in vector lanes chosen for
    the whole tensor, so a column's rounding depends on how many columns there are: a run's
    logged loss would then depend on the runs beside it. Each column reduced as a contiguous
    row of its own rounds alike at any width (the gradient is the same either way).
    """
    return x.movedim(0, -1).contiguous().mean(-1)


def compile_with_backward(fn: Callable[..., T]) -> Callable[..., T]:
    """``torch.compile(fn)``, with any ``backward()`` in ``fn`` traced into the same graph.

    Dynamo's ``trace_autograd_ops`` (off by default in torch 2.13) is set around every call,
    so that it holds for any recompilation too; without it Dynamo breaks the graph at
    ``backward()``.
    """
    compiled = torch.compile(fn)
    tracing_backward = torch._dynamo.config.patch(trace_autograd_ops=True)

    def call(*args, **kwargs) -> T:
        with tracing_backward:
            return compiled(*args, **kwargs)

    return call


FUSED_ALIGNMENT = 16
"""Floats per network a stacked parameter must hold a multiple of to take fused Adam."""


def make_optimizer(net: BatchedDuelingQNet | Iterable[nn.Parameter], lr: float) -> torch.optim.Adam:
    """Adam over the stacked weights (of ``net``, or the parameters given, stacked over
    networks or runs on their first axis): elementwise, so each network has its own moments.

    Fused Adam (several times faster on a CPU) for the parameters whose every network holds a
    multiple of 16 floats, the multi-tensor path for the others (the last layer's biases, of
    1 + A values). Why: the fused CPU kernel steps the last ``numel mod vector width`` floats
    of a tensor with other arithmetic than the rest, so a network near the end of a stack of
    another size would round differently, and one run's update would depend on how many runs
    train beside it. Networks of whole vectors never straddle that tail.
    """
    aligned, other = [], []
    params = net.parameters() if isinstance(net, nn.Module) else net
    for p in params:
        per_network = p[0].numel()
        (aligned if per_network % FUSED_ALIGNMENT == 0 else other).append(p)
    groups = [{"params": aligned, "fused": True}]
    if other:
        groups.append({"params": other, "fused": False, "foreach": True})
    return torch.optim.Adam(groups, lr=lr)
