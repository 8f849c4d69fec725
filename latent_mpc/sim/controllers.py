"""Built-in controllers that drive the environment without any MPC or learning.

A controller is a callable ``(obs, info) -> action`` with an optional ``reset()``; both here read
only the ego's own state, its lidar and the road geometry (no oracle).
"""

from __future__ import annotations

import numpy as np

from latent_mpc.config import EgoConfig, LidarConfig
from latent_mpc.sim.geometry import to_global
from latent_mpc.sim.lidar import beam_angles
from latent_mpc.sim.network import Road


class KeepLane:
    """Pure pursuit on the centre of the lane the ego starts in, at a target speed.

    Brakes proportionally when the lidar beams within +-``cone_deg`` of the heading see something
    closer than the time-gap distance, so it follows traffic instead of driving into it.
    """

    def __init__(self, road: Road, ego: EgoConfig, lidar: LidarConfig, target_speed_mps: float = 8.0,
                 lookahead_s: float = 1.0, time_gap_s: float = 1.5, cone_deg: float = 8.0):
        self.road, self.ego = road, ego
        self.target_speed_mps, self.lookahead_s, self.time_gap_s = target_speed_mps, lookahead_s, time_gap_s
        self.front = np.abs(np.rad2deg(beam_angles(lidar))) <= cone_deg
        self.lane_y: float | None = None

    def reset(self) -> None:
        """Forget the lane: the next call locks onto the nearest lane centre."""
        self.lane_y = None

    def __call__(self, obs: np.ndarray, info: dict) -> np.ndarray:
        X, Y, yaw, v = info["ego_global"]
        x, y = info["ego_frenet"][:2]
        if self.lane_y is None:
            lane = int(np.clip(np.floor((y + self.road.half_width_m) / self.road.lane_width_m), 0, self.road.lanes - 1))
            self.lane_y = self.road.lane_center_y(lane)
        ld = max(4.0, self.lookahead_s * v)
        tx, ty, _ = to_global(self.road.centerline, np.array([x + ld]), np.array([self.lane_y]), np.zeros(1))
        alpha = np.arctan2(ty[0] - Y, tx[0] - X) - yaw
        delta = np.arcsin(np.clip(self.ego.wheelbase_m * np.sin(alpha) / ld, -1.0, 1.0))
        gap = float(obs[4:4 + len(self.front)][self.front].min()) if self.front.any() else np.inf
        want = min(self.target_speed_mps, max(0.0, (gap - 6.0) / self.time_gap_s))
        a = 1.5 * (want - v)
        return np.array([np.clip(a, self.ego.a_min_mps2, self.ego.a_max_mps2),
                         np.clip(delta, -self.ego.delta_max_rad, self.ego.delta_max_rad)], dtype=np.float32)


class RandomController:
    """Uniform random actions from the action space, seeded."""

    def __init__(self, action_space, seed: int = 0):
        self.space = action_space
        self.space.seed(seed)

    def reset(self) -> None:
        """Nothing to forget."""

    def __call__(self, obs: np.ndarray, info: dict) -> np.ndarray:
        return self.space.sample()
