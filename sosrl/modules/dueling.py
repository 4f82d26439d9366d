"""Many independent dueling Q-networks as one module (SPEC §1): one per (run, agent).

:class:`BatchedDuelingQNet` stacks the weights of ``R × N`` small MLPs and evaluates them all with
batched matrix products (``baddbmm``), which on a CPU is several times faster than ``torch.vmap``
over TorchRL's ``MultiAgentMLP`` for hundreds of tiny networks. Nothing is shared between
networks: each has its own weights, initialised from its run's seed, and gradients of one
network's outputs reach only its own weights.

Each network is ``F → hidden… → (V: 1, A: n_actions)`` with ReLU activations and the dueling
head ``Q = V + A − mean(A)`` (Wang et al. 2016).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence
from typing import Literal, get_args

import torch
from torch import nn

from sosrl.envs.step import N_ACTIONS

Init = Literal["torch", "tf1"]
"""How :class:`BatchedDuelingQNet` initialises its weights (``train.init``)."""
TF1_WEIGHT_STD = 0.3
"""``init="tf1"``: the standard deviation of every initial weight, drawn from Normal(0, 0.3),
not truncated (SPEC §1: the value of the authors' TensorFlow 1 implementation)."""
TF1_BIAS = 0.1
"""``init="tf1"``: every initial bias, of the hidden layers and of both dueling heads V and A
(SPEC §1: the value of the authors' TensorFlow 1 implementation)."""


Head = tuple[torch.Tensor, torch.Tensor]
"""A dueling head folded into one Q layer: its bias ``[K, 1, A]`` and weight ``[K, H, A]``."""


def dueling_fold(out: torch.Tensor) -> torch.Tensor:
    """``[..., 1 + A]`` rows ``(V, A_1..A_A)`` → ``[..., A]``: ``Q_i = V + A_i − mean(A)``.

    Row by row: each row's result is the same however many rows there are. (A matrix product
    with a constant fold matrix gives the same values up to rounding, but its backward pass is a
    product over all rows at once, whose rounding on a CPU depends on how many there are: one
    run's gradient would then depend on how many runs train beside it.)
    """
    value, advantage = out[..., :1], out[..., 1:]
    return value + advantage - advantage.mean(-1, keepdim=True)


class StackedAffine(torch.autograd.Function):
    """``baddbmm(bias, x, weight)`` for stacked networks, ``bias`` ``[K, 1, H]`` broadcast over
    each network's batch, whose backward pass is products only.

    Why: autograd's own backward sums the output's gradient over the batch for the bias, and a
    CPU sum over a middle axis of a (permuted) gradient is ordered by a strategy chosen for the
    whole tensor's shape: one network's bias gradient would then depend on how many networks
    are stacked, that is, one run's training on how many runs train beside it. Here that sum is
    a batched product with ones (``[K, 1, B] @ [K, B, H]``), computed network by network like
    the other two gradients.
    """

    @staticmethod
    def forward(bias: torch.Tensor, x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(bias, x, weight)

    @staticmethod
    def setup_context(ctx, inputs, output) -> None:
        bias, x, weight = inputs
        ctx.save_for_backward(x, weight)
        ctx.bias_shape = bias.shape

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        x, weight = ctx.saved_tensors
        need_bias, need_x, need_weight = ctx.needs_input_grad
        grad_x = torch.bmm(grad, weight.transpose(1, 2)) if need_x else None
        grad_weight = torch.bmm(x.transpose(1, 2), grad) if need_weight else None
        grad_bias = None
        if need_bias:
            ones = grad.new_ones(grad.shape[0], 1, grad.shape[1])
            grad_bias = torch.bmm(ones, grad).expand(ctx.bias_shape)
        return grad_bias, grad_x, grad_weight


def init_layers_(
    layers: Iterable[tuple[torch.Tensor, torch.Tensor]],
    rows: int | slice,
    generator: torch.Generator,
    init: str = "torch",
) -> None:
    """Draw the ``rows`` of stacked layers' weights ``[K, in, out]`` and biases ``[K, 1, out]``
    in place, from ``generator``, each layer's weight and then its bias in turn: ``torch``,
    uniform in ``±1/sqrt(in)`` like ``torch.nn.Linear``; ``tf1``, weights from Normal(0,
    :data:`TF1_WEIGHT_STD`) and biases :data:`TF1_BIAS` (SPEC §1, the authors' older code)."""
    for w, b in layers:
        if init == "tf1":
            w[rows].normal_(0.0, TF1_WEIGHT_STD, generator=generator)
            b[rows].fill_(TF1_BIAS)
        else:
            bound = 1.0 / math.sqrt(w.shape[1])
            w[rows].uniform_(-bound, bound, generator=generator)
            b[rows].uniform_(-bound, bound, generator=generator)


def stacked_affine(bias: torch.Tensor, x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """``bias + x @ weight`` for stacked networks. Eager, one ``baddbmm``
    (:class:`StackedAffine` where a graph is built). Under ``torch.compile`` a plain product and
    an addition, which the compiler fuses with the ReLU that follows: ``baddbmm`` would first
    copy the broadcast bias into its output, one more pass over the activations."""
    if torch.compiler.is_compiling():
        return torch.bmm(x, weight) + bias
    if torch.is_grad_enabled() and (bias.requires_grad or weight.requires_grad or x.requires_grad):
        return StackedAffine.apply(bias, x, weight)
    return torch.baddbmm(bias, x, weight)


def _relu(x: torch.Tensor) -> torch.Tensor:
    """ReLU in place on a product's fresh output: one pass less over the activations, the
    costliest tensors of the update (autograd keeps ``relu_``'s result for its backward). Under
    ``torch.compile`` the out-of-place form, which the compiler fuses without a copy back."""
    return torch.relu(x) if torch.compiler.is_compiling() else x.relu_()


def _hidden_layers(x: torch.Tensor, weights, biases) -> torch.Tensor:
    """The ReLU layers of stacked networks, all but the last: ``[R·N, B, F]`` → ``[R·N, B, H]``.

    ``weights`` and ``biases`` are indexed one by one: slicing a ``ParameterList`` builds a new
    one, which wraps tensors swapped in by ``to_module`` (a loss's target weights) as fresh
    Parameters that require grad, so the target network would be differentiated too.
    """
    for i in range(len(weights) - 1):
        x = _relu(stacked_affine(biases[i], x, weights[i]))
    return x


def with_agent_ids(observation: torch.Tensor, width: int) -> torch.Tensor:
    """Observations ``[..., N, F]`` followed by each agent's index, one-hot in ``width``
    columns: ``[..., N, F + width]`` (agent ``n`` gets ``one_hot(n)``); ``observation`` itself
    when ``width`` is 0 (SPEC §1, the shared learner's ``train.agent_ids``)."""
    if width == 0:
        return observation
    agents = observation.shape[-2]
    ids = torch.eye(agents, width, dtype=observation.dtype, device=observation.device)
    return torch.cat((observation, ids.expand(*observation.shape[:-1], width)), dim=-1)


def max_q(action_value: torch.Tensor) -> torch.Tensor:
    """``max_a Q(s, a)``: ``[..., A]`` → ``[..., 1]``, exactly ``amax(-1, keepdim=True)``.

    Where the actions are not contiguous in memory (the Q-values of a mini-batch without
    autograd, from the features-major products), taken as ``A − 1`` elementwise maxima of the
    action slices: a reduction over the strided action axis ran about three times slower on a
    CPU. Over contiguous actions the reduction is the faster of the two.
    """
    if action_value.stride(-1) == 1:
        return action_value.amax(dim=-1, keepdim=True)
    best = action_value[..., :1]
    for a in range(1, action_value.shape[-1]):
        best = torch.maximum(best, action_value[..., a : a + 1])
    return best


class BatchedDuelingQNet(nn.Module):
    """``R × N`` independent dueling Q-networks: ``[..., R, N, F]`` → ``[..., R, N, A]``.

    Args:
        n_runs: R, independent training runs (seeds).
        n_agents: N, agents per run, each with its own network.
        in_features: F, observation width (read it from the env's observation spec).
        hidden: widths of the hidden layers, e.g. ``(16,)`` for box-pushing or ``(64, 128)``
            for self-assembly (SPEC §1).
        n_actions: A, number of discrete actions.
        seeds: one seed per run; run ``r``'s N networks are drawn from a generator seeded with
            ``seeds[r]`` alone, so a run's initial weights do not depend on R or on the other
            runs. Defaults to ``range(R)``.
        init: ``"torch"``: layers initialised like ``torch.nn.Linear`` (weights and biases
            uniform in ``±1/sqrt(in_l)``); ``"tf1"``: the authors' TensorFlow 1 initialisers,
            every weight from Normal(0, :data:`TF1_WEIGHT_STD`) and every bias
            :data:`TF1_BIAS` (``train.init``, SPEC §1).
        agent_ids: M, one-hot agent-index inputs padded to M agents (0: none,
            ``train.agent_ids``): agent ``n`` of a team sees its observation followed by
            ``one_hot(n, M)`` (:func:`with_agent_ids`), so the first layer reads ``F + M``
            inputs, and a team of at most M agents can use the networks.

    Parameters are stored as ``weights[l]`` ``[R·N, in_l, out_l]`` and ``biases[l]``
    ``[R·N, 1, out_l]``, network ``k = r·N + n``; the last layer holds V in column 0 and A after
    it.

    Example:
        >>> net = BatchedDuelingQNet(n_runs=4, n_agents=3, in_features=9, hidden=(16,))
        >>> net(torch.zeros(4, 3, 9)).shape
        torch.Size([4, 3, 6])
        >>> net(torch.zeros(32, 4, 3, 9)).shape  # a mini-batch per network
        torch.Size([32, 4, 3, 6])
    """

    def __init__(
        self,
        n_runs: int,
        n_agents: int,
        in_features: int,
        hidden: Sequence[int] = (16,),
        n_actions: int = N_ACTIONS,
        *,
        seeds: Sequence[int] | None = None,
        device: torch.device | str | None = None,
        dtype: torch.dtype | None = None,
        init: Init = "torch",
        agent_ids: int = 0,
    ):
        super().__init__()
        if init not in get_args(Init):
            raise ValueError(f"init must be one of {get_args(Init)}, got {init!r}")
        for name, value in (
            ("n_runs", n_runs),
            ("n_agents", n_agents),
            ("in_features", in_features),
            ("n_actions", n_actions),
        ):
            if value < 1:
                raise ValueError(f"{name} must be >= 1, got {value}")
        if any(h < 1 for h in hidden):
            raise ValueError(f"hidden sizes must be >= 1, got {tuple(hidden)}")
        if agent_ids < 0 or (agent_ids and n_agents > agent_ids):
            raise ValueError(f"agent_ids must be 0 or >= n_agents ({n_agents}), got {agent_ids}")
        seeds = list(range(n_runs)) if seeds is None else [int(s) for s in seeds]
        if len(seeds) != n_runs:
            raise ValueError(f"need one seed per run: {n_runs} runs, {len(seeds)} seeds")
        self.n_runs, self.n_agents = n_runs, n_agents
        self.in_features, self.n_actions = in_features, n_actions
        self.hidden = tuple(int(h) for h in hidden)
        self.agent_ids = int(agent_ids)
        sizes = [in_features + self.agent_ids, *self.hidden, 1 + n_actions]
        dtype = dtype or torch.get_default_dtype()
        weights, biases = [], []
        for fan_in, fan_out in itertools.pairwise(sizes):
            weights.append(torch.empty(n_runs * n_agents, fan_in, fan_out, dtype=dtype))
            biases.append(torch.empty(n_runs * n_agents, 1, fan_out, dtype=dtype))
        with torch.no_grad():
            for r, seed in enumerate(seeds):
                gen = torch.Generator().manual_seed(seed)
                rows = slice(r * n_agents, (r + 1) * n_agents)
                init_layers_(zip(weights, biases, strict=True), rows, gen, init)
        self.weights = nn.ParameterList(nn.Parameter(w.to(device)) for w in weights)
        self.biases = nn.ParameterList(nn.Parameter(b.to(device)) for b in biases)

    @property
    def n_networks(self) -> int:
        return self.n_runs * self.n_agents

    @property
    def input_width(self) -> int:
        """What the first layer reads: ``F + M`` (observation and agent index)."""
        return self.in_features + self.agent_ids

    def forward(self, observation: torch.Tensor, head: Head | None = None) -> torch.Tensor:
        """Q-values ``[..., R, N, A]`` of observations ``[..., R, N, F]``.

        ``head``: the last layer already folded (:meth:`folded_head`), for a caller whose
        weights do not change between its calls (a test's episodes): the fold, a pass over
        every network's last layer, is then made once, with the same values."""
        r, n, f = self.n_runs, self.n_agents, self.in_features
        if observation.shape[-3:] != (r, n, f):
            raise ValueError(
                f"expected observations [..., {r}, {n}, {f}] (runs, agents, features), "
                f"got {tuple(observation.shape)}"
            )
        return self.q_values(with_agent_ids(observation, self.agent_ids), head)

    def q_values(self, inputs: torch.Tensor, head: Head | None = None) -> torch.Tensor:
        """Q-values ``[..., R, N, A]`` of first-layer inputs ``[..., R, N, F + M]``: the
        forward pass once agent indices (if any) are appended (``head``: see
        :meth:`forward`)."""
        r, n, f = self.n_runs, self.n_agents, self.input_width
        lead = inputs.shape[:-3]
        # Networks first: [R, N, ..., F] -> [R·N, B, F]. When the caller's data is laid out
        # network-major (as the trainer's replay samples are), this is a view, not a copy.
        x = inputs.movedim((-3, -2), (0, 1)).reshape(r * n, -1, f)
        if head is not None and self._builds_graph(inputs):
            raise ValueError("a folded head is for calls that build no autograd graph")
        if x.shape[1] > 1 and not self._builds_graph(inputs):
            q = self._features_major(x.transpose(1, 2), head).transpose(1, 2)
        else:
            q = self._rows_major(x, head)
        return q.reshape(r, n, *lead, self.n_actions).movedim((0, 1), (-3, -2))

    def _builds_graph(self, observation: torch.Tensor) -> bool:
        return torch.is_grad_enabled() and (
            observation.requires_grad or self.weights[0].requires_grad
        )

    def _rows_major(self, x: torch.Tensor, head: Head | None = None) -> torch.Tensor:
        """``[R·N, B, F]`` → ``[R·N, B, A]``: activations with one row per sample."""
        x = _hidden_layers(x, self.weights, self.biases)
        bias, weight = head or self._dueling_head()
        return stacked_affine(bias, x, weight)

    def _features_major(self, x: torch.Tensor, head: Head | None = None) -> torch.Tensor:
        """``[R·N, F, B]`` → ``[R·N, A, B]``: the same products, transposed (``Wᵀ x``).

        Used for mini-batches where no autograd graph is built (the target values): on a CPU
        the narrow products (six actions) run much faster with the batch axis last, but their
        backward pass is slower, so the update's own forward keeps the row-major form, as does
        acting (one sample per network, where it gains nothing). Same values up to float
        rounding.
        """
        for i in range(len(self.weights) - 1):
            w, b = self.weights[i], self.biases[i]
            x = _relu(stacked_affine(b.transpose(1, 2), w.transpose(1, 2), x))
        bias, weight = head or self._dueling_head()
        return stacked_affine(bias.transpose(1, 2), weight.transpose(1, 2), x)

    def folded_head(self) -> Head:
        """The last layer folded (``(bias [R·N, 1, A], weight [R·N, H, A])``, no graph), for
        :meth:`forward`'s ``head``: valid while the weights do not change."""
        with torch.no_grad():
            return self._dueling_head()

    def _dueling_head(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The last layer folded into one Q layer: ``Q = V + A − mean(A)`` is linear in the
        hidden units, so its weights are ``w_V + w_A − mean(w_A)`` (likewise the bias), and the
        fold on the small weight tensors replaces three passes over the activations."""
        return dueling_fold(self.biases[-1]), dueling_fold(self.weights[-1])  # [R·N, 1|H, A]

    def select(self, networks: torch.Tensor) -> BatchedDuelingQNet:
        """A new module whose network ``(w, m)`` is a copy of network ``networks[w, m]``.

        Args:
            networks: ``[W, M]`` long, flat indices ``r·N + n`` into this module's networks.
                The result maps ``[..., W, M, F]`` → ``[..., W, M, A]``: W worlds of M agents,
                each agent running the trained network assigned to it (a network may be
                assigned many times). Used to deploy trained teams at other team sizes.
        """
        if networks.ndim != 2:
            raise ValueError(
                f"networks must be [worlds, agents], got shape {tuple(networks.shape)}"
            )
        flat = networks.reshape(-1).to(self.weights[0].device)
        if flat.numel() and (flat.min() < 0 or flat.max() >= self.n_networks):
            raise ValueError(f"network indices must lie in [0, {self.n_networks})")
        worlds, agents = networks.shape
        out = BatchedDuelingQNet.__new__(BatchedDuelingQNet)
        nn.Module.__init__(out)
        if self.agent_ids and agents > self.agent_ids:
            raise ValueError(
                f"teams of {agents} agents: these networks' agent indices are padded to "
                f"{self.agent_ids}"
            )
        out.n_runs, out.n_agents = worlds, agents
        out.in_features, out.n_actions, out.hidden = self.in_features, self.n_actions, self.hidden
        out.agent_ids = self.agent_ids
        with torch.no_grad():
            out.weights = nn.ParameterList(nn.Parameter(w[flat].clone()) for w in self.weights)
            out.biases = nn.ParameterList(nn.Parameter(b[flat].clone()) for b in self.biases)
        return out

    def extra_repr(self) -> str:
        return (
            f"runs={self.n_runs}, agents={self.n_agents}, in={self.in_features}, "
            f"hidden={self.hidden}, actions={self.n_actions}"
            + (f", agent_ids={self.agent_ids}" if self.agent_ids else "")
        )


class CompiledActing(nn.Module):
    """``net`` for acting, through ``torch.compile``: Q-values ``[R, N, A]`` of one observation
    per agent ``[R, N, F]``, from ``net``'s own parameters (shared, not copied).

    A collector calls its policy once per env step on ``R × N`` single observations, where
    eager batched products cost several times the arithmetic (one tiny product per network);
    the compiler turns each layer into one loop over the networks. The networks are passed to
    the compiled function as plain tensors, whose guards are cheaper to check than a module's.
    ``net`` may also be a :class:`~sosrl.modules.shared.SharedDuelingQNet` (one network per
    run, its ``core``, evaluated on the run's N observations). Other shapes, and calls that
    build an autograd graph, go to ``net`` itself. The same values as ``net`` up to float
    rounding.
    """

    def __init__(self, net: nn.Module):
        super().__init__()
        self.net = net
        self._q_values = torch.compile(_acting_q_values)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        net = self.net
        core: BatchedDuelingQNet = getattr(net, "core", net)
        runs, agents = net.n_runs, net.n_agents
        one_each = observation.shape == (runs, agents, net.in_features)
        if not one_each or core._builds_graph(observation):
            return net(observation)
        inputs = with_agent_ids(observation, core.agent_ids)
        # [networks, observations each, F + M]: one each, or a shared network's N.
        x = inputs.reshape(core.n_networks, -1, core.input_width)
        q = self._q_values(x, tuple(core.weights), tuple(core.biases))
        return q.reshape(runs, agents, -1)


def _acting_q_values(
    x: torch.Tensor, weights: tuple[torch.Tensor, ...], biases: tuple[torch.Tensor, ...]
) -> torch.Tensor:
    """Stacked networks' forward pass ``[K, B, F]`` → ``[K, B, A]`` as a function of their
    parameters."""
    x = _hidden_layers(x, weights, biases)
    # A few rows per network: the dueling head on the outputs costs less than folding it into
    # the weights (the fold is a product over every network's last layer).
    return dueling_fold(stacked_affine(biases[-1], x, weights[-1]))
