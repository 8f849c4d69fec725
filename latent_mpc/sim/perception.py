"""Obstacles from the ego's own lidar, without the oracle: pure functions over arrays (numpy; the map's geometry).

A scan's returns are placed in the centerline frame through the map (the road's centerline, which every
method knows: it defines the frame) from the ego's own pose, the returns of the road boundaries are dropped, neighbouring returns are grouped into objects, and each object is
the smallest axis-aligned box (x along the road, y across it) that holds its returns and is at least a
car's size: grown away from the ego behind a face it sees (a rear, a front), both ways along a side
or a single return. :func:`track` gives each
object a velocity from the previous scan's objects; :func:`perceive` is the three in a row, one scan's step, as
the platform's ours-plus and the deployed controller run it. The result has Hard/Soft-MPC's obstacle columns
(x, y, psi, v, length, width), so an MPC can keep clear of what the lidar sees, predicted at constant
velocity like the oracle's.
"""

from __future__ import annotations

import numpy as np

from latent_mpc.config import LidarConfig
from latent_mpc.sim.geometry import LaneMap, Polyline, project, unwrap

#: Per object: centre x, y in the centerline frame [m], heading [rad] (0: along the road), speed along the
#: road [m/s], length, width [m]: ``control.mpc.OBSTACLE_COLUMNS``.
COLUMNS = ("x", "y", "psi", "v", "length", "width")


def returns_in_frame(ranges_m: np.ndarray, rel_angles_rad: np.ndarray, range_m: float, ego_global: np.ndarray,
                     ego_x_m: float, line: Polyline, mount_x_m: float = 0.0) -> np.ndarray:
    """(K, 2) points (x, y) in the centerline frame of ``line`` (the map) where the beams that hit
    something ended (a beam at its full range saw nothing). ``ego_global`` is the ego's own pose (X, Y,
    yaw, ...) [m, m, rad], ``ego_x_m`` its x in the frame (which lap)."""
    ranges_m, rel_angles_rad = np.asarray(ranges_m, dtype=float), np.asarray(rel_angles_rad, dtype=float)
    hit = ranges_m < range_m - 1e-6
    if not hit.any():
        return np.zeros((0, 2))
    X, Y, yaw = (float(v) for v in ego_global[:3])
    a = yaw + rel_angles_rad[hit]
    px = X + mount_x_m * np.cos(yaw) + ranges_m[hit] * np.cos(a)
    py = Y + mount_x_m * np.sin(yaw) + ranges_m[hit] * np.sin(a)
    s, y, _ = project(line, np.column_stack([px, py]))
    return np.column_stack([unwrap(s, ego_x_m, line.period_m), y])


