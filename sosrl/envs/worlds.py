"""The shell the batched task envs share around their pure functions.

Both tasks hold ``E`` worlds of ``N`` agents with the same key layout: a shared observation per
agent, six pushes, the team reward per agent, done flags, and an ``"info"`` group with the box's
pose, the step count, the outcome and the weighted reward terms. :class:`WorldsEnv` builds those
specs and output tensordicts, resets masked worlds, and does a collector's partial resets
directly rather than through TorchRL's generic reset and merge.

Each world draws its agents' start regions from a stream of its own (:mod:`sosrl.streams`),
seeded by the world's seed and counted by its own resets: what world ``w`` draws does not depend
on how many worlds the env holds or on when the others reset. ``seed=s`` gives world ``w`` the
seed of run ``w`` of :func:`~sosrl.streams.run_seeds` ``(s, E)``, the same as a training's run
``w``; :meth:`WorldsEnv.set_world_seeds` sets any seeds.
"""

from __future__ import annotations

import abc
import dataclasses
from collections.abc import Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from sosrl.envs.step import N_ACTIONS, Outcome
from sosrl.streams import Stream, fresh_seed, run_seeds
from sosrl.torchrl_compat import tensordict_unchecked


def world_configs(config: Any, num_envs: int, per_world: Sequence[Any] | None) -> list[Any]:
    """One config per world: ``config`` for every world, or ``per_world`` (``num_envs``
    configs) checked to differ from ``config`` only in the fields its class lets differ
    between worlds (``PER_WORLD``: reward parameters and the time limit)."""
    if per_world is None:
        return [config] * num_envs
    per_world = list(per_world)
    if len(per_world) != num_envs:
        raise ValueError(f"need one config per world: {num_envs} worlds, {len(per_world)}")
    allowed = set(type(config).PER_WORLD)
    for i, other in enumerate(per_world):
        if type(other) is not type(config):
            raise TypeError(f"world {i}: a {type(other).__name__}, not a {type(config).__name__}")
        if other is config:
            continue
        for f in dataclasses.fields(config):
            if f.name not in allowed and getattr(other, f.name) != getattr(config, f.name):
                raise ValueError(
                    f"world {i}: env.{f.name} may not differ between the worlds of one env "
                    f"(those that may: {sorted(allowed)})"
                )
    return per_world


