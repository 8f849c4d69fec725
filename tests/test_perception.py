"""Obstacles from the ego's lidar alone (sim.perception), checked against the oracle on a real SUMO episode."""

import numpy as np
import pytest

from latent_mpc.config import make_config
from latent_mpc.sim.controllers import KeepLane
from latent_mpc.sim.lidar import beam_angles
from latent_mpc.sim.perception import objects, returns_in_frame, track


def test_boxes_grow_away_from_the_ego_and_the_road_boundaries_are_not_objects():
    half = 5.25
    rear = np.array([[10.0, -0.4], [10.0, 0.0], [10.0, 0.4]])  # a car's rear face 10 m ahead
    boundary = np.array([[12.0, 5.1], [13.0, 5.15]])  # returns of the left road boundary
    ob = objects(np.vstack([rear, boundary]), half, np.array([0.0, 0.0]))
    assert ob.shape == (1, 6)
    x, y, _, v, length, width = ob[0]
    assert (x - length / 2, x + length / 2) == pytest.approx((10.0, 14.5)) and width == pytest.approx(1.8)
    behind = objects(np.array([[-8.0, 0.0], [-8.0, 0.3]]), half, np.array([0.0, 0.0]))
    assert behind[0, 0] + behind[0, 4] / 2 == pytest.approx(-8.0)  # grown backwards, away from the ego
    assert objects(boundary, half, np.zeros(2)).shape == (0, 6) and objects(np.zeros((0, 2)), half, np.zeros(2)).shape == (0, 6)
    dropped = np.array([[30.0, -1.6], [31.0, -1.62]])  # the wall where a lane has ended (right boundary -1.75 m)
    assert objects(dropped, half, np.zeros(2)).shape == (1, 6)  # seen as an object against the ring's bounds
    local = (np.full(2, -1.75), np.full(2, 5.25))
    assert objects(dropped, half, np.zeros(2), bounds=local).shape == (0, 6)  # the road's, against its own


def test_track_gives_speeds_from_the_nearest_previous_object_within_the_gate():
    prev = np.array([[10.0, 0.0, 0, 0, 4.5, 1.8], [30.0, 3.5, 0, 0, 4.5, 1.8]])
    cur = np.array([[10.8, 0.0, 0, 0, 4.5, 1.8], [60.0, 3.5, 0, 0, 4.5, 1.8]])  # one moved 0.8 m, one is new
    out = track(cur, prev, 0.1)
    assert out[:, 3] == pytest.approx([8.0, 0.0]) and np.array_equal(cur[:, 3], [0.0, 0.0])  # a copy
    moving = prev.copy()
    moving[0, 3] = 6.0  # tracked before at 6 m/s: the new measurement (8) moves it by the gain
    assert track(cur, moving, 0.1, gain=0.25)[0, 3] == pytest.approx(6.5)
    assert track(cur, np.zeros((0, 6)), 0.1)[:, 3].tolist() == [0.0, 0.0]


def test_perceived_objects_are_the_participants_the_lidar_sees(make_env):
    """On a seeded episode (simplified traffic): every object lies on a participant (centre within 2.5 m
    along and 1.5 m across), the nearest participant 3-25 m ahead is always found, and tracked speeds are
    within 0.5 m/s of the participant's at the median, 1 m/s at the 75th percentile (measured at 0.3: 0.36
    / 0.72 m/s; 1.4 m/s at the 90th, where a car's visible part changes as it enters or leaves the view)."""
    cfg = make_config({"env.traffic.mode": "simplified"}).env
    env = make_env(cfg)
    ctrl, angles = KeepLane(env.road, cfg.ego, cfg.lidar), beam_angles(cfg.lidar)
    obs, info = env.reset(seed=5)
    prev, found, speeds = np.zeros((0, 6)), 0, []
    for step in range(150):
        obs, _, term, trunc, info = env.step(ctrl(obs, info))
        ego = info["ego_frenet"]
        pts = returns_in_frame(obs[4:4 + cfg.lidar.beams], angles, cfg.lidar.range_m, info["ego_global"], ego[0],
                               env.road.centerline)
        cur = track(objects(pts, env.road.half_width_m, ego[:2]), prev, cfg.step_s)
        truth = np.asarray(info["oracle"])[:, [0, 1, 6]]  # x, y, speed
        for x, y, _, v, _, _ in cur:
            d = np.abs(truth[:, :2] - [x, y])
            near = (d[:, 0] < 2.5) & (d[:, 1] < 1.5)
            assert near.any(), (step, x, y)
            if step > 2 and v > 0:
                speeds.append(abs(v - truth[near, 2][0]))
        ahead = truth[(truth[:, 0] - ego[0] > 3) & (truth[:, 0] - ego[0] < 25)]
        if len(ahead):  # the nearest one ahead: nothing can hide it
            lead = ahead[np.argmin(np.hypot(ahead[:, 0] - ego[0], ahead[:, 1] - ego[1]))]
            assert np.any((np.abs(cur[:, 0] - lead[0]) < 2.5) & (np.abs(cur[:, 1] - lead[1]) < 1.5)), step
            found += 1
        prev = cur
        if term or trunc:
            break
    assert found > 20 and len(speeds) > 50 and np.median(speeds) < 0.5 and np.percentile(speeds, 75) < 1.0