def objects(points: np.ndarray, half_width_m: float, ego_xy: np.ndarray, gap_m: float = 1.5,
            road_margin_m: float = 0.3, min_length_m: float = 4.5, min_width_m: float = 1.8,
            bounds: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(M, 6) objects (:data:`COLUMNS`, speed 0) from the points of one scan in beam order: points within
    ``road_margin_m`` of a road boundary (|y| = ``half_width_m``) are the road's; consecutive points closer
    than ``gap_m`` are one object, and neighbouring objects that fit in one car together are one; each box
    is grown to ``min_length_m`` x ``min_width_m``: away from ``ego_xy`` behind a face, both ways along a
    side or a single return. ``bounds``: each point's (right, left) road boundary y where they are not
    ±``half_width_m`` (an open road whose lanes begin or end)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if bounds is None:
        pts = pts[np.abs(pts[:, 1]) < half_width_m - road_margin_m]
    else:
        right, left = (np.asarray(b, dtype=float).reshape(-1) for b in bounds)
        pts = pts[(pts[:, 1] > right + road_margin_m) & (pts[:, 1] < left - road_margin_m)]
    if not len(pts):
        return np.zeros((0, len(COLUMNS)))
    breaks = np.flatnonzero(np.linalg.norm(np.diff(pts, axis=0), axis=1) > gap_m) + 1
    groups: list[np.ndarray] = []
    for group in np.split(pts, breaks):  # neighbours that still fit in one car are one car (its rear and side)
        if groups:
            both = np.vstack([groups[-1], group])
            if np.all(both.max(axis=0) - both.min(axis=0) <= (min_length_m + 0.5, min_width_m + 0.5)):
                groups[-1] = both
                continue
        groups.append(group)
    out = []
    for group in groups:
        lo, hi = group.min(axis=0), group.max(axis=0)
        extent = hi - lo
        for axis, size in ((0, min_length_m), (1, min_width_m)):
            short = size - extent[axis]
            if short <= 0:
                continue
            if extent[1 - axis] > extent[axis]:  # a face seen across this axis: the rest lies behind it
                if 0.5 * (lo[axis] + hi[axis]) >= ego_xy[axis]:
                    hi[axis] += short
                else:
                    lo[axis] -= short
            else:  # a side or a single return: the object may extend either way
                lo[axis], hi[axis] = lo[axis] - short / 2, hi[axis] + short / 2
        c, e = 0.5 * (lo + hi), hi - lo
        out.append([c[0], c[1], 0.0, 0.0, e[0], e[1]])
    return np.array(out)


def track(current: np.ndarray, previous: np.ndarray, dt_s: float, gate_m: float = 3.0,
          v_max_mps: float = 20.0, gain: float = 0.3) -> np.ndarray:
    """``current`` objects with their speed along the road from the nearest ``previous`` object within
    ``gate_m`` (each previous object matched once, nearest pairs first; unmatched: speed 0): the measured
    (x - x_prev) / dt clipped to [0, ``v_max_mps``], filtered as v_prev + ``gain`` (measured - v_prev) once the
    previous object had a speed (a box's centre moves as the visible part of a car changes)."""
    cur = np.array(current, dtype=float).reshape(-1, len(COLUMNS))
    prev = np.asarray(previous, dtype=float).reshape(-1, len(COLUMNS))
    if not len(cur) or not len(prev):
        return cur
    d = np.linalg.norm(cur[:, None, :2] - prev[None, :, :2], axis=2)
    used_c, used_p = set(), set()
    for flat in np.argsort(d, axis=None):
        i, j = np.unravel_index(flat, d.shape)
        if d[i, j] > gate_m:
            break
        if i in used_c or j in used_p:
            continue
        used_c.add(i)
        used_p.add(j)
        measured = np.clip((cur[i, 0] - prev[j, 0]) / dt_s, 0.0, v_max_mps)
        cur[i, 3] = measured if prev[j, 3] == 0 else prev[j, 3] + gain * (measured - prev[j, 3])
    return cur


def perceive(ranges_m: np.ndarray, rel_angles_rad: np.ndarray, lidar: LidarConfig, ego_global: np.ndarray,
             ego_xy_m: np.ndarray, road: LaneMap, previous: np.ndarray, dt_s: float) -> np.ndarray:
    """(M, 6) objects (:data:`COLUMNS`) one scan shows, tracked from ``previous`` (the last scan's, ``dt_s``
    earlier): the returns of beams ``ranges_m`` at ``rel_angles_rad`` placed on the map ``road`` from the ego's
    pose ``ego_global`` (X, Y, yaw) [m, m, rad] and its position (x, y) in the map's frame ``ego_xy_m`` [m]."""
    ego_xy = np.asarray(ego_xy_m, dtype=float)[:2]
    points = returns_in_frame(ranges_m, rel_angles_rad, lidar.range_m, ego_global, float(ego_xy[0]), road.line,
                              lidar.mount_x_m)
    bounds = None if road.line.loop else road.bounds_at(points[:, 0])  # a ring's are +-half_width
    return track(objects(points, road.half_width_m, ego_xy, bounds=bounds), previous, dt_s)
