"""Simulation layer: SUMO roads, ego bicycle model, centerline frame, lidar, perception, gymnasium env.

Imports numpy, libsumo/sumolib and gymnasium only; never torch or casadi. Importing the package registers
the gymnasium environments (``gymnasium.make(ENV_ID)``, ``gymnasium.make(ROAD_ENV_ID, scenario=...)``) and
loads SUMO only when one of the simulator's names below is first used, so that the pure array modules
(``sim.geometry``, ``sim.perception``, ``sim.lidar``) import without SUMO or gymnasium: the deployed controller
reads them (``latent_mpc.deploy``).
"""

ENV_ID = "latent_mpc/RingRoad-v0"
ROAD_ENV_ID = "latent_mpc/Road-v0"

try:
    import gymnasium
except ImportError:  # the deployed controller's process, which reads the array modules only
    gymnasium = None
else:
    for _id, _entry in ((ENV_ID, "latent_mpc.sim.env:RingRoadEnv"), (ROAD_ENV_ID, "latent_mpc.sim.env:road_env")):
        if _id not in gymnasium.registry:
            gymnasium.register(id=_id, entry_point=_entry)

__all__ = ["ENV_ID", "ROAD_ENV_ID", "ORACLE_COLUMNS", "REASONS", "REWARD_TERMS", "RingRoadEnv", "NetError",
           "SumoError", "TrafficError"]


def __getattr__(name: str):
    """The simulator's names, imported on first use."""
    if name in ("ORACLE_COLUMNS", "REASONS", "REWARD_TERMS", "RingRoadEnv"):
        from latent_mpc.sim import env as module
    elif name == "NetError":
        from latent_mpc.sim import network as module
    elif name == "SumoError":
        from latent_mpc.sim import sumo as module
    elif name == "TrafficError":
        from latent_mpc.sim import traffic as module
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(module, name)
