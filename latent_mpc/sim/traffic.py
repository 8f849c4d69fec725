"""Where participants start: random distances ahead of the ego and random lanes (pure numpy)."""

from __future__ import annotations

from typing import Callable

import numpy as np

from latent_mpc.config import TrafficConfig, VehicleType


class TrafficError(RuntimeError):
    """The requested traffic cannot be placed on the road."""


def sample_spawns(rng: np.random.Generator, types: tuple[VehicleType, ...], cfg: TrafficConfig, lanes: int,
                  ego_lane: int, ego_length_m: float, tries: int = 200,
                  exists: Callable[[float, int], bool] | None = None) -> list[tuple[float, int]]:
    """(distance ahead of the ego's centre [m], lane) per participant, bumpers >= min_gap apart.

    Vehicles in the ego's lane also keep clear of the ego itself; ``exists(ahead, lane)`` (an open road
    whose lanes end) rejects places where the lane is gone. Raises :class:`TrafficError` if no placement
    is found (the config's density check makes that rare).
    """
    placed: list[tuple[float, float, int]] = []  # (rear, front, lane)
    out = []
    for t in types:
        for _ in range(tries):
            ahead = float(rng.uniform(cfg.spawn_min_ahead_m, cfg.spawn_max_ahead_m))
            lane = int(rng.integers(lanes))
            rear, front = ahead - t.length_m / 2, ahead + t.length_m / 2
            if lane == ego_lane and rear < ego_length_m / 2 + cfg.min_gap_m:
                continue
            if exists is not None and not exists(ahead + t.length_m / 2, lane):
                continue
            if all(l != lane or rear > f + cfg.min_gap_m or front < r - cfg.min_gap_m for r, f, l in placed):
                placed.append((rear, front, lane))
                out.append((ahead, lane))
                break
        else:
            raise TrafficError(f"could not place {len(types)} participants with {cfg.min_gap_m} m gaps between "
                               f"{cfg.spawn_min_ahead_m} and {cfg.spawn_max_ahead_m} m ahead on {lanes} lanes")
    return out


def ramp_positions(rng: np.random.Generator, types: tuple[VehicleType, ...], ramp_length_m: float,
                   min_gap_m: float) -> list[float]:
    """Where the on-ramp's cars start along the ramp [m]: one per equal slot of its 15-75 % stretch, drawn
    uniformly inside its slot kept a car length and the bumper gap clear of the next, so SUMO can insert
    every one (two independent draws could overlap). One draw per car, as many as before."""
    n = len(types)
    if n == 0:
        return []
    edges = ramp_length_m * (0.15 + 0.6 * np.arange(n + 1) / n)
    clear = np.array([t.length_m for t in types]) + min_gap_m
    if np.any(np.diff(edges) <= clear):
        raise TrafficError(f"{n} cars do not fit on a {ramp_length_m:.0f} m ramp with gaps of {min_gap_m} m")
    return [float(p) for p in rng.uniform(edges[:-1], edges[1:] - clear)]