def check_sizes(num_envs: object, n_agents: object, dtype: torch.dtype) -> None:
    """Clear errors for bad constructor arguments."""
    for name, value in (("num_envs", num_envs), ("n_agents", n_agents)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    if not dtype.is_floating_point:
        raise ValueError(f"dtype must be a floating dtype, got {dtype}")


class WorldsEnv(EnvBase):
    """An ``EnvBase`` over ``num_envs`` independent worlds whose ``_reset`` returns every
    world's current data: fresh where ``"_reset"`` is set, unchanged elsewhere.

    Subclasses set ``self._pose``, ``_steps``, ``_region``, ``_obs``, ``_start_obs`` and
    ``_components`` and call :meth:`_make_specs`; their ``_step`` ends with :meth:`_output`.
    """

    num_envs: int
    n_agents: int
    _state_names: tuple[str, ...] = ("pose", "steps", "region", "obs", "resets")
    """State tensors ``self._<name>`` that a checkpoint saves."""
    _extra_info: tuple[str, ...] = ()
    """Further ``[E, 3]`` state tensors ``self._<name>`` reported under ``"info"``."""

    def _make_specs(self, width: int, components: tuple[str, ...], bounded: bool) -> None:
        e, n, dev, dt = self.num_envs, self.n_agents, self.device, self.dtype
        obs = (
            Bounded(-1.0, 1.0, (e, n, width), device=dev, dtype=dt)
            if bounded
            else Unbounded((e, n, width), device=dev, dtype=dt)
        )
        self.observation_spec = Composite(
            agents=Composite(
                observation=obs,
                region=Categorical(N_ACTIONS, (e, n), device=dev, dtype=torch.long),
                shape=(e, n),
            ),
            info=Composite(
                box_pose=Unbounded((e, 3), device=dev, dtype=dt),
                **{name: Unbounded((e, 3), device=dev, dtype=dt) for name in self._extra_info},
                step_count=Unbounded((e,), device=dev, dtype=torch.long),
                outcome=Categorical(len(Outcome), (e,), device=dev, dtype=torch.long),
                **{f"reward_{k}": Unbounded((e,), device=dev, dtype=dt) for k in components},
                shape=(e,),
            ),
            shape=(e,),
        )
        self.action_spec = Composite(
            agents=Composite(
                action=Categorical(N_ACTIONS, (e, n), device=dev, dtype=torch.long), shape=(e, n)
            ),
            shape=(e,),
        )
        self.reward_spec = Composite(
            agents=Composite(reward=Unbounded((e, n, 1), device=dev, dtype=dt), shape=(e, n)),
            shape=(e,),
        )
        self.done_spec = Composite(
            done=Categorical(2, (e, 1), device=dev, dtype=torch.bool),
            terminated=Categorical(2, (e, 1), device=dev, dtype=torch.bool),
            truncated=Categorical(2, (e, 1), device=dev, dtype=torch.bool),
            shape=(e,),
        )

    _n_sectors: int
    """How many leading observation entries are sensor sectors (drawn by :meth:`render`)."""

    @abc.abstractmethod
    def _frame(self, config, pose, regions, sectors, scale: float, caption: str | None):
        """Draw one world's state: the task's ``render_frame``."""

    def render(
        self,
        world: int = 0,
        scale: float = 1.0,
        caption: str | None = None,
        sectors: bool = True,
    ):
        """An RGB frame ``[H, W, 3]`` (uint8) of world ``world``'s current state: walls,
        obstacles or target, the box, the agents on their regions and (``sectors``) the lit
        sensor sectors."""
        if not 0 <= world < self.num_envs:
            raise IndexError(f"world must be in [0, {self.num_envs}), got {world}")
        lit = self._obs[world, : self._n_sectors].tolist() if sectors else None
        return self._frame(
            self.config,
            self._pose[world].cpu(),
            self._region[world].tolist(),
            lit,
            scale=scale,
            caption=caption,
        )

    def _set_seed(self, seed: int | None) -> None:
        seed = fresh_seed() if seed is None else int(seed)
        self.set_world_seeds(run_seeds(seed, self.num_envs))

    def set_world_seeds(self, seeds: list[int] | torch.Tensor) -> None:
        """Seed every world's own stream of start draws ``seeds`` ``[E]`` and restart it:
        world ``w``'s draws are a function of ``seeds[w]`` and its count of resets alone."""
        seeds = torch.as_tensor(seeds, dtype=torch.int64).reshape(-1)
        if seeds.numel() != self.num_envs:
            raise ValueError(f"need one seed per world: {self.num_envs} worlds, {seeds.numel()}")
        self._world_seeds = seeds.clone()
        self._starts = Stream("start_regions", seeds, self.n_agents, device=self.device)
        self._resets = torch.zeros(self.num_envs, dtype=torch.long, device=self.device)

    def _output(
        self,
        outcome: torch.Tensor,
        terminated: torch.Tensor,
        truncated: torch.Tensor,
        reward: torch.Tensor | None,
    ) -> TensorDictBase:
        """The output tensordict from the current state (copies, so that a caller editing it in
        place cannot move the worlds)."""
        e, n = self.num_envs, self.n_agents
        agents = {
            "observation": self._obs[:, None, :].expand(e, n, self._obs.shape[-1]),
            "region": self._region.clone(),
        }
        if reward is not None:
            agents["reward"] = reward[:, None, None].expand(e, n, 1)
        info = {f"reward_{k}": v for k, v in self._components.items()}
        info.update(box_pose=self._pose.clone(), step_count=self._steps.clone(), outcome=outcome)
        info.update({name: getattr(self, f"_{name}").clone() for name in self._extra_info})
        # Built without TensorDict's per-entry validation (the shapes are the specs', which
        # `check_env_specs` tests hold the env to): it is most of the cost of this function.
        new = tensordict_unchecked
        return new(
            {
                "agents": new(agents, batch_size=(e, n), device=self.device),
                "info": new(info, batch_size=(e,), device=self.device),
                "terminated": terminated[:, None],
                "truncated": truncated[:, None],
                "done": (terminated | truncated)[:, None],
            },
            batch_size=(e,),
            device=self.device,
        )

    def _reset_worlds(self, mask: torch.Tensor) -> None:
        """Reset the state of the worlds where ``mask`` ``[E]`` (bool) is set.

        Start pose, step count 0, regions drawn anew, the start observation, reward terms 0;
        worlds not reset keep everything, including the terms of the step that led there.
        The state tensors are replaced, never written in place: earlier outputs may hold views
        of them.
        """
        # Rows written by index rather than a masked `where` over every world: far cheaper when
        # few worlds reset, as in a collector's partial resets. Each reset world draws its
        # regions from its own stream, at its own count of resets.
        worlds = mask.nonzero().reshape(-1)
        index = (worlds,)
        regions = self._starts.integers(N_ACTIONS, self._resets[worlds], runs=worlds)  # [K, N]
        self._resets = self._resets.index_put(index, self._resets[worlds] + 1)
        self._pose = self._pose.index_put(index, self.params.start_pose)
        self._steps = self._steps.index_put(index, self._steps.new_zeros(()))
        self._region = self._region.index_put(index, regions)
        self._obs = self._obs.index_put(index, self._start_obs)
        zero = self._obs.new_zeros(())
        self._components = {k: v.index_put(index, zero) for k, v in self._components.items()}
        for name in self._extra_info:  # velocities and the like start at rest
            setattr(self, f"_{name}", getattr(self, f"_{name}").index_put(index, zero))

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        every = torch.ones(self.num_envs, dtype=torch.bool, device=self.device)
        self._reset_worlds(every if mask is None else mask.reshape(self.num_envs))
        false = torch.zeros(self.num_envs, dtype=torch.bool, device=self.device)
        outcome = torch.full_like(self._steps, int(Outcome.RUNNING))
        return self._output(outcome, false, false, None)

    def maybe_reset(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Reset the worlds that ``tensordict`` (a step's ``step_mdp`` output) marks done.

        The same result as ``EnvBase.maybe_reset`` (a test holds the two equal), written
        directly: the done worlds are reset and every entry the env produces is replaced by
        the worlds' current data, which is fresh where a world was reset and what the step left
        elsewhere. TorchRL's generic path (``reset`` with a ``"_reset"`` mask, then a merge of
        its output) costs several times more, and it runs after nearly every step of a
        collector over hundreds of worlds.
        """
        done = tensordict.get("done").reshape(self.num_envs)
        if not done.any():
            return tensordict
        self._reset_worlds(done)
        outcome = torch.where(done, int(Outcome.RUNNING), tensordict.get(("info", "outcome")))
        false = torch.zeros_like(done)
        return tensordict.update(self._output(outcome, false, false, None))

    _world_configs: list[Any]
    """Each world's config (``per_world``, or the env's config for every world)."""
    _build_options: dict[str, Any]
    """The constructor's keywords (besides sizes, configs, device and dtype) a copy is built
    with."""

    @property
    def selectable(self) -> bool:
        """Whether :meth:`select_worlds` copies worlds exactly (every back-end but pymunk)."""
        return True

    def select_worlds(self, worlds: torch.Tensor) -> WorldsEnv:
        """A new env of this env's worlds ``worlds`` (``[K]`` indices, in that order), each in
        the state it is in now, with its own config, seed and count of resets.

        Every step of the pure functions is elementwise over worlds, so each world of the copy
        goes on exactly as it would have here: how a test stops stepping the worlds whose
        episode has ended (:func:`~sosrl.rollouts.episode.play`). Only where
        :attr:`selectable`.
        """
        if not self.selectable:
            raise ValueError(f"the worlds of {type(self).__name__} cannot be copied exactly")
        index = torch.as_tensor(worlds, dtype=torch.long).reshape(-1).cpu()
        configs = [self._world_configs[i] for i in index.tolist()]
        copy = type(self)(
            len(configs),
            self.n_agents,
            self.config,
            device=self.device,
            dtype=self.dtype,
            per_world=configs,
            **self._build_options,
        )
        copy.load_checkpoint_state(_rows(self.checkpoint_state(), index.to(self.device)))
        return copy

    def checkpoint_state(self) -> dict:
        """The worlds' state, their seeds and reset counts, as plain tensors (for training
        checkpoints)."""
        state = {name: getattr(self, f"_{name}").clone() for name in self._state_names}
        state["components"] = {k: v.clone() for k, v in self._components.items()}
        state["world_seeds"] = self._world_seeds.clone()
        return state

    def load_checkpoint_state(self, state: dict) -> None:
        """Restore what :meth:`checkpoint_state` returned (the worlds' seeds too); shapes must
        match this env."""
        self.set_world_seeds(state["world_seeds"])
        for name in self._state_names:
            if name == "resets" and name not in state:
                # A self-assembly checkpoint of sosrl 0.3 or earlier, which kept no counts:
                # its worlds resume drawing their start regions from count 0, as they did.
                continue
            current = getattr(self, f"_{name}")
            if state[name].shape != current.shape:
                raise ValueError(
                    f"checkpoint {name} has shape {tuple(state[name].shape)}, "
                    f"this env {tuple(current.shape)}"
                )
            setattr(self, f"_{name}", state[name].to(current.device, current.dtype))
        self._components = {k: v.to(self.device) for k, v in state["components"].items()}


def _rows(state: Any, index: torch.Tensor) -> Any:
    """Every tensor of a (nested) :meth:`WorldsEnv.checkpoint_state` at the worlds ``index``."""
    if isinstance(state, dict):
        return {k: _rows(v, index) for k, v in state.items()}
    return state[index.to(state.device)]
