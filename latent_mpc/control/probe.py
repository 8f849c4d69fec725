"""Seeded closed loops that measure how an MPC converges (shared by benchmarks/mpc_solvers.py and the tests).

The state is stepped by the MPC's own bicycle model (speed kept in bounds) under each solve's first control (a
non-converged solve applies the vehicle's safe stop), so a preset is measured on the problems its own plans lead to.
Imports numpy and the control layer only.
"""

from __future__ import annotations

import numpy as np

from latent_mpc.config import MPCConfig
from latent_mpc.control.mpc import ReferenceMPC

GOAL_M = 275.0  # [m] goal distance ahead of the start, as in an episode


CRUISE_Z = np.array([10.0, 0.0, 0.0, 8.0, 1.0, 1.0, 1.0, 1.0])  # a lane-keeping z: 10 m ahead, centre, 8 m/s


def z_sequence(rng: np.random.Generator, n: int, regime: str) -> list[np.ndarray]:
    """Decision vectors inside Table II, as a policy produces them.

    ``slow``: a random walk of ~1 % of each range per step from a lane-keeping z; ``slow-any``: the
    same walk from a uniform draw of the whole box (often a z no useful policy outputs, where the
    nonconvex problem has several local optima); ``jump``: on 30 % of steps a fresh uniform draw
    from the box, else a ~5 % move (a stochastic training policy).
    """
    low, high = (np.array(b) for b in MPCConfig().ranges.low_high())
    z, out = (CRUISE_Z.copy() if regime == "slow" else rng.uniform(low, high)), []
    for _ in range(n):
        if regime == "jump" and rng.random() < 0.3:
            z = rng.uniform(low, high)
        else:
            z = np.clip(z + rng.normal(0.0, 0.05 if regime == "jump" else 0.01, 8) * (high - low), low, high)
        out.append(z.copy())
    return out


def closed_loop(m: ReferenceMPC, zs: list[np.ndarray], paper: ReferenceMPC | None) -> dict:
    """One preset in closed loop over ``zs``; ``paper`` (if given) solves every same problem cold."""
    m.reset()
    x, u = np.array([0.0, 0.0, 0.0, 2.0]), np.zeros(2)
    goal = np.array([GOAL_M, 0.0, 0.0, 10.0])
    r = {k: [] for k in ("t", "it", "ok", "starts", "gap", "t_paper", "ok_paper")}
    for z in zs:
        s = m.solve(x, u, goal, z)
        r["t"].append(s.solve_time_s)
        r["it"].append(s.iterations)
        r["ok"].append(s.success)
        r["starts"].append(s.starts)
        if paper is not None:
            b = paper.solve(x, u, goal, z)
            r["t_paper"].append(b.solve_time_s)
            r["ok_paper"].append(b.success)
            if b.success and s.success:
                r["gap"].append((s.cost - b.cost) / abs(b.cost))
        u = s.u[0] if s.success else np.array(m.cfg.ego.safe_stop)
        x = m.model_step(x, u)
        goal[0] = max(goal[0], x[0] + 50.0)
    return {k: np.array(v) for k, v in r.items()}


CARS = np.array([[25.0, 0.3, 0.0, 4.0, 4.69, 1.85], [45.0, 3.5, 0.0, 5.0, 4.69, 1.85],
                 [60.0, -3.5, 0.0, 6.0, 4.69, 1.85], [90.0, 0.0, 0.0, 5.0, 4.69, 1.85],
                 [120.0, 3.5, 0.0, 4.5, 5.9, 2.05], [140.0, -3.5, 0.0, 7.0, 2.2, 0.9]])


def safety_loop(m, steps: int) -> dict:
    """Hard/Soft-MPC closed loop among six cars at constant speed (oracle, constant-velocity prediction)."""
    m.reset()
    obs = CARS.copy()
    x, u = np.array([0.0, 0.0, 0.0, 6.0]), np.zeros(2)
    goal = np.array([GOAL_M, 0.0, 0.0, 10.0])
    r = {k: [] for k in ("t", "it", "ok", "starts")}
    for _ in range(steps):
        s = m.solve(x, u, goal, obs)
        for k, v in (("t", s.solve_time_s), ("it", s.iterations), ("ok", s.success), ("starts", s.starts)):
            r[k].append(v)
        u = s.u[0] if s.success else np.array(m.cfg.ego.safe_stop)
        x = m.model_step(x, u)
        obs[:, 0] += obs[:, 3] * m.cfg.dt_s
        goal[0] = max(goal[0], x[0] + 50.0)
    return {k: np.array(v) for k, v in r.items()}
