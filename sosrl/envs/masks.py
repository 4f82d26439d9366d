"""Comparisons and selections as float arithmetic, for the batched env functions.

On the CPU, PyTorch's comparison kernels (``>=``, ``<=``), ``torch.where`` with a scalar branch
and reductions over integer tensors cost 4–100× an ``add`` of the same size, while ``sign``,
``clamp``, ``minimum`` and float ``amin`` / ``amax`` run at ``add`` speed. The hot paths of the
environments (contact tests over ``[substeps, worlds]``, sensor tests over
``[candidates, worlds]``) therefore carry their conditions as float masks in {0, 1} and select
with a blend. Each helper is exact for finite inputs: a mask is 1.0 or 0.0, never in between.
"""

from __future__ import annotations

from collections.abc import Callable

import torch


def at_least_zero(x: torch.Tensor) -> torch.Tensor:
    """``(x >= 0)`` as floats in {0, 1}."""
    return (x.sign() + 1.0).clamp_max(1.0)


def above_zero(x: torch.Tensor) -> torch.Tensor:
    """``(x > 0)`` as floats in {0, 1}."""
    return x.sign().clamp_min(0.0)


def blend(mask: torch.Tensor, if_one: torch.Tensor | float, if_zero: torch.Tensor) -> torch.Tensor:
    """``where(mask, if_one, if_zero)`` for a float ``mask`` in {0, 1} and finite values.

    ``lerp`` returns its end points exactly at weights 0 and 1 (it computes from the nearer end),
    so the result is bit-identical to the ``where``.
    """
    if not isinstance(if_one, torch.Tensor):
        if_one = if_zero.new_tensor(if_one)
    return torch.lerp(if_zero, if_one, mask)


def on_worlds(
    needed: torch.Tensor,
    fn: Callable[..., tuple[torch.Tensor, ...]],
    *inputs: torch.Tensor,
    out_dim: int = -1,
) -> tuple[torch.Tensor, ...]:
    """``fn(*inputs)`` computed only for the worlds that need it, zeros for the others.

    ``inputs`` are ``[..., E]``, worlds last; ``fn``'s outputs hold worlds in dimension
    ``out_dim``. ``needed`` ``[E]`` (bool) comes from a conservative broad phase, so ``fn``
    gives zeros wherever it is False. On the CPU the needed worlds are gathered, computed and
    scattered back, which pays when few worlds are near anything (exact contact and sensor
    tests); on other devices ``fn`` runs on every world, since gathering by a data-dependent
    count would wait on the device each step, and under ``torch.compile`` too. Both give the
    same values.
    """
    if needed.device.type != "cpu" or torch.compiler.is_compiling():
        return fn(*inputs)  # (a compiled graph fuses the dense form; it cannot gather)
    index = needed.nonzero().flatten()
    outputs = fn(*(x.index_select(-1, index) for x in inputs))
    full = []
    for out in outputs:
        shape = list(out.shape)
        shape[out_dim] = needed.shape[0]
        full.append(out.new_zeros(shape).index_copy_(out_dim, index, out))
    return tuple(full)
