"""T-shape self-assembly (SPEC §3): the batched torch twin's pure functions.

The TorchRL env around them and the pymunk reference back-end are still to come; the physics,
observation and reward here are complete and tested.
"""

from sosrl.envs.self_assembly.config import SelfAssemblyConfig

__all__ = ["SelfAssemblyConfig"]
