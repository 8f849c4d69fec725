"""The ego vehicle: kinematic bicycle of the paper's eq. (1) and the command converter f_c.

Pure numpy, no SUMO: the MPC layer uses the same equations (see ``latent_mpc.control.model``) and a
test checks both give the same numbers for the same :class:`EgoConfig`.
"""

from __future__ import annotations

import numpy as np

from latent_mpc.config import EgoConfig


def bicycle_derivative(state: np.ndarray, control: np.ndarray, wheelbase_m: float) -> np.ndarray:
    """f(X, u) of eq. (1): state (X [m], Y [m], yaw [rad], V [m/s]), control (a [m/s^2], delta [rad])."""
    _, _, yaw, v = state
    a, delta = control
    return np.array([v * np.cos(yaw + delta), v * np.sin(yaw + delta), 2.0 * v / wheelbase_m * np.sin(delta), a])


def bicycle_step(state: np.ndarray, control: np.ndarray, ego: EgoConfig, dt_s: float) -> np.ndarray:
    """One explicit-Euler step x + f(x, u) dt (the MPC's discretisation), speed kept in [v_min, v_max]."""
    nxt = np.asarray(state, dtype=float) + bicycle_derivative(state, control, ego.wheelbase_m) * dt_s
    nxt[3] = min(max(nxt[3], ego.v_min_mps), ego.v_max_mps)
    return nxt


def command_converter(control: np.ndarray, ego: EgoConfig) -> tuple[float, float, float]:
    """f_c: (a, delta) -> (throttle in [0,1], brake in [0,1], steer in [-1,1]) as in Section IV-B.

    The paper prints the brake as max(-a/8, -1); the intended saturation is min(-a/8, 1).
    """
    a, delta = float(control[0]), float(control[1])
    if a >= 0.0:
        throttle, brake = min(a / ego.throttle_gain_mps2, 1.0), 0.0
    else:
        throttle, brake = 0.0, min(-a / ego.brake_gain_mps2, 1.0)
    steer = min(max(delta / ego.steer_gain_rad, -1.0), 1.0)
    return throttle, brake, steer


def actuate(throttle: float, brake: float, steer: float, ego: EgoConfig) -> np.ndarray:
    """The vehicle's actuators: pedal and steering commands back to (a [m/s^2], delta [rad])."""
    a = throttle * ego.throttle_gain_mps2 - brake * ego.brake_gain_mps2
    delta = min(max(steer * ego.steer_gain_rad, -ego.delta_max_rad), ego.delta_max_rad)
    return np.array([a, delta])


def effective_control(control: np.ndarray, ego: EgoConfig) -> np.ndarray:
    """What the vehicle really does for a commanded (a, delta): actuate(f_c(u))."""
    return actuate(*command_converter(control, ego), ego)
