"""latent-mpc: learning the references of online MPC for urban self-driving, on SUMO."""

import gymnasium as _gym

__version__ = "0.1.0"

if "latent_mpc/RingRoad-v0" not in _gym.registry:
    _gym.register(id="latent_mpc/RingRoad-v0", entry_point="latent_mpc.sim.env:RingRoadEnv")
