"""Value mixers of many independent runs (SPEC §1 "Learners": ``vdn`` and ``qmix``).

A mixer turns the chosen-action values of a run's agents ``[..., R, N, 1]`` into the team's
value ``[..., R, 1]``. VDN's sum is TorchRL's own ``VDNMixer`` (a sum over the agent axis, which
never mixes runs). QMIX needs a mixer *per run*, which TorchRL's ``QMixer`` cannot be:

* ``QMixer`` flattens every leading dimension of the state (``state.view(-1, state_dim)``) and
  applies one set of hyper-network weights to all of them, so R runs in one tensor would share
  one mixer, and each run's TD error would move the mixer of every other;
* ``QMixerLoss`` reduces its loss to one mean over every sample, so even with per-run mixers a
  run's gradient would be scaled by the number of runs beside it.

:class:`PerRunQMixer` keeps QMixer's structure (Rashid et al. 2018: hyper-networks of the state
give the weights of a two-layer mixing network, made non-negative by ``abs``, an ELU between,
a state-dependent bias and a two-layer V(s) for the last) with every weight stacked per run and
drawn from the run's own seed; :class:`~sosrl.trainers.team_loss.TeamQLoss` is ``QMixerLoss``
with the loss kept per sample. This module is the one place that says so.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torchrl.modules.models.multiagent import Mixer

from sosrl.modules.dueling import init_layers_, stacked_affine
from sosrl.streams import mix32_int, stream_id

MIXER_SEED = stream_id("mixer")
"""Mixes a run's seed into the seed of its mixer's initial weights, a stream apart from the
agents' networks (which are then those of an ``iql`` run of the same seed)."""


class PerRunQMixer(Mixer):
    """QMIX's monotonic mixer, one per run: ``([..., R, N, 1], state [..., R, S])`` →
    ``[..., R, 1]``.

    For each run, with state ``s`` and agent values ``q`` ``[N]``::

        h = elu(q · |W1(s)| + b1(s))       W1(s): [N, E]   b1(s): [E]
        Q_tot = h · |W2(s)| + V(s)          W2(s): [E]      V(s) = w_v2 · relu(W_v1 s + b) + c

    where ``W1, b1, W2`` and ``V``'s first layer are affine maps of the state (the
    hyper-networks). ``|·|`` makes ``Q_tot`` non-decreasing in every ``q_i``.

    Args:
        n_runs: R, each with a mixer of its own.
        n_agents: N, the agents mixed.
        state_size: S, the state's width.
        embed: E, the mixing width (``train.mixing_embed``).
        seeds: one per run: run ``r``'s weights come from a generator seeded by ``seeds[r]``
            alone (mixed with :data:`MIXER_SEED`), uniform in ``±1/sqrt(fan_in)`` as
            ``torch.nn.Linear``'s.

    Parameters are stacked ``[R, in, out]`` (weights) and ``[R, 1, out]`` (biases).
    """

    def __init__(
        self,
        n_runs: int,
        n_agents: int,
        state_size: int,
        embed: int = 32,
        *,
        seeds: Sequence[int] | None = None,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
    ):
        super().__init__(
            n_agents=n_agents, needs_state=True, state_shape=(state_size,), device=device
        )
        seeds = list(range(n_runs)) if seeds is None else [int(s) for s in seeds]
        if len(seeds) != n_runs:
            raise ValueError(f"need one seed per run: {n_runs} runs, {len(seeds)} seeds")
        self.n_runs, self.embed, self.state_size = n_runs, embed, state_size
        dtype = dtype or torch.get_default_dtype()
        # Hyper-networks of the state: W1 (E·N), b1 (E), W2 (E), V's hidden layer (E); then
        # V's output layer E → 1.
        layers = {
            "w1": (state_size, embed * n_agents),
            "b1": (state_size, embed),
            "w2": (state_size, embed),
            "v1": (state_size, embed),
            "v2": (embed, 1),
        }
        self.weights = nn.ParameterDict()
        self.biases = nn.ParameterDict()
        stacked = {
            name: (torch.empty(n_runs, i, o, dtype=dtype), torch.empty(n_runs, 1, o, dtype=dtype))
            for name, (i, o) in layers.items()
        }
        with torch.no_grad():
            for r, seed in enumerate(seeds):
                gen = torch.Generator().manual_seed(mix32_int(seed ^ MIXER_SEED))
                init_layers_(stacked.values(), r, gen)
        for name, (w, b) in stacked.items():
            self.weights[name] = nn.Parameter(w.to(device))
            self.biases[name] = nn.Parameter(b.to(device))

    def _layer(self, name: str, x: torch.Tensor) -> torch.Tensor:
        """Run by run ``x [R, B, in] @ W + b`` → ``[R, B, out]``."""
        return stacked_affine(self.biases[name], x, self.weights[name])

    def mix(self, chosen_action_value: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        r, n, e = self.n_runs, self.n_agents, self.embed
        lead = chosen_action_value.shape[:-3]
        if chosen_action_value.shape[-3] != r or state.shape[-2] != r:
            raise ValueError(
                f"expected values [..., {r}, {n}, 1] and states [..., {r}, S] (runs first "
                f"after the batch), got {tuple(chosen_action_value.shape)} and "
                f"{tuple(state.shape)}"
            )
        # Runs first: [R, B, ...], B the flattened leading batch.
        q = chosen_action_value.movedim(-3, 0).reshape(r, -1, 1, n)  # [R, B, 1, N]
        s = state.movedim(-2, 0).reshape(r, -1, self.state_size)  # [R, B, S]
        batch = s.shape[1]
        w1 = self._layer("w1", s).abs().reshape(r * batch, n, e)
        b1 = self._layer("b1", s).reshape(r * batch, 1, e)
        hidden = nn.functional.elu(torch.bmm(q.reshape(r * batch, 1, n), w1) + b1)
        w2 = self._layer("w2", s).abs().reshape(r * batch, e, 1)
        v = self._layer("v2", torch.relu(self._layer("v1", s)))  # [R, B, 1]
        total = torch.bmm(hidden, w2).reshape(r, batch, 1) + v
        return total.reshape(r, *lead, 1).movedim(0, -2)

    def extra_repr(self) -> str:
        sizes = f"runs={self.n_runs}, agents={self.n_agents}, state={self.state_size}"
        return f"{sizes}, embed={self.embed}"
