"""The MPC's vehicle model in CasADi: the same kinematic bicycle as ``latent_mpc.sim.vehicle``.

Applied in the centerline frame (x, y, psi, v) exactly like the paper (curvature is not modelled).
"""

from __future__ import annotations

import casadi as ca


def bicycle_rhs(x: ca.SX, u: ca.SX, wheelbase_m: float) -> ca.SX:
    """f(x, u) of eq. (1) for state (x, y, psi, v) and control (a, delta)."""
    psi, v = x[2], x[3]
    a, delta = u[0], u[1]
    return ca.vertcat(v * ca.cos(psi + delta), v * ca.sin(psi + delta), 2.0 * v / wheelbase_m * ca.sin(delta), a)


def discrete_step(wheelbase_m: float, dt_s: float, method: str = "euler", substeps: int = 1) -> ca.Function:
    """F(x, u) -> x_next: explicit Euler (the paper, and the simulator) or RK4 with sub-steps."""
    x, u = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    h = dt_s / substeps
    xn = x
    for _ in range(substeps):
        if method == "euler":
            xn = xn + h * bicycle_rhs(xn, u, wheelbase_m)
        elif method == "rk4":
            k1 = bicycle_rhs(xn, u, wheelbase_m)
            k2 = bicycle_rhs(xn + h / 2 * k1, u, wheelbase_m)
            k3 = bicycle_rhs(xn + h / 2 * k2, u, wheelbase_m)
            k4 = bicycle_rhs(xn + h * k3, u, wheelbase_m)
            xn = xn + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        else:
            raise ValueError(f"unknown integration method {method!r}")
    return ca.Function("F", [x, u], [xn], ["x", "u"], ["x_next"])
