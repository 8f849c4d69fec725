"""Geometric 2-D lidar: ray casting against oriented rectangles and road boundaries (pure numpy).

Vectorised over beams x segments; segments out of range are culled first, which keeps a 73-beam
scan of a 9-vehicle ring road near 0.1 ms.
"""

from __future__ import annotations

import numpy as np

from latent_mpc.config import LidarConfig
from latent_mpc.sim.geometry import box_corners


def beam_angles(cfg: LidarConfig) -> np.ndarray:
    """Beam directions relative to the heading, evenly over -fov/2 .. +fov/2 [rad]."""
    half = np.deg2rad(cfg.fov_deg) / 2.0
    if cfg.beams == 1:
        return np.zeros(1)
    full_circle = np.isclose(cfg.fov_deg, 360.0)
    return np.linspace(-half, half, cfg.beams, endpoint=not full_circle)


def box_segments(corners: np.ndarray) -> np.ndarray:
    """(4K, 4) edges (x0, y0, x1, y1) of K rectangles given their (K, 4, 2) corners [m]."""
    return np.concatenate([corners, np.roll(corners, -1, axis=1)], axis=2).reshape(-1, 4)


def cast(origin: np.ndarray, directions_rad: np.ndarray, range_m: float, segments: np.ndarray) -> np.ndarray:
    """Distance along each ray (absolute directions) to the first segment hit, or range_m [m]."""
    out = np.full(len(directions_rad), float(range_m))
    if len(segments) == 0:
        return out
    d = np.stack([np.cos(directions_rad), np.sin(directions_rad)], axis=1)  # (n, 2)
    p0 = segments[:, :2] - origin  # (S, 2)
    e = segments[:, 2:] - segments[:, :2]  # (S, 2)
    denom = d[:, None, 0] * e[None, :, 1] - d[:, None, 1] * e[None, :, 0]  # cross(d, e): (n, S)
    cross_pe = p0[:, 0] * e[:, 1] - p0[:, 1] * e[:, 0]  # (S,)
    cross_pd = p0[None, :, 0] * d[:, None, 1] - p0[None, :, 1] * d[:, None, 0]  # (n, S)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = cross_pe[None, :] / denom
        u = cross_pd / denom
    hit = (np.abs(denom) > 1e-12) & (t >= 0.0) & (u >= 0.0) & (u <= 1.0)
    t = np.where(hit, t, np.inf)
    return np.minimum(out, t.min(axis=1))


def range_rate(current_m: np.ndarray, previous_m: np.ndarray | None, dt_s: float, limit_mps: float) -> np.ndarray:
    """Per-beam range rate (current - previous) / dt, clipped to +-limit; zeros without a previous scan [m/s]."""
    if previous_m is None:
        return np.zeros_like(current_m)
    return np.clip((current_m - previous_m) / dt_s, -limit_mps, limit_mps)


class Lidar:
    """A lidar mounted on the ego, seeing the static road boundaries and the participants' boxes."""

    def __init__(self, cfg: LidarConfig, static_segments: np.ndarray):
        self.cfg = cfg
        self.rel_angles_rad = beam_angles(cfg)
        self.static_segments = np.asarray(static_segments, dtype=float).reshape(-1, 4)
        seg = self.static_segments
        self._mid = 0.5 * (seg[:, :2] + seg[:, 2:])
        self._reach = cfg.range_m + 0.5 * np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
        self._front_only = cfg.fov_deg <= 180.0

    def origin(self, ego_X: float, ego_Y: float, ego_yaw: float) -> np.ndarray:
        """Beam origin in the global frame [m]."""
        return np.array([ego_X + self.cfg.mount_x_m * np.cos(ego_yaw), ego_Y + self.cfg.mount_x_m * np.sin(ego_yaw)])

    def scan(self, ego_X: float, ego_Y: float, ego_yaw: float, boxes: np.ndarray,
             corners: np.ndarray | None = None) -> np.ndarray:
        """(beams,) distances [m] for the ego pose and participant boxes (K, 5) (and their corners)."""
        o = self.origin(ego_X, ego_Y, ego_yaw)
        r = self.cfg.range_m
        seg = self.static_segments
        rel = self._mid - o
        keep = np.hypot(rel[:, 0], rel[:, 1]) <= self._reach
        if self._front_only:  # a field of view <= 180 deg cannot see what lies wholly behind
            fx, fy = np.cos(ego_yaw), np.sin(ego_yaw)
            keep &= ((seg[:, 0] - o[0]) * fx + (seg[:, 1] - o[1]) * fy >= 0) | \
                    ((seg[:, 2] - o[0]) * fx + (seg[:, 3] - o[1]) * fy >= 0)
        segs = [seg[keep]]
        if len(boxes):
            boxes = np.atleast_2d(boxes)
            corners = box_corners(boxes) if corners is None else corners
            near = np.hypot(boxes[:, 0] - o[0], boxes[:, 1] - o[1]) <= r + 0.5 * np.hypot(boxes[:, 3], boxes[:, 4])
            if near.any():
                segs.append(box_segments(corners[near]))
        return cast(o, ego_yaw + self.rel_angles_rad, r, np.concatenate(segs))
