"""Per-(run, agent) dueling Q-networks as TensorDict modules, usable by any TorchRL code."""

from sosrl.modules.dueling import BatchedDuelingQNet, CompiledActing
from sosrl.modules.policy import (
    TensorOutModule,
    exploration,
    exploring_policy,
    greedy_actions,
    q_actor,
    q_net_for_env,
)

__all__ = [
    "BatchedDuelingQNet",
    "CompiledActing",
    "TensorOutModule",
    "exploration",
    "exploring_policy",
    "greedy_actions",
    "q_actor",
    "q_net_for_env",
]
