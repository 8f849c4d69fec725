"""Vanilla-RL (Section VI-C): the same SAC agent, acting on the control (a, delta) directly, no MPC.

The only difference from the raw environment: a non-finite control from the policy is replaced by a
the vehicle's safe stop (``EgoConfig.safe_stop``, flagged) instead of raising, so an evaluation never stops.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class ControlGuard(gym.Wrapper):
    """Action = (a [m/s^2], delta [rad]); NaN/inf becomes a safe stop, flagged in info['mpc_log']."""

    def step(self, action):
        act = np.asarray(action, dtype=float).reshape(-1)
        bad = not np.all(np.isfinite(act))
        if bad:
            act = np.array(self.env.unwrapped.cfg.ego.safe_stop)
        obs, reward, terminated, truncated, info = self.env.step(act)
        info["mpc_log"] = {"nonfinite_action": bad, "fallback": bad, "control_source": "stop" if bad else "policy"}
        return obs, reward, terminated, truncated, info
