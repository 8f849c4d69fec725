"""Ours: the action interface z -> (x_ref, Q_ref) -> ReferenceMPC -> u_0 -> f_c -> environment.

A gymnasium wrapper whose action space is the 8-D decision vector of Table II. Each step solves the
MPC from the current frenet state, the previous control and the goal; a failed solve or a non-finite
z never reaches the actuator (the shifted previous plan, then a safe stop, are used and counted).
Solve time, success, fallback, x_ref and the predicted plan (global frame, for rendering) are in
``info['mpc_log']``.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from latent_mpc.config import MPCConfig
from latent_mpc.control import MPCInputError, PlanFollower, ReferenceMPC
from latent_mpc.methods.common import goal_state, mpc_log
from latent_mpc.sim import RingRoadEnv


class LatentMPCEnv(gym.Wrapper):
    """Action: z = (x_ref, y_ref, psi_ref, v_ref, Q_x, Q_y, Q_psi, Q_v) within Table II."""

    def __init__(self, env: RingRoadEnv, mpc_cfg: MPCConfig):
        super().__init__(env)
        self.mpc, self.mpc_cfg = ReferenceMPC(mpc_cfg), mpc_cfg
        self.follower = PlanFollower(mpc_cfg.ego)
        low, high = mpc_cfg.ranges.low_high()
        self.action_space = gym.spaces.Box(np.array(low, dtype=np.float32), np.array(high, dtype=np.float32))
        self._info: dict = {}
        self._u_prev = np.zeros(2)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.mpc.reset()
        self.follower.reset()
        self._u_prev = np.zeros(2)
        self._info = info
        return obs, info

    def step(self, z):
        base = self.env.unwrapped
        info0 = self._info
        x_goal = goal_state(info0, self.mpc_cfg, reference=True)
        nonfinite = not np.all(np.isfinite(np.asarray(z, dtype=float)))
        try:
            sol = None if nonfinite else self.mpc.solve(info0["ego_frenet"], self._u_prev, x_goal, z)
        except MPCInputError:
            sol, nonfinite = None, True
        u, source = self.follower.control(sol)
        obs, reward, terminated, truncated, info = self.env.step(u)
        self._u_prev = u
        info["mpc_log"] = mpc_log(base.road, sol, source, nonfinite)
        self._info = info
        return obs, reward, terminated, truncated, info
