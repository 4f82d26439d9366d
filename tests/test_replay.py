"""Per-network replay memories: packed transitions, own-memory sampling, FIFO capacity."""

import pytest
import torch
from tensordict import TensorDict

from sosrl.trainers.replay import (
    filled_rows,
    gather_rows,
    make_replay_buffer,
    sample_for_loss,
    sample_indices,
    sample_rows,
    stored_transitions,
    transitions,
    unpack_transitions,
)


def collector_step(runs, agents, features=9, *, step=0, dtype=torch.float32):
    """A collector batch ``[R, 1]`` whose observations encode (step, run, agent)."""
    g = torch.Generator().manual_seed(step)
    code = (
        step * 10_000
        + torch.arange(runs)[:, None, None, None] * 100
        + torch.arange(agents)[None, None, :, None]
    ).to(dtype)
    obs = code.expand(runs, 1, agents, features).clone()
    done = torch.rand(runs, 1, 1, generator=g) < 0.5
    return TensorDict(
        {
            "agents": {
                "observation": obs,
                "action": torch.randint(6, (runs, 1, agents), generator=g),
            },
            "next": {
                "agents": {
                    "observation": obs + 0.5,
                    "reward": torch.randn(runs, 1, agents, 1, generator=g, dtype=dtype),
                },
                "done": done,
                "terminated": done & (torch.rand(runs, 1, 1, generator=g) < 0.5),
            },
        },
        batch_size=(runs, 1),
    )


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_packing_gives_back_exactly_what_was_stored(dtype):
    runs, agents = 3, 4
    batch = collector_step(runs, agents, features=7, step=5, dtype=dtype)
    rows = transitions(batch).get("transition")
    assert rows.shape == (runs * agents, 1, 2 * 7 + 4) and rows.dtype == dtype
    out = unpack_transitions(rows)  # [R·N, 1]
    for r in range(runs):
        for n in range(agents):
            k = r * agents + n
            for key in [("agents", "observation"), ("agents", "action")] + [
                ("next", "agents", name) for name in ("observation", "reward")
            ]:
                assert torch.equal(out.get(key)[k, 0], batch.get(key)[r, 0, n])
            for name in ("done", "terminated"):  # the team's flags, copied to every agent
                got = out.get(("next", "agents", name))[k, 0]
                assert got.dtype == torch.bool
                assert torch.equal(got, batch.get(("next", name))[r, 0])
    assert out.get(("agents", "action")).dtype == torch.long


def test_unpack_rejects_a_width_that_is_no_layout():
    with pytest.raises(ValueError, match="width"):
        unpack_transitions(torch.zeros(4, 7))


def test_each_network_samples_only_its_own_memory():
    runs, agents, batch_size = 3, 2, 16
    buffer = make_replay_buffer(
        runs * agents, 5, batch_size, torch.Generator().manual_seed(0), "cpu"
    )
    for t in range(8):  # more steps than the capacity: the oldest three are gone
        buffer.extend(transitions(collector_step(runs, agents, step=t)))
    assert filled_rows(buffer) == 5
    sample = sample_for_loss(buffer, runs, agents)
    assert sample.batch_size == (batch_size, runs, agents)
    code = sample.get(("agents", "observation"))[..., 0]  # [B, R, N]
    steps, rest = code // 10_000, code % 10_000
    assert torch.equal(
        rest, (torch.arange(runs)[:, None] * 100 + torch.arange(agents)).expand_as(rest).float()
    )
    assert steps.min() >= 3 and steps.max() <= 7  # only the five newest steps remain
    nxt = sample.get(("next", "agents", "observation"))
    assert torch.equal(nxt, sample.get(("agents", "observation")) + 0.5)  # same transitions
    # Different memories draw different rows (their own indices), not one shared draw.
    assert not all(
        torch.equal(steps[:, 0, 0], steps[:, r, n]) for r in range(runs) for n in range(agents)
    )


def test_the_trainers_read_of_a_draw_is_the_buffers_sample():
    runs, agents, batch_size = 3, 2, 8

    def filled_buffer():
        buffer = make_replay_buffer(
            runs * agents, 5, batch_size, torch.Generator().manual_seed(0), "cpu"
        )
        for t in range(7):
            buffer.extend(transitions(collector_step(runs, agents, step=t)))
        return buffer

    by_buffer, by_trainer = filled_buffer(), filled_buffer()
    for _ in range(3):  # the same generator draws the same indices, turn after turn
        expected = sample_rows(by_buffer, runs, agents)
        drawn = sample_indices(by_trainer)
        got = gather_rows(stored_transitions(by_trainer), *drawn, runs, agents)
        assert got.shape == (batch_size, runs, agents, 2 * 9 + 4)
        assert torch.equal(got, expected)
