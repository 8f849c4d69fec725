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
        self._plan_x: np.ndarray | None = None  # x [m] of the last converged plan's states
        self._log: dict = {}

    def reset(self) -> None:
        """New episode: no warm start, no previous plan."""
        self.planner.reset()
        self.follower.reset()
        self._u_prev, self._plan_x = np.zeros(2), None

    def __call__(self, obs: np.ndarray, info: dict) -> np.ndarray:
        obstacles = info["oracle"][:, _COLS]
        bounds = None if self.road.closed else self.road_bounds(info["ego_frenet"])
        sol = self.planner.solve(info["ego_frenet"], self._u_prev, goal_state(info, self.cfg), obstacles, bounds)
        self._plan_x = sol.x[:, 0].copy() if sol.success else None
        u, source = self.follower.control(sol)
        self._u_prev = u
        self._log = mpc_log(self.road, sol, source)
        return u

    def road_bounds(self, ego: np.ndarray) -> np.ndarray:
        """(N, 2) the road's (right, left) boundary at each stage of an open road: at stage k the narrowest
        road between the ego and where the previous plan, shifted by a step, puts it then (without one: at
        its current speed), so a lane that ends ahead is left in time and one that begins is entered once
        the ego is at it [m]."""
        cfg, x0, plan = self.cfg, float(ego[0]), self._plan_x
        if plan is None:
            x = x0 + np.arange(1, cfg.horizon + 1) * cfg.dt_s * float(ego[3])
        else:
            x = np.r_[plan[2:], 2 * plan[-1] - plan[-2]]
        right, left = self.road.bounds_at(np.r_[x0, np.maximum(x, x0)])
        return np.column_stack([np.maximum.accumulate(right), np.minimum.accumulate(left)])[1:]

    def step_log(self) -> dict:
        """The MPC columns of the step just taken."""
        return self._log


def hard_mpc(cfg: MPCConfig, road: Road) -> OracleMPCController:
    """Hard-MPC controller."""
    return OracleMPCController(HardMPC, cfg, road)


def soft_mpc(cfg: MPCConfig, road: Road) -> OracleMPCController:
    """Soft-MPC controller."""
    return OracleMPCController(SoftMPC, cfg, road)
