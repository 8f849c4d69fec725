"""Ours: the action interface z -> (x_ref, Q_ref) -> ReferenceMPC -> u_0 -> f_c -> environment.

A gymnasium wrapper whose action space is the 8-D decision vector of Table II. Each step solves the
MPC from the current frenet state, the previous control and the goal; a failed solve or a non-finite
z never reaches the actuator (the shifted previous plan, then a safe stop, are used and counted).
``guarded`` (the method ``ours-plus``): the MPC is a GuardedMPC that also keeps clear of the obstacles
the ego's own lidar sees (``sim.perception``: the scan in the observation, the ego's own pose and the
map; never ``info['oracle']``), tracked from scan to scan and predicted at constant velocity.
Solve time, success, fallback, x_ref and the predicted plan (global frame, for rendering) are in
``info['mpc_log']``; for ours-plus also how many objects it perceived and (with ``log_plan``) their boxes
in the global frame (``seen_X``, ``seen_Y``, ``seen_yaw``, ``seen_length``, ``seen_width``, ``seen_v``).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from latent_mpc.config import MPCConfig
from latent_mpc.control import GuardedMPC, ReferenceMPC, ReferenceTracker
from latent_mpc.methods.common import mpc_log, perceived_log
from latent_mpc.sim import RingRoadEnv
from latent_mpc.sim.lidar import beam_angles
from latent_mpc.sim.perception import COLUMNS, perceive


class LatentMPCEnv(gym.Wrapper):
    """Action: z = (x_ref, y_ref, psi_ref, v_ref, Q_x, Q_y, Q_psi, Q_v) within Table II."""

    def __init__(self, env: RingRoadEnv, mpc_cfg: MPCConfig, log_plan: bool = True, guarded: bool = False):
        """``log_plan``: put the plan, in the global frame, into each step's log (for logs and rendering;
        training collection does without). ``guarded``: ours-plus (see the module docstring)."""
        super().__init__(env)
        self.log_plan, self.guarded = log_plan, guarded
        self.tracker = ReferenceTracker((GuardedMPC if guarded else ReferenceMPC)(mpc_cfg), mpc_cfg.ego)
        self._beams = beam_angles(env.unwrapped.cfg.lidar)
        self._seen = np.zeros((0, len(COLUMNS)))  # the objects of the last scan (ours-plus)
        self._obs: np.ndarray | None = None
        low, high = mpc_cfg.ranges.low_high()
        self.action_space = gym.spaces.Box(np.array(low, dtype=np.float32), np.array(high, dtype=np.float32))
        self._info: dict = {}

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.tracker.reset()
        self._info, self._obs, self._seen = info, obs, np.zeros((0, len(COLUMNS)))
        return obs, info

    def step(self, z):
        seen = self._perceive() if self.guarded else None
        u, source, sol, nonfinite = self.tracker.control(z, self._info["ego_frenet"], self._info["x_goal_m"], seen)
        obs, reward, terminated, truncated, info = self.env.step(u)
        info["mpc_log"] = mpc_log(self.env.unwrapped.road, sol, source, nonfinite, self.log_plan)
        if seen is not None:
            info["mpc_log"].update(perceived=len(seen), **(perceived_log(self.env.unwrapped.road, seen)
                                                           if self.log_plan else {}))
        self._info, self._obs = info, obs
        return obs, reward, terminated, truncated, info

    def _perceive(self) -> np.ndarray:
        """The objects the last observation's lidar scan shows, tracked from the scan before (ours-plus)."""
        env, lidar = self.env.unwrapped, self.env.unwrapped.cfg.lidar
        self._seen = perceive(self._obs[4:4 + lidar.beams], self._beams, lidar, self._info["ego_global"],
                              self._info["ego_frenet"][:2], env.road.lane_map, self._seen, env.cfg.step_s)
        return self._seen
