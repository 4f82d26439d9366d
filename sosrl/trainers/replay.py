"""One replay memory per (run, agent), all in one TorchRL ``ReplayBuffer`` (SPEC §1).

Layout: every env step of the ``R`` runs is one row of the storage, ``[K, W]``: column
``k = r·N + n`` is the FIFO memory of agent ``n`` of run ``r`` (``K = R·N``), and each of its
transitions is packed as one row of ``W = 2F + 4`` numbers (:func:`transitions`). A mini-batch of
all ``K`` memories is then a single gather from one tensor instead of one per field, which is
most of the cost of sampling on a CPU.

The pieces are TorchRL's extension points, composed in :class:`PerNetworkReplayBuffer`:

* :class:`PerNetworkStorage`, a ``Storage`` of preallocated rows (zeros until written), read by
  ``(row, column)`` pairs; its state (what a checkpoint saves) is the filled rows only;
* :class:`PerNetworkSampler`, a ``Sampler`` drawing, for every memory independently,
  ``per_memory`` uniform rows among the filled ones, each run from a random stream of its own:
  each network trains on its own memory only, and a run's draws do not depend on the others;
* TorchRL's FIFO ``RoundRobinWriter``, one row per env step.

The trainer splits a draw in two: the buffer draws the indices
(:meth:`~PerNetworkReplayBuffer.draw`) and the update reads them from the storage tensor
(:func:`gather_rows`, a pure function, inside its compiled graph with ``train.compile``);
:func:`unpack_transitions` turns packed rows into the TensorDict that ``DQNLoss`` reads.
``ReplayBuffer.sample()`` gives the same rows for the same draw (a test holds them equal).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import ReplayBuffer
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.storages import Storage
from torchrl.data.replay_buffers.writers import RoundRobinWriter

from sosrl.streams import Stream
from sosrl.torchrl_compat import tensordict_unchecked


def transition_width(features: int) -> int:
    """``W = 2F + 4``: observation, action, next observation, reward, done, terminated."""
    return 2 * features + 4


class PerNetworkStorage(Storage):
    """``capacity`` rows of ``[K, W]`` packed transitions, one row per env step.

    Indexing: a row index (int, slice or index tensor) reads whole rows ``[..., K, W]`` of the
    rows filled so far; a pair ``(rows, cols)`` of equal-length index tensors reads one
    transition per pair, ``[len, W]`` (one ``index_select`` on the flattened storage, several
    times faster on a CPU than advanced indexing). Rows are written whole and in FIFO order by a
    ``RoundRobinWriter``, so the filled rows are the first ``min(writes, capacity)``.
    """

    def __init__(
        self,
        capacity: int,
        n_memories: int,
        width: int,
        *,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
    ):
        super().__init__(max_size=capacity)
        self.n_memories, self.width = n_memories, width
        self.data = torch.zeros(capacity, n_memories, width, device=device, dtype=dtype)
        """The storage itself ``[capacity, K, W]``; rows past :attr:`filled` are zeros."""
        self.filled = 0
        """Rows written so far (at most ``capacity``)."""

    def set(self, cursor: Any, data: torch.Tensor, *, set_cursor: bool = True) -> None:
        rows = torch.as_tensor(cursor, device=self.data.device).reshape(-1)
        self.data.index_copy_(0, rows, data.reshape(-1, self.n_memories, self.width))
        if set_cursor:  # a FIFO write of the next rows (RoundRobinWriter.extend)
            self.filled = min(self.filled + rows.numel(), self.max_size)
        elif rows.numel():  # a write at chosen rows (storage[i] = row, write_at)
            self.filled = max(self.filled, int(rows.max()) + 1)

    def get(self, index: Any) -> torch.Tensor:
        if isinstance(index, tuple) and len(index) == 2:
            rows, cols = index
            return read_pairs(self.data, rows, cols)
        return self.data[: self.filled][index]

    def __len__(self) -> int:
        return self.filled

    def contains(self, item: Any) -> torch.Tensor:
        """Whether the row indices ``item`` hold written transitions."""
        rows = torch.as_tensor(item)
        return (rows >= 0) & (rows < self.filled)

    def state_dict(self) -> dict[str, Any]:
        """The filled rows (a copy) and their count: what a checkpoint saves."""
        return {"rows": self.data[: self.filled].clone(), "filled": self.filled}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        rows, filled = state_dict["rows"], int(state_dict["filled"])
        if tuple(rows.shape) != (filled, self.n_memories, self.width) or filled > self.max_size:
            raise ValueError(
                f"replay rows of shape {tuple(rows.shape)} (filled {filled}) do not fit a "
                f"storage of {self.max_size} rows × {self.n_memories} memories × {self.width}"
            )
        self.data.zero_()
        self.data[:filled] = rows.to(self.data)
        self.filled = filled

    def _empty(self) -> None:  # Storage's abstract method, called by ReplayBuffer.empty()
        self.data.zero_()
        self.filled = 0


class PerNetworkSampler(Sampler):
    """Independent uniform mini-batches of ``per_memory`` rows for each of ``K = R·N``
    memories, every run drawing from a random stream of its own (:mod:`sosrl.streams`).

    Returns indices ``(rows, cols)`` of length ``K·per_memory``, grouped by memory: entries
    ``k·B .. (k+1)·B - 1`` belong to memory ``k = r·N + n``. Draw ``d`` of run ``r`` is a function
    of ``seeds[r]``, ``d`` and the rows filled, not of the other runs; the state is the count of
    draws. With ``same_rows``, a run's N memories are read at the same B rows, the same env
    steps of the team (SPEC §1: a team learner's mini-batch of joint transitions); with one
    agent the draws are the same either way.
    """

    def __init__(self, seeds: Sequence[int], agents: int, per_memory: int, same_rows: bool = False):
        super().__init__()
        self.seeds, self.agents, self.per_memory = [int(s) for s in seeds], agents, per_memory
        self.same_rows = same_rows
        self.n_memories = len(self.seeds) * agents
        self.draws = 0
        self._stream = self._make_stream(self.seeds)
        self._columns = torch.arange(self.n_memories).repeat_interleave(per_memory)

    def _make_stream(self, seeds: list[int]) -> Stream:
        lanes = self.per_memory if self.same_rows else self.agents * self.per_memory
        return Stream("minibatch", seeds, lanes)

    def sample(self, storage: Storage, batch_size: int) -> tuple[tuple[torch.Tensor, ...], dict]:
        total = self.n_memories * self.per_memory
        if batch_size != total:
            raise ValueError(
                f"this sampler draws {self.per_memory} rows for each of {self.n_memories} "
                f"memories, {total} in all; got batch_size={batch_size}"
            )
        filled = len(storage)  # all memories fill together
        if filled == 0:
            raise RuntimeError("cannot sample from empty replay memories")
        rows = self._stream.integers(filled, self.draws)  # [R, N·B], or [R, B] for all N
        if self.same_rows:
            rows = rows[:, None].expand(-1, self.agents, -1)
        rows = rows.reshape(-1)  # [K·B]
        self.draws += 1
        return (rows, self._columns), {}

    def _empty(self) -> None:  # Sampler's abstract method: it keeps no per-row state
        return None

    def dumps(self, path) -> None:  # the count of draws goes through state_dict
        return None

    def loads(self, path) -> None:
        return None

    def state_dict(self) -> dict[str, Any]:
        return {"draws": self.draws, "seeds": list(self.seeds)}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        seeds = [int(s) for s in state_dict["seeds"]]
        if len(seeds) * self.agents != self.n_memories:
            raise ValueError(f"sampler state of {len(seeds)} runs for {self.n_memories} memories")
        self.seeds, self.draws = seeds, int(state_dict["draws"])
        self._stream = self._make_stream(seeds)


class PerNetworkReplayBuffer(ReplayBuffer):
    """A TorchRL ``ReplayBuffer`` of ``R·N`` FIFO memories (``R = len(seeds)`` runs of ``N``
    agents) of ``capacity`` transitions each, packed ``width`` numbers wide
    (:func:`transition_width`); a sample is ``per_memory`` transitions of every memory
    (``batch_size = R·N·per_memory``), each run's drawn from its own stream (the same rows for
    all of a run's memories with ``same_rows``, :class:`PerNetworkSampler`).

    Example:
        >>> buffer = PerNetworkReplayBuffer(run_seeds(0, 3), 2, 1000, 32, transition_width(9))
        >>> buffer.add_step(batch)  # one collector step [R, 1] of R = 3 runs of N = 2 agents
        >>> rows, cols = buffer.draw()  # 32 indices per memory
        >>> gather_rows(buffer.stored, rows, cols, runs=3, agents=2).shape
        torch.Size([32, 3, 2, 22])
    """

    def __init__(
        self,
        seeds: Sequence[int],
        agents: int,
        capacity: int,
        per_memory: int,
        width: int,
        *,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
        same_rows: bool = False,
    ):
        n_memories = len(seeds) * agents
        super().__init__(
            storage=PerNetworkStorage(capacity, n_memories, width, device=device, dtype=dtype),
            sampler=PerNetworkSampler(seeds, agents, per_memory, same_rows),
            writer=RoundRobinWriter(),
            batch_size=n_memories * per_memory,
            collate_fn=_as_read,  # the storage's read is the sample already
        )

    @property
    def filled(self) -> int:
        """Transitions held by each memory."""
        return len(self.storage)

    @property
    def stored(self) -> torch.Tensor:
        """The storage tensor ``[capacity, K, W]`` itself (not a copy; rows past
        :attr:`filled` are zeros)."""
        return self.storage.data

    def add_step(self, batch: TensorDictBase) -> None:
        """Store a collector batch ``[R, T]`` of ``T`` env steps (one, ``[R, 1]``, or the
        ``learn_every`` of :mod:`~sosrl.trainers.batches`): every agent's transitions into its
        memory, in the order of the steps (one storage row a step)."""
        self.extend(transitions(batch))

    def draw(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The sampler's next draw: storage indices ``(rows, cols)``, each ``[K·B]``, grouped by
        memory; :func:`gather_rows` reads them."""
        (rows, cols), _ = self.sampler.sample(self.storage, self.batch_size)
        return rows, cols


def _as_read(rows: torch.Tensor) -> torch.Tensor:
    return rows


def transitions(batch: TensorDictBase) -> torch.Tensor:
    """A collector batch ``[R, T]`` of ``T`` env steps as storage rows of packed transitions
    ``[T, R·N, W]``, one row a step, in their order.

    Each agent's transition is ``W = 2F + 4`` numbers in the observations' dtype: observation
    ``[0, F)``, action ``F``, next observation ``[F + 1, 2F + 1)``, reward ``2F + 1``, done
    ``2F + 2``, terminated ``2F + 3``. The team's ``done`` and ``terminated`` are copied to
    every agent (SPEC §1: agents share state and reward). Actions (small integers) and flags
    (0 or 1) are exact in any float dtype, so :func:`unpack_transitions` gives back exactly what
    was stored.
    """
    obs = batch.get(("agents", "observation"))  # [R, T, N, F]
    runs, steps, agents = obs.shape[:3]
    k = runs * agents

    def per_agent(key) -> torch.Tensor:  # [R, T, N, ...] -> [T, R·N, ...]
        return batch.get(key).transpose(0, 1).reshape(steps, k, -1).to(obs.dtype)

    def shared(key) -> torch.Tensor:  # [R, T, 1] -> [T, R·N, 1]
        x = batch.get(key).transpose(0, 1).to(obs.dtype)
        return x.reshape(steps, runs, 1, 1).expand(steps, runs, agents, 1).reshape(steps, k, 1)

    row = torch.cat(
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
    return row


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
    new = tensordict_unchecked
    agents = new({"observation": rows[..., :f], "action": rows[..., f].long()}, batch, device)
    next_agents = new(
        {
            "observation": rows[..., f + 1 : 2 * f + 1],
            "reward": rows[..., 2 * f + 1 : 2 * f + 2],
            "done": flags[..., :1],
            "terminated": flags[..., 1:],
        },
        batch,
        device,
    )
    nested = {"agents": agents, "next": new({"agents": next_agents}, batch, device)}
    return new(nested, batch, device)


def read_pairs(stored: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor) -> torch.Tensor:
    """The transitions ``[len, W]`` at the ``(row, column)`` pairs of ``stored`` ``[T, K, W]``."""
    flat = (rows * stored.shape[1] + cols).to(stored.device)  # drawn on the CPU
    return stored.flatten(0, 1).index_select(0, flat)


def gather_rows(
    stored: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor, runs: int, agents: int
) -> torch.Tensor:
    """The mini-batch ``[B, R, N, W]`` at the indices ``(rows, cols)`` of a draw
    (:meth:`PerNetworkReplayBuffer.draw`) of ``stored`` (:attr:`PerNetworkReplayBuffer.stored`).

    A pure function of tensors, so that the compiled update can do the read in its own graph.
    The draw is grouped by memory (network-major), so the ``[B, R, N]`` view is of
    ``[R, N, B]`` data: the networks read it without a copy.
    """
    picked = read_pairs(stored, rows, cols)  # [R·N·B, W]
    return picked.reshape(runs, agents, -1, picked.shape[-1]).permute(2, 0, 1, 3)
