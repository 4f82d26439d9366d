"""Per-(run, agent) dueling Q-networks as TensorDict modules, usable by any TorchRL code: one
network per agent, one shared by a run's agents, and per-run value mixers."""

from sosrl.modules.dueling import BatchedDuelingQNet, CompiledActing, with_agent_ids
from sosrl.modules.exploration import PerRunEGreedyModule
from sosrl.modules.mixers import PerRunQMixer
from sosrl.modules.policy import (
    TensorOutModule,
    exploration,
    exploring_policy,
    greedy_actions,
    q_actor,
    q_net_for_env,
)
from sosrl.modules.saving import load_networks, save_networks
from sosrl.modules.shared import SharedDuelingQNet

__all__ = [
    "BatchedDuelingQNet",
    "CompiledActing",
    "PerRunEGreedyModule",
    "PerRunQMixer",
    "SharedDuelingQNet",
    "TensorOutModule",
    "exploration",
    "exploring_policy",
    "greedy_actions",
    "load_networks",
    "q_actor",
    "q_net_for_env",
    "save_networks",
    "with_agent_ids",
]
