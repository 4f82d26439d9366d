"""Which trained networks play in a test team (SPEC §4, "Deployment").

Networks trained with ``#Tr`` agents are tested with ``#Ts`` agents: when ``#Ts >= #Tr`` every
trained network plays, plus ``#Ts - #Tr`` extra copies drawn at random (with replacement) from
the set; when ``#Ts < #Tr``, ``#Ts`` networks are drawn without replacement. The draw is made
anew for every test episode (here: every world), and the agents' order is shuffled.
"""

from __future__ import annotations

import torch


def draw_teams(
    n_trained: int, n_test: int, n_worlds: int, generator: torch.Generator
) -> torch.Tensor:
    """Network indices ``[W, #Ts]`` in ``[0, #Tr)``: one team per world, by the spec's rule."""
    if n_trained < 1 or n_test < 1 or n_worlds < 1:
        raise ValueError(
            f"need n_trained, n_test, n_worlds >= 1, got {n_trained}, {n_test}, {n_worlds}"
        )
    # A random permutation of the trained networks in every world.
    perm = torch.rand(n_worlds, n_trained, generator=generator).argsort(dim=1)
    if n_test <= n_trained:
        return perm[:, :n_test]
    extra = torch.randint(n_trained, (n_worlds, n_test - n_trained), generator=generator)
    team = torch.cat((perm, extra), dim=1)
    order = torch.rand(n_worlds, n_test, generator=generator).argsort(dim=1)
    return team.gather(1, order)
