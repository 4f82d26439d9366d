"""Networks on disk: ``networks.pt`` holds every run's networks as plain tensors and numbers.

A file is a dict with the format tag, the sizes (runs, agents, inputs, hidden widths, actions,
agent-index width),
the stacked weights and biases of :class:`~sosrl.modules.BatchedDuelingQNet` and free ``meta``
data; it is written atomically and read with ``torch.load(..., weights_only=True)``, so loading
a file never runs code from it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from sosrl.errors import LOAD_ERRORS, ArtifactError
from sosrl.files import save_torch
from sosrl.modules.dueling import BatchedDuelingQNet

NETWORKS_FORMAT = "sosrl.networks/1"


def save_networks(net: BatchedDuelingQNet, path: str | Path, meta: dict[str, Any]) -> Path:
    """Write ``net`` to ``path`` as plain tensors and numbers, atomically."""
    payload = {
        "format": NETWORKS_FORMAT,
        "runs": net.n_runs,
        "agents": net.n_agents,
        "in_features": net.in_features,
        "hidden": list(net.hidden),
        "n_actions": net.n_actions,
        "agent_ids": net.agent_ids,
        "weights": [w.detach().cpu().clone() for w in net.weights],
        "biases": [b.detach().cpu().clone() for b in net.biases],
        "meta": meta,
    }
    return save_torch(payload, path)


def load_networks(path: str | Path, device: str = "cpu") -> BatchedDuelingQNet:
    """The networks saved in ``path`` (:func:`save_networks`) as a
    :class:`~sosrl.modules.BatchedDuelingQNet` on ``device``.

    Raises:
        ArtifactError: naming the file, when it is no sosrl networks file or its tensors do not
            fit the sizes it records.
    """
    path = Path(path)
    try:
        payload = torch.load(path, map_location=device, weights_only=True)
    except torch.OutOfMemoryError:
        raise
    except LOAD_ERRORS as err:  # a missing, truncated, foreign or hostile file
        raise ArtifactError(path, f"not a sosrl networks file ({type(err).__name__})") from None
    if not isinstance(payload, dict) or payload.get("format") != NETWORKS_FORMAT:
        raise ArtifactError(path, f"not a sosrl networks file (format {NETWORKS_FORMAT} expected)")
    try:
        net = BatchedDuelingQNet(
            payload["runs"],
            payload["agents"],
            payload["in_features"],
            payload["hidden"],
            payload["n_actions"],
            device=device,
            agent_ids=payload.get("agent_ids", 0),  # files written before agent indices: none
        )
        tensors = [*payload["weights"], *payload["biases"]]
    except (KeyError, TypeError, ValueError) as err:
        raise ArtifactError(path, f"not a whole sosrl networks file ({err!r})") from None
    params = [*net.weights, *net.biases]
    if len(tensors) != len(params):
        raise ArtifactError(path, f"{len(tensors)} tensors where {len(params)} were expected")
    with torch.no_grad():
        for dst, src in zip(params, tensors, strict=True):
            if not isinstance(src, torch.Tensor) or dst.shape != src.shape:
                shape = tuple(src.shape) if isinstance(src, torch.Tensor) else type(src).__name__
                raise ArtifactError(
                    path, f"tensor of shape {shape} where {tuple(dst.shape)} was expected"
                )
            dst.copy_(src)
    return net
