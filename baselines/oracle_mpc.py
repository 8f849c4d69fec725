"""Hard-MPC and Soft-MPC (Section VI-C): untrained controllers that read the oracle participant states
and predict each participant at constant speed along its current heading (inside the MPC)."""

from __future__ import annotations

import numpy as np

from latent_mpc.config import MPCConfig
from latent_mpc.control import HardMPC, PlanFollower, SoftMPC
from latent_mpc.methods.common import goal_state, mpc_log
from latent_mpc.sim import ORACLE_COLUMNS
from latent_mpc.sim.network import Road

_COLS = [ORACLE_COLUMNS.index(c) for c in ("x", "y", "psi", "speed", "length", "width")]


class OracleMPCController:
    """(obs, info) -> control from Hard- or Soft-MPC; failed solves fall back like ours."""

    def __init__(self, planner_cls, cfg: MPCConfig, road: Road):
        self.planner = planner_cls(cfg, road_half_width_m=road.half_width_m)
        self.follower = PlanFollower(cfg.ego)
        self.road, self.cfg = road, cfg
        self._u_prev = np.zeros(2)
        self._log: dict = {}

    def reset(self) -> None:
        """New episode: no warm start, no previous plan."""
        self.planner.reset()
        self.follower.reset()
        self._u_prev = np.zeros(2)

    def __call__(self, obs: np.ndarray, info: dict) -> np.ndarray:
        obstacles = info["oracle"][:, _COLS]
        sol = self.planner.solve(info["ego_frenet"], self._u_prev, goal_state(info, self.cfg), obstacles)
        u, source = self.follower.control(sol)
        self._u_prev = u
        self._log = mpc_log(self.road, sol, source)
        return u

    def step_log(self) -> dict:
        """The MPC columns of the step just taken."""
        return self._log


def hard_mpc(cfg: MPCConfig, road: Road) -> OracleMPCController:
    """Hard-MPC controller."""
    return OracleMPCController(HardMPC, cfg, road)


def soft_mpc(cfg: MPCConfig, road: Road) -> OracleMPCController:
    """Soft-MPC controller."""
    return OracleMPCController(SoftMPC, cfg, road)
