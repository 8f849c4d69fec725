"""Simulation layer: SUMO ring road, ego bicycle model, centerline frame, lidar, gymnasium env.

Imports numpy, libsumo/sumolib and gymnasium only; never torch or casadi.
"""

from latent_mpc.sim.env import ENV_ID, ORACLE_COLUMNS, REASONS, REWARD_TERMS, RingRoadEnv
from latent_mpc.sim.network import NetError
from latent_mpc.sim.sumo import SumoError
from latent_mpc.sim.traffic import TrafficError

__all__ = ["ENV_ID", "ORACLE_COLUMNS", "REASONS", "REWARD_TERMS", "RingRoadEnv", "NetError", "SumoError",
           "TrafficError"]
