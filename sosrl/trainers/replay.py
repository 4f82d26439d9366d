"""One replay memory per (run, agent), all in one TorchRL buffer (SPEC §1).

The buffer's ``LazyTensorStorage`` holds ``[buffer_size, R·N]`` transitions: column ``k = r·N + n``
is the FIFO memory of agent ``n`` of run ``r``, written one env step at a time. The
:class:`PerNetworkSampler` draws, for every column independently, ``batch_size`` uniform indices
among its filled rows, so each learner trains on its own memory only. ``ReplayBuffer`` is used
rather than ``TensorDictReplayBuffer``, whose ``extend`` of a ``[K, 1]`` step into a 2-d storage
fails in torchrl 0.14; it returns TensorDicts all the same.

Each transition is stored packed, as one row of numbers under the key ``"transition"`` (see
:func:`transitions`): a mini-batch of all ``R·N`` memories is then one gather from the
storage instead of one per field, which is most of the cost of sampling on a CPU.
:func:`sample_rows` draws a packed mini-batch and :func:`unpack_transitions` turns it into
the TensorDict that ``DQNLoss`` reads. The trainer splits the draw in two: the buffer's sampler
draws the indices (:func:`sample_indices`) and the update reads them from the storage
(:func:`gather_rows`), inside its compiled graph with ``train.compile``.
"""

from __future__ import annotations

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.writers import RoundRobinWriter

TRANSITION = "transition"
"""The storage's one entry: packed transitions ``[rows, R·N, 2F + 4]``."""


class PerNetworkSampler(Sampler):
    """Independent uniform mini-batches for each of ``K`` memories (storage columns).

    Returns indices ``(t, k)`` of length ``K·batch_size``, grouped by column: rows
    ``k·B .. (k+1)·B - 1`` of the sample belong to memory ``k``. Draws from its own generator.
    """

    def __init__(self, n_memories: int, batch_size: int, generator: torch.Generator):
        super().__init__()
        self.n_memories, self.per_memory, self.generator = n_memories, batch_size, generator
        self._columns = torch.arange(n_memories).repeat_interleave(batch_size)

    def sample(self, storage, batch_size: int) -> tuple[tuple[torch.Tensor, torch.Tensor], dict]:
        filled = storage.shape[0]  # rows written so far (all columns fill together)
        rows = torch.randint(filled, (self.n_memories * self.per_memory,), generator=self.generator)
        return (rows, self._columns), {}

    def _empty(self) -> None:
        return None

    def dumps(self, path) -> None:
        return None

    def loads(self, path) -> None:
        return None

    def state_dict(self) -> dict:
        return {"generator": self.generator.get_state()}

    def load_state_dict(self, state_dict: dict) -> None:
        self.generator.set_state(state_dict["generator"])


class NetworkMajorStorage(LazyTensorStorage):
    """A ``LazyTensorStorage`` ``[rows, K]`` whose reads by ``(rows, columns)`` index tensors
    use ``index_select`` on the flattened storage: several times faster on a CPU than the
    advanced indexing of the base class, with the same result."""

    def get(self, index):
        if (
            isinstance(index, tuple)
            and len(index) == 2
            and all(isinstance(i, torch.Tensor) for i in index)
            and self.initialized
        ):
            data = self._storage
            flat = _flat_index(*index, data.shape[1]).to(data.device)
            return data.apply(
                lambda x: x.flatten(0, 1).index_select(0, flat), batch_size=[flat.numel()]
            )
        return super().get(index)


def _flat_index(rows: torch.Tensor, cols: torch.Tensor, n_memories: int) -> torch.Tensor:
    """Positions of ``(row, column)`` pairs in a storage ``[rows, K]`` flattened to one dim."""
    return rows * n_memories + cols


class StepWriter(RoundRobinWriter):
    """TorchRL's FIFO ``RoundRobinWriter`` for a storage ``[rows, K]`` written one step
    (one row of all ``K`` memories) at a time.

    The same writes, cursor and checkpointed state as the base class; ``extend`` returns the
    rows written rather than every ``(row, column)`` pair, which the base class builds for a
    multi-dimensional storage on each write (a mesh of ``K`` indices) and which nothing here
    reads: the :class:`PerNetworkSampler` keeps no per-index state.
    """

    def extend(self, data) -> torch.Tensor:
        rows = data.shape[0]  # after the buffer's transpose: [rows, K]
        size = self._storage._max_size_along_dim0(batched_data=data)
        index = torch.arange(self._cursor, self._cursor + rows, device=data.device) % size
        self._cursor = (self._cursor + rows) % size
        self._write_count += rows
        self._storage.set(index, data)
        return index


def make_replay_buffer(
    n_memories: int, buffer_size: int, batch_size: int, generator: torch.Generator, device
) -> ReplayBuffer:
    """A buffer of ``n_memories`` FIFO memories of ``buffer_size`` transitions each."""
    storage = NetworkMajorStorage(buffer_size * n_memories, ndim=2, device=device)
    sampler = PerNetworkSampler(n_memories, batch_size, generator)
    return ReplayBuffer(
        storage=storage,
        sampler=sampler,
        writer=StepWriter(),
        batch_size=n_memories * batch_size,
    )


def filled_rows(buffer: ReplayBuffer) -> int:
    """Transitions held by each memory."""
    return 0 if len(buffer) == 0 else buffer.storage.shape[0]


