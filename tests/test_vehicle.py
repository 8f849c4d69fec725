"""Bicycle model and command converter against analytic cases (no SUMO)."""

import math

import numpy as np
import pytest

from latent_mpc.config import EgoConfig
from latent_mpc.sim.vehicle import actuate, bicycle_step, command_converter, effective_control

EGO = EgoConfig()


def run(state, u, steps, dt=0.1, ego=EGO):
    s = np.array(state, dtype=float)
    for _ in range(steps):
        s = bicycle_step(s, np.array(u, dtype=float), ego, dt)
    return s


def test_straight_constant_speed_travels_v_times_t():
    s = run([0, 0, 0.3, 8.0], [0, 0], 20)
    assert s[0] == pytest.approx(8.0 * 2.0 * math.cos(0.3))
    assert s[1] == pytest.approx(8.0 * 2.0 * math.sin(0.3))
    assert s[2] == pytest.approx(0.3) and s[3] == pytest.approx(8.0)


def test_constant_acceleration_and_speed_limits():
    s = run([0, 0, 0, 0], [2.0, 0], 10)  # 1 s at 2 m/s^2, Euler: x = sum v_k dt
    assert s[3] == pytest.approx(2.0)
    assert s[0] == pytest.approx(sum(0.2 * k for k in range(10)) * 0.1)
    assert run([0, 0, 0, 9.5], [4.0, 0], 5)[3] == pytest.approx(EGO.v_max_mps)
    assert run([0, 0, 0, 0.5], [-8.0, 0], 5)[3] == pytest.approx(EGO.v_min_mps)


def test_yaw_rate_is_2v_over_l_sin_delta():
    delta, v = 0.2, 5.0
    s = run([0, 0, 0, v], [0, delta], 1)
    assert s[2] == pytest.approx(2 * v / EGO.wheelbase_m * math.sin(delta) * 0.1)
    # the velocity direction is yaw + delta (the model's slip at the centre)
    assert math.atan2(s[1], s[0]) == pytest.approx(delta)


def test_constant_steer_closes_a_circle_of_the_model_radius():
    delta, v, dt = 0.3, 5.0, 0.001
    radius = EGO.wheelbase_m / (2 * math.sin(delta))
    steps = round(2 * math.pi * radius / v / dt)
    s = run([0, 0, 0, v], [0, delta], steps, dt)
    assert math.hypot(s[0], s[1]) < 0.05 * radius


def test_command_converter_matches_paper():
    assert command_converter(np.array([1.5, 0.1]), EGO) == pytest.approx((0.5, 0.0, 0.1))
    assert command_converter(np.array([4.5, 0.0]), EGO) == pytest.approx((1.0, 0.0, 0.0))  # throttle saturates
    assert command_converter(np.array([-4.0, -2.0]), EGO) == pytest.approx((0.0, 0.5, -1.0))
    assert command_converter(np.array([-9.0, 0.0]), EGO) == pytest.approx((0.0, 1.0, 0.0))  # brake saturates


def test_actuator_inverts_converter_inside_its_range_and_depends_on_the_vehicle():
    for a, d in [(1.0, 0.2), (-3.0, -0.5), (0.0, 0.0)]:
        assert actuate(*command_converter(np.array([a, d]), EGO), EGO) == pytest.approx([a, d])
    truck = EgoConfig(length_m=5.2, wheelbase_m=3.1, throttle_gain_mps2=2.0)
    assert effective_control(np.array([3.0, 0.0]), truck)[0] == pytest.approx(2.0)
