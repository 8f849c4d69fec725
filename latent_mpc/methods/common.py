"""What every MPC-driven method records per step, and the goal state the MPCs track from a step's info."""

from __future__ import annotations

import numpy as np

from latent_mpc.config import MPCConfig
from latent_mpc.control import MPCSolution
from latent_mpc.control import goal_state as control_goal_state
from latent_mpc.sim.geometry import to_global
from latent_mpc.sim.network import Road

STATE_NAMES = ("x", "y", "psi", "v")  # the frenet state entries x_ref sets and Q_ref weighs, in order


def goal_state(info: dict, cfg: MPCConfig, reference: bool = False) -> np.ndarray:
    """``control.goal_state`` for the goal and ego of an environment step's ``info``."""
    return control_goal_state(info["x_goal_m"], info["ego_frenet"][0], cfg, reference)


def mpc_log(road: Road, sol: MPCSolution | None, source: str, nonfinite: bool = False, plan: bool = True) -> dict:
    """Per-step columns: solve time/success/status, fallback, x_ref with its weights Q_ref and (``plan``) the
    plan in the global frame, for the episode logs and rendering."""
    out = {"solve_time_s": np.nan, "mpc_success": False, "mpc_status": "not solved", "mpc_iterations": 0,
           "fallback": source in ("shifted", "stop"), "control_source": source, "nonfinite_action": nonfinite,
           **{f"{n}_ref": np.nan for n in STATE_NAMES}, "X_ref": np.nan, "Y_ref": np.nan,
           **{f"q_{n}_ref": np.nan for n in STATE_NAMES}, "plan_X": [], "plan_Y": []}
    if sol is None:
        return out
    out.update(solve_time_s=sol.solve_time_s, mpc_success=sol.success, mpc_status=sol.status,
               mpc_iterations=sol.iterations)
    line = road.centerline
    if sol.x_ref is not None:
        X, Y, _ = to_global(line, sol.x_ref[:1], sol.x_ref[1:2], sol.x_ref[2:3])
        out.update({f"{n}_ref": r for n, r in zip(STATE_NAMES, sol.x_ref)}, X_ref=float(X[0]), Y_ref=float(Y[0]),
                   **{f"q_{n}_ref": float(q) for n, q in zip(STATE_NAMES, sol.q_ref)})
    if sol.success and plan:
        PX, PY, _ = to_global(line, sol.x[:, 0], sol.x[:, 1], sol.x[:, 2])
        out.update(plan_X=PX.tolist(), plan_Y=PY.tolist())
    return out


def perceived_log(road: Road, seen: np.ndarray) -> dict:
    """Per-step columns of the objects ours-plus keeps clear of (``sim.perception`` columns, centerline frame) as
    boxes in the global frame, oriented along the road: ``seen_X``, ``seen_Y`` [m], ``seen_yaw`` [rad],
    ``seen_length``, ``seen_width`` [m], ``seen_v`` (speed along the road) [m/s]; lists, empty without any."""
    seen = np.asarray(seen, dtype=float).reshape(-1, 6)
    X, Y, yaw = to_global(road.centerline, seen[:, 0], seen[:, 1], seen[:, 2]) if len(seen) else ([], [], [])
    return {"seen_X": list(map(float, X)), "seen_Y": list(map(float, Y)), "seen_yaw": list(map(float, yaw)),
            "seen_length": seen[:, 4].tolist(), "seen_width": seen[:, 5].tolist(), "seen_v": seen[:, 3].tolist()}
