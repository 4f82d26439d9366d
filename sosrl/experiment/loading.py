"""How presets, YAML files and overrides make the config of a sosrl job,
:class:`~sosrl.experiment.schema.ExperimentConfig`.

A config source is a preset name (a file ``configs/NAME.yaml`` shipped with sosrl) or a path to
a YAML file; ``key.sub=value`` overrides apply on top. The ``env`` section's schema is chosen by
``task``. Every error names the field and the value, before anything runs.

Example:
    >>> cfg = load_config("box_pushing_quick", ["n_agents=3", "train.runs=8"])
    >>> cfg.n_agents, cfg.train.runs, cfg.env.w_f
    (3, 8, 1.0)
"""

from __future__ import annotations

import dataclasses
import itertools
from importlib import resources
from pathlib import Path
from typing import Any

from sosrl.config import ConfigError, apply_overrides, from_dict, load_yaml, to_dict
from sosrl.envs.registry import TASKS, get_task
from sosrl.experiment.schema import ExperimentConfig, check_learner


def preset_dir() -> Path:
    """The folder of shipped presets: inside the installed package, else the source tree's."""
    packaged = resources.files("sosrl") / "_configs"
    if packaged.is_dir():
        return Path(str(packaged))
    return Path(__file__).resolve().parents[2] / "configs"


def presets() -> list[str]:
    """Names of the shipped presets."""
    return sorted(p.stem for p in preset_dir().glob("*.yaml"))


def read_source(source: str) -> dict[str, Any]:
    """Plain data of a preset name or a YAML path (a file with nothing in it is refused, as
    an empty study file is: a config given is meant to say something)."""
    path = Path(source)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if not path.is_file():
            raise ConfigError("config", source, "no such config file")
        return load_yaml(path, empty_ok=False)
    preset = preset_dir() / f"{source}.yaml"
    if not preset.is_file():
        raise ConfigError("config", source, f"not a YAML file nor a preset; presets: {presets()}")
    return load_yaml(preset)


def build(data: dict[str, Any]) -> ExperimentConfig:
    """Build an :class:`ExperimentConfig` from plain data, strictly."""
    data = dict(data)
    env_data = data.pop("env", None)
    task, train = data.get("task", ExperimentConfig.task), data.get("train")
    if isinstance(task, str) and task in TASKS and (train is None or isinstance(train, dict)):
        # Keys the config leaves out take the paper's values for its task (SPEC §1), not
        # box-pushing's; anything else is from_dict's to reject, by name.
        data["train"] = {**TASKS[task].train_defaults, **(train or {})}
    cfg = from_dict(ExperimentConfig, data)
    task = get_task(cfg.task)
    env = from_dict(task.config_cls, task.env_defaults(env_data), prefix="env")
    if getattr(env, "backend", "torch") == "pymunk" and cfg.train.device != "cpu":
        reason = f"the pymunk back-end runs on the CPU only (train.device is {cfg.train.device})"
        raise ConfigError("env.backend", env.backend, reason)
    largest = env.largest_team()
    if largest is not None and cfg.n_agents > largest:
        reason = (
            f"this layout holds at most {largest} agents: a larger team's random pushes carry "
            "the box into a wall or an obstacle at the first step of nearly every episode"
        )
        raise ConfigError("n_agents", cfg.n_agents, reason)
    check_learner(cfg, task.state)
    return dataclasses.replace(cfg, env=env)


def load_config(source: str, overrides: list[str] | tuple[str, ...] = ()) -> ExperimentConfig:
    """The config of ``source`` (preset or YAML path) with ``key=value`` overrides applied."""
    return build(apply_overrides(read_source(source), list(overrides)))


def load_configs(
    source: str, overrides: list[str] | tuple[str, ...] = ()
) -> list[tuple[dict[str, Any], ExperimentConfig]]:
    """Like :func:`load_config`, where an env field that may differ between worlds can take a
    list of values (``env.w_f=[0,1,10]``: one config per value; several such keys: one per
    combination). Returns each config with its values ``{"env.w_f": 0, ...}`` (``{}`` and the
    one config when no key takes a list)."""
    data = apply_overrides(read_source(source), list(overrides))
    listed = _listed_values(data)
    if not listed:
        return [({}, build(data))]
    configs = []
    for combo in itertools.product(*listed.values()):
        values = dict(zip(listed, combo, strict=True))
        env = {**data.get("env", {}), **{k.removeprefix("env."): v for k, v in values.items()}}
        try:
            configs.append((values, build({**data, "env": env})))
        except ConfigError as err:
            raise ConfigError(
                f"{values_name(values)}: {err.field}", err.value, err.reason
            ) from None
    return configs


def _listed_values(data: dict[str, Any]) -> dict[str, list[Any]]:
    """The env keys of ``data`` that take a list of values rather than a value."""
    task, env = data.get("task", ExperimentConfig.task), data.get("env")
    if not isinstance(task, str) or task not in TASKS or not isinstance(env, dict):
        return {}
    cls = TASKS[task].config_cls
    kinds = {f.name: f.type for f in dataclasses.fields(cls)}
    listed = {}
    for key in cls.PER_WORLD:
        value = env.get(key)
        if not isinstance(value, list) or not value:
            continue
        is_tuple = str(kinds[key]).startswith("tuple")
        if not is_tuple or all(
            isinstance(v, list) for v in value
        ):  # a tuple field: a list of lists
            # Two equal values would make two cells train the same runs under one name.
            seen = []
            for v in value:
                if v in seen:
                    raise ConfigError(f"env.{key}", value, f"lists {v!r} twice; values must differ")
                seen.append(v)
            listed[f"env.{key}"] = value
    return listed


def values_name(values: dict[str, Any]) -> str:
    """A folder name for grid values, e.g. ``n_agents=3,env.w_f=10`` (only a name: the values
    themselves are stored beside it)."""
    return ",".join(f"{k}={v}" for k, v in values.items()).replace("/", "_").replace(" ", "")


def resolved(cfg: ExperimentConfig) -> dict[str, Any]:
    """Plain data of a config, to save beside a run: every key, but those whose values its
    named layout gives (``env.layout``), so that the file read back with an override of the
    layout takes the new layout's values."""
    data = to_dict(cfg)
    data["env"] = get_task(cfg.task).env_saved(data["env"])
    return data
