"""Control layer: the reference MPC of the paper and the Hard/Soft-MPC baselines (numpy + casadi).

Never imports SUMO or torch; shares only config types with ``latent_mpc.sim``.
"""

from latent_mpc.config import MPCConfig
from latent_mpc.control.fallback import PlanFollower
from latent_mpc.control.mpc import (OBSTACLE_COLUMNS, GuardedMPC, HardMPC, MPCInputError, MPCSolution, ReferenceMPC,
                                    SoftMPC, decode_z, preset)
from latent_mpc.control.tracker import ReferenceTracker, goal_state

__all__ = ["MPCConfig", "ReferenceMPC", "HardMPC", "SoftMPC", "GuardedMPC", "MPCSolution", "MPCInputError", "PlanFollower",
           "ReferenceTracker", "OBSTACLE_COLUMNS", "decode_z", "goal_state", "preset"]
