"""The top-level config of a sosrl job, and how presets, YAML files and overrides make one.

A config source is a preset name (a file ``configs/NAME.yaml`` shipped with sosrl) or a path to
a YAML file; ``key.sub=value`` overrides apply on top. The ``env`` section's schema is chosen by
``task``. Every error names the field and the value, before anything runs.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from sosrl.config import ConfigError, apply_overrides, check, from_dict, load_yaml, to_dict
from sosrl.envs.registry import TASKS, get_task
from sosrl.trainers.config import TrainConfig


@dataclass(frozen=True)
class ExperimentConfig:
    """What to run: the task, the team, how to train it, and the env parameters.

    ``env`` holds the task's own config dataclass (e.g.
    :class:`~sosrl.envs.box_pushing.BoxPushingConfig`).
    """

    task: str = "box_pushing"
    n_agents: int = 5
    """Team size N."""
    seed: int = 0
    train: TrainConfig = field(default_factory=TrainConfig)
    env: Any = None

    def validate(self, prefix: str = "") -> None:
        check(self.task in TASKS, "task", self.task, f"must be one of {sorted(TASKS)}")
        check(self.n_agents >= 1, "n_agents", self.n_agents, "must be an integer >= 1")
        check(self.seed >= 0, "seed", self.seed, "must be an integer >= 0")


def preset_dir() -> Path:
    """The folder of shipped presets: inside the installed package, else the source tree's."""
    packaged = resources.files("sosrl") / "_configs"
    if packaged.is_dir():
        return Path(str(packaged))
    return Path(__file__).resolve().parent.parent / "configs"


def presets() -> list[str]:
    """Names of the shipped presets."""
    return sorted(p.stem for p in preset_dir().glob("*.yaml"))


def read_source(source: str) -> dict[str, Any]:
    """Plain data of a preset name or a YAML path."""
    path = Path(source)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if not path.is_file():
            raise ConfigError("config", source, "no such config file")
        return load_yaml(path)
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
    env = from_dict(get_task(cfg.task).config_cls, env_data, prefix="env")
    return dataclasses.replace(cfg, env=env)


def load_config(source: str, overrides: list[str] | tuple[str, ...] = ()) -> ExperimentConfig:
    """The config of ``source`` (preset or YAML path) with ``key=value`` overrides applied."""
    return build(apply_overrides(read_source(source), list(overrides)))


def resolved(cfg: ExperimentConfig) -> dict[str, Any]:
    """Plain data of a config, to save beside a run."""
    return to_dict(cfg)
