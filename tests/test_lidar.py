"""Lidar against hand-computed scenes (no SUMO)."""

import numpy as np
import pytest

from latent_mpc.config import LidarConfig
from latent_mpc.sim.lidar import Lidar, beam_angles, cast


def test_beam_layout():
    a = beam_angles(LidarConfig())
    assert len(a) == 73
    assert a[0] == pytest.approx(-np.pi / 2) and a[-1] == pytest.approx(np.pi / 2) and a[36] == pytest.approx(0)
    full = beam_angles(LidarConfig(beams=4, fov_deg=360))
    assert np.allclose(full, [-np.pi, -np.pi / 2, 0, np.pi / 2])


def test_box_ahead_and_nothing_elsewhere():
    lidar = Lidar(LidarConfig(), np.zeros((0, 4)))
    box = np.array([[20.0, 0.0, 0.0, 4.0, 2.0]])  # rear face at x = 18
    d = lidar.scan(0.0, 0.0, 0.0, box)
    assert d[36] == pytest.approx(18.0)
    # beam at angle a hits the rear face x=18 while |y| = 18 tan a <= 1
    a = beam_angles(LidarConfig())
    expect = np.where(np.abs(18 * np.tan(a)) <= 1.0, 18 / np.cos(a), 50.0)
    side = (np.abs(a) > np.arctan2(1, 18)) & (np.abs(a) < np.arctan2(1, 22))  # would see the side face
    assert np.allclose(d[~side], expect[~side])
    assert d[0] == 50.0 and d[-1] == 50.0


def test_rotated_ego_and_walls():
    walls = np.array([[-100, 5, 100, 5], [-100, -3, 100, -3]], dtype=float)  # y=5 left, y=-3 right
    lidar = Lidar(LidarConfig(), walls)
    d = lidar.scan(0.0, 0.0, np.pi / 2, np.zeros((0, 5)))  # facing +y: straight beam hits y=5
    assert d[36] == pytest.approx(5.0)
    assert d[0] == 50.0  # beam to the right (+x) is parallel to walls
    d2 = lidar.scan(0.0, 0.0, 0.0, np.zeros((0, 5)))
    assert d2[-1] == pytest.approx(5.0) and d2[0] == pytest.approx(3.0)


def test_mount_offset_and_range():
    lidar = Lidar(LidarConfig(mount_x_m=2.0, range_m=10.0), np.zeros((0, 4)))
    d = lidar.scan(0.0, 0.0, 0.0, np.array([[10.0, 0, 0, 2.0, 2.0]]))
    assert d[36] == pytest.approx(7.0)
    assert lidar.scan(0.0, 0.0, 0.0, np.array([[30.0, 0, 0, 2.0, 2.0]]))[36] == 10.0


def test_cast_ignores_segments_behind():
    seg = np.array([[-5, -1, -5, 1]], dtype=float)
    assert cast(np.zeros(2), np.array([0.0]), 50.0, seg)[0] == 50.0
    assert cast(np.zeros(2), np.array([np.pi]), 50.0, seg)[0] == pytest.approx(5.0)
