"""Ours' MPC in closed loop: the decision z in force -> the control actuated (numpy + casadi only).

Each step plans from the current state with the previous control and the goal state, warm-started
from the last converged plan; what reaches the actuator is a converged plan or the fallback
(:class:`PlanFollower`), never a non-converged iterate. The platform's environment wrapper
(``latent_mpc.methods.ours``) and the deployed controller (``latent_mpc.deploy``) both drive with it.
"""

from __future__ import annotations

import numpy as np

from latent_mpc.config import EgoConfig, MPCConfig
from latent_mpc.control.fallback import PlanFollower
from latent_mpc.control.mpc import MPCInputError, MPCSolution, ReferenceMPC


def goal_state(x_goal_m: float, x_m: float, cfg: MPCConfig, reference: bool = False) -> np.ndarray:
    """x_g: the goal point on the road centre (``x_goal_m`` along it), aligned with the road, at
    ``mpc.goal_speed_mps``; for ours' reference MPC (``reference``) no farther than
    ``mpc.goal_lookahead_m`` (> 0) ahead of the ego at ``x_m`` and no faster than its plans' cap."""
    speed = cfg.goal_speed_mps
    if reference:
        speed = min(speed, cfg.v_max_mps)
        if cfg.goal_lookahead_m > 0:
            x_goal_m = min(x_goal_m, x_m + cfg.goal_lookahead_m)
    return np.array([x_goal_m, 0.0, 0.0, speed])


class ReferenceTracker:
    """z -> (a [m/s^2], delta [rad]) through :class:`ReferenceMPC` (or its :class:`GuardedMPC`, given the
    obstacles of each step) and its fallback."""

    def __init__(self, mpc: ReferenceMPC, ego: EgoConfig):
        self.mpc, self.follower = mpc, PlanFollower(ego)
        self.u_prev = np.zeros(2)

    def reset(self) -> None:
        """A new episode: no warm start, no previous plan, no previous control."""
        self.mpc.reset()
        self.follower.reset()
        self.u_prev = np.zeros(2)

    def control(self, z, frenet: np.ndarray, x_goal_m: float,
                obstacles: np.ndarray | None = None) -> tuple[np.ndarray, str, MPCSolution | None, bool]:
        """(control, source, the solve or None, whether z was unusable) for decision ``z`` from the frenet
        state (x [m], y [m], psi [rad], v [m/s]) with the goal at ``x_goal_m`` (and, for a GuardedMPC, the
        ``obstacles`` (K, 6) to keep clear of). A non-finite z is not solved (the fallback acts)."""
        nonfinite = not np.all(np.isfinite(np.asarray(z, dtype=float)))
        try:
            goal = goal_state(x_goal_m, frenet[0], self.mpc.cfg, reference=True)
            sol = None if nonfinite else self.mpc.solve(frenet, self.u_prev, goal, z, obstacles)
        except MPCInputError:
            sol, nonfinite = None, True
        u, source = self.follower.control(sol)
        self.u_prev = u
        return u, source, sol, nonfinite