def transitions(batch: TensorDictBase) -> TensorDict:
    """One collector step ``[R, 1]`` as packed per-agent transitions ``[R·N, 1]`` for the buffer.

    Each agent's transition is one row of ``2F + 4`` numbers under ``"transition"``, in the
    observations' dtype: observation ``[0, F)``, action ``F``, next observation
    ``[F + 1, 2F + 1)``, reward ``2F + 1``, done ``2F + 2``, terminated ``2F + 3``. The team's
    ``done`` and ``terminated`` are copied to every agent (SPEC §1: agents share state and
    reward). Actions (small integers) and flags (0 or 1) are exact in any float dtype, so
    :func:`unpack_transitions` gives back exactly what was stored.
    """
    obs = batch.get(("agents", "observation"))  # [R, 1, N, F]
    runs, agents = obs.shape[0], obs.shape[2]
    k = runs * agents

    def per_agent(key) -> torch.Tensor:  # [R, 1, N, ...] -> [R·N, 1, ...]
        return batch.get(key).transpose(1, 2).reshape(k, 1, -1).to(obs.dtype)

    def shared(key) -> torch.Tensor:  # [R, 1, 1] -> [R·N, 1, 1]
        x = batch.get(key).to(obs.dtype)
        return x[:, None].expand(runs, agents, 1, 1).reshape(k, 1, 1)

    rows = torch.cat(
        (
            per_agent(("agents", "observation")),
            per_agent(("agents", "action")),
            per_agent(("next", "agents", "observation")),
            per_agent(("next", "agents", "reward")),
            shared(("next", "done")),
            shared(("next", "terminated")),
        ),
        dim=-1,
    )
    return TensorDict({TRANSITION: rows}, batch_size=(k, 1), device=batch.device)


def unpack_transitions(rows: torch.Tensor) -> TensorDict:
    """Packed rows ``[..., 2F + 4]`` (see :func:`transitions`) as a TensorDict of batch
    ``[...]``: ``("agents", "observation" | "action")`` and ``("next", "agents", "observation" |
    "reward" | "done" | "terminated")``, the keys ``DQNLoss`` reads. Observations and rewards
    are views of ``rows``; actions are long and flags bool."""
    width = rows.shape[-1]
    if width < 6 or width % 2:
        raise ValueError(f"packed transitions have an even width 2F + 4 >= 6, got {width}")
    f = (width - 4) // 2
    flags = rows[..., 2 * f + 2 :] != 0  # [..., 2]: done, terminated
    batch, device = rows.shape[:-1], rows.device
    # Built without per-entry validation: every entry has the batch shape by construction.
    new = TensorDict._new_unsafe
    agents = new(
        {"observation": rows[..., :f], "action": rows[..., f].long()},
        batch_size=batch,
        device=device,
    )
    next_agents = new(
        {
            "observation": rows[..., f + 1 : 2 * f + 1],
            "reward": rows[..., 2 * f + 1 : 2 * f + 2],
            "done": flags[..., :1],
            "terminated": flags[..., 1:],
        },
        batch_size=batch,
        device=device,
    )
    return new(
        {"agents": agents, "next": new({"agents": next_agents}, batch_size=batch, device=device)},
        batch_size=batch,
        device=device,
    )


def sample_rows(buffer: ReplayBuffer, runs: int, agents: int) -> torch.Tensor:
    """A packed mini-batch for every network, ``[B, R, N, 2F + 4]`` (see :func:`transitions`),
    through the buffer's ``sample()``.

    The sample's rows come grouped by memory (network-major), so the ``[B, R, N]`` view is of
    ``[R, N, B]`` data: the networks read it without a copy.
    """
    return _per_network(buffer.sample().get(TRANSITION), runs, agents)


def _per_network(rows: torch.Tensor, runs: int, agents: int) -> torch.Tensor:
    """Network-major rows ``[R·N·B, W]`` as the view ``[B, R, N, W]``."""
    return rows.reshape(runs, agents, -1, rows.shape[-1]).permute(2, 0, 1, 3)


def sample_indices(buffer: ReplayBuffer) -> tuple[torch.Tensor, torch.Tensor]:
    """The buffer's sampler's next draw: storage indices ``(t, k)``, each ``[R·N·B]``, grouped
    by memory. :func:`gather_rows` reads them; together they give what :func:`sample_rows`
    gives for the same draw."""
    (rows, cols), _ = buffer.sampler.sample(buffer.storage, buffer.batch_size)
    return rows, cols


def stored_transitions(buffer: ReplayBuffer) -> torch.Tensor:
    """The storage's packed transitions ``[buffer_size, R·N, 2F + 4]`` (the tensor itself, not
    a copy; rows past :func:`filled_rows` are not written yet)."""
    return buffer.storage._storage.get(TRANSITION)


def gather_rows(
    stored: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor, runs: int, agents: int
) -> torch.Tensor:
    """The mini-batch ``[B, R, N, 2F + 4]`` at indices ``(rows, cols)`` (:func:`sample_indices`)
    of ``stored`` (:func:`stored_transitions`): the buffer's read, as a pure function of tensors,
    so that the compiled update can do it in its own graph (one fused loop instead of a gather
    kernel and the buffer's Python around it)."""
    flat = _flat_index(rows, cols, stored.shape[1]).to(stored.device)  # drawn on the CPU
    return _per_network(stored.flatten(0, 1).index_select(0, flat), runs, agents)


def sample_for_loss(buffer: ReplayBuffer, runs: int, agents: int) -> TensorDictBase:
    """A mini-batch for every network, shaped ``[B, R, N]``, as the TensorDict the loss reads
    (:func:`sample_rows`, unpacked)."""
    return unpack_transitions(sample_rows(buffer, runs, agents))
