"""What the batched task envs share: partial resets without TorchRL's masked merge."""

from __future__ import annotations

import torch
from torchrl.envs import EnvBase

from sosrl.envs.outcome import Outcome


class WorldsEnv(EnvBase):
    """An ``EnvBase`` over ``num_envs`` independent worlds whose ``_reset`` returns every
    world's current data: fresh where ``"_reset"`` is set, unchanged elsewhere."""

    num_envs: int
    _state_names: tuple[str, ...] = ("pose", "steps", "region", "obs")
    """State tensors ``self._<name>`` that a checkpoint saves."""

    def checkpoint_state(self) -> dict:
        """The worlds' state and the generator's, as plain tensors (for training checkpoints)."""
        state = {name: getattr(self, f"_{name}").clone() for name in self._state_names}
        state["components"] = {k: v.clone() for k, v in self._components.items()}
        state["rng"] = self.rng.get_state()
        return state

    def load_checkpoint_state(self, state: dict) -> None:
        """Restore what :meth:`checkpoint_state` returned; shapes must match this env."""
        for name in self._state_names:
            current = getattr(self, f"_{name}")
            if state[name].shape != current.shape:
                raise ValueError(
                    f"checkpoint {name} has shape {tuple(state[name].shape)}, "
                    f"this env {tuple(current.shape)}"
                )
            setattr(self, f"_{name}", state[name].to(current.device, current.dtype))
        self._components = {k: v.to(self.device) for k, v in state["components"].items()}
        self.rng.set_state(state["rng"])

    def _reset_proc_data(self, tensordict, tensordict_reset):
        # _reset returns every world's current data, fresh where "_reset" is set and unchanged
        # elsewhere, so its output replaces the input wholesale: the base class's masked merge
        # (a `where` over every entry, the most expensive part of a partial reset) is not needed.
        # Two things of that merge are kept: worlds not reset keep their done flags and outcome,
        # and worlds reset must come back not done. Input entries the env does not produce
        # (e.g. a policy's outputs) are kept as they are, not zeroed.
        mask = None if tensordict is None else tensordict.pop("_reset", None)
        if mask is None:
            return super()._reset_proc_data(tensordict, tensordict_reset)
        self._complete_done(self.full_done_spec, tensordict_reset)
        keep = ~mask.reshape(self.num_envs, 1)
        for key in ("done", "terminated", "truncated"):
            if key in tensordict.keys():
                tensordict_reset.set(key, tensordict.get(key) & keep)
        if ("info", "outcome") in tensordict.keys(True):
            outcome = torch.where(keep[:, 0], tensordict.get(("info", "outcome")), Outcome.RUNNING)
            tensordict_reset.set(("info", "outcome"), outcome)
        return tensordict.update(tensordict_reset)
