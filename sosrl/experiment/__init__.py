"""The config of a sosrl job: its typed schema and how presets, YAML files and overrides make it.

:class:`ExperimentConfig` (task, team size, seed, the task's env config) holds
:class:`TrainConfig`, the hyper-parameters of the learners (SPEC §1: IQL, VDN, QMIX, shared
networks); both are
in :mod:`sosrl.experiment.schema`, with the env configs a training derives from them (an
episode's, the greedy test's). :func:`load_config` (:mod:`sosrl.experiment.loading`) reads a
preset name or a YAML file and applies dotted overrides.

Example:
    >>> cfg = load_config("box_pushing_quick", ["n_agents=3"])
    >>> cfg.n_agents, type(cfg.train).__name__
    (3, 'TrainConfig')
"""

from sosrl.experiment.loading import (
    build,
    load_config,
    load_configs,
    preset_dir,
    presets,
    read_source,
    resolved,
    values_name,
)
from sosrl.experiment.schema import (
    ExperimentConfig,
    TrainConfig,
    episode_env,
    greedy_env,
    in_env_steps,
    unplaced,
)

__all__ = [
    "ExperimentConfig",
    "TrainConfig",
    "build",
    "episode_env",
    "greedy_env",
    "in_env_steps",
    "load_config",
    "load_configs",
    "preset_dir",
    "presets",
    "read_source",
    "resolved",
    "unplaced",
    "values_name",
]
