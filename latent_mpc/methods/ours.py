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
from latent_mpc.control import ReferenceMPC, ReferenceTracker
from latent_mpc.methods.common import mpc_log
from latent_mpc.sim import RingRoadEnv


class LatentMPCEnv(gym.Wrapper):
    """Action: z = (x_ref, y_ref, psi_ref, v_ref, Q_x, Q_y, Q_psi, Q_v) within Table II."""

    def __init__(self, env: RingRoadEnv, mpc_cfg: MPCConfig, log_plan: bool = True):
        """``log_plan``: put the plan, in the global frame, into each step's log (for logs and rendering;
        training collection does without)."""
        super().__init__(env)
        self.log_plan = log_plan
        self.tracker = ReferenceTracker(ReferenceMPC(mpc_cfg), mpc_cfg.ego)
        low, high = mpc_cfg.ranges.low_high()
        self.action_space = gym.spaces.Box(np.array(low, dtype=np.float32), np.array(high, dtype=np.float32))
        self._info: dict = {}

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.tracker.reset()
        self._info = info
        return obs, info

    def step(self, z):
        u, source, sol, nonfinite = self.tracker.control(z, self._info["ego_frenet"], self._info["x_goal_m"])
        obs, reward, terminated, truncated, info = self.env.step(u)
        info["mpc_log"] = mpc_log(self.env.unwrapped.road, sol, source, nonfinite, self.log_plan)
        self._info = info
        return obs, reward, terminated, truncated, info
