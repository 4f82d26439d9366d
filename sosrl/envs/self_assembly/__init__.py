"""T-shape self-assembly (SPEC §3): agents push a box into a T against a static target.

:class:`SelfAssemblyEnv` runs either the batched torch twin or the pymunk reference.
"""

from sosrl.envs.self_assembly.config import SelfAssemblyConfig
from sosrl.envs.self_assembly.env import SelfAssemblyEnv

__all__ = ["SelfAssemblyConfig", "SelfAssemblyEnv"]
