"""Problem (mpc_re) and the Hard/Soft-MPC baselines, each built once and solved many times.

All three share dynamics, goal/energy/comfort costs and box bounds; they differ only in their extra
terms: the learned reference ``||x_k - x_ref||^2_{Q_ref}`` (ours), hard collision and road-boundary
constraints (Hard-MPC) or the same as slack penalties (Soft-MPC). The problem is written in the
centerline frame with x measured from the current position (the dynamics do not depend on x, and
small numbers condition IPOPT better); solutions are shifted back before they are returned.

Solvers (``MPCConfig.solver``):
- ``paper``: IPOPT, single shooting, cold start, explicit Euler -- the paper's stated set-up.
- ``fast``: IPOPT, multiple shooting, warm-started from the shifted previous solution (primal and
  dual), explicit Euler. The default.
- ``authors``: the authors' public code: multiple shooting with RK4 (4 sub-steps), IPOPT tol 1e-4,
  max_iter 100, warm start, Q_u = 0.1, Q_du = 1.

Imports numpy and casadi only.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from latent_mpc.config import MPCConfig
from latent_mpc.control.model import discrete_step

NX, NU = 4, 2
#: Columns of the obstacle array Hard/Soft-MPC take (centerline frame, as the env's oracle).
OBSTACLE_COLUMNS = ("x", "y", "psi", "v", "length", "width")
_FAR_M = 1.0e4  # where unused obstacle slots are parked, behind the ego


class MPCInputError(ValueError):
    """Non-finite input to an MPC solve; nothing was passed to CasADi."""


@dataclass(frozen=True)
class Preset:
    """How a solver name is realised."""

    shooting: str  # "single" | "multiple"
    integrator: str  # "euler" | "rk4"
    substeps: int
    warm_start: bool
    tol: float
    max_iter: int
    q_u: tuple[float, float]
    q_du: tuple[float, float]


def preset(cfg: MPCConfig) -> Preset:
    """The solver settings behind ``cfg.solver``."""
    if cfg.solver == "paper":
        return Preset("single", "euler", 1, False, cfg.tol, cfg.max_iter, cfg.q_u, cfg.q_du)
    if cfg.solver == "fast":  # the authors' tolerance; a capped budget (failures fall back, counted)
        return Preset("multiple", "euler", 1, cfg.warm_start, max(cfg.tol, 1e-4), min(cfg.max_iter, 50), cfg.q_u,
                      cfg.q_du)
    return Preset("multiple", "rk4", 4, True, 1e-4, 100, (0.1, 0.1), (1.0, 1.0))


@dataclass
class MPCSolution:
    """One solve: plan, optimal cost, solver verdict and timing."""

    u: np.ndarray  # (N, 2) controls (a [m/s^2], delta [rad])
    x: np.ndarray  # (N+1, 4) states (x [m], y [m], psi [rad], v [m/s]) in the centerline frame
    cost: float  # objective of the returned plan
    success: bool
    status: str
    iterations: int
    solve_time_s: float  # wall time of the solver call alone
    x_ref: np.ndarray | None = None  # (4,) absolute reference state (ours)
    q_ref: np.ndarray | None = None  # (4,) reference weights Q_ref = z_Q * Q_x (ours)
    inputs_clipped: bool = False  # z or x0 were outside their ranges and were clipped
    usable: bool = False  # may be actuated: converged, or (reference MPC) a non-converged plan, see below


def decode_z(z: np.ndarray, x0: np.ndarray, cfg: MPCConfig) -> tuple[np.ndarray, np.ndarray, bool]:
    """z -> (x_ref, Q_ref, clipped): Section IV-B's x_ref = z_x + x, Q_ref = z_Q (.) Q_x, Table II ranges."""
    z = np.asarray(z, dtype=float).reshape(-1)
    if z.shape != (8,) or not np.all(np.isfinite(z)):
        raise MPCInputError(f"z must be 8 finite numbers, got {z!r}")
    low, high = (np.array(b) for b in cfg.ranges.low_high())
    zc = np.clip(z, low, high)
    x_ref = np.array([x0[0] + zc[0], zc[1], zc[2], zc[3]])
    return x_ref, zc[4:] * np.array(cfg.q_x), bool(np.any(zc != z))


class _Planner:
    """Builds the NLP once for one variant (``reference``, ``hard`` or ``soft``); solves many times."""

    variant = "reference"

    def __init__(self, cfg: MPCConfig | None = None, road_half_width_m: float = 5.25):
        self.cfg = cfg = cfg or MPCConfig()
        self.pre = preset(cfg)
        self.N = cfg.horizon
        self.half_width_m = road_half_width_m
        self.M = cfg.safety.max_obstacles if self.variant != "reference" else 0
        self.C = cfg.safety.ego_circles
        self._warm: dict | None = None
        self._build()

    # ------------------------------------------------------------------------------ build

    def _build(self) -> None:
        cfg, pre, N, M = self.cfg, self.pre, self.N, self.M
        e = cfg.ego
        F = discrete_step(e.wheelbase_m, cfg.dt_s, pre.integrator, pre.substeps)
        p_x0, p_u0, p_goal = ca.SX.sym("x0", NX), ca.SX.sym("u_prev", NU), ca.SX.sym("x_goal", NX)
        p_ref, p_qref = ca.SX.sym("x_ref", NX), ca.SX.sym("q_ref", NX)
        p_obs = ca.SX.sym("obs", 6, M)  # per obstacle: x, y, vx, vy, semi-axis a, semi-axis b
        params = [p_x0, p_u0, p_goal, p_ref, p_qref, ca.vec(p_obs)]
        Qx, Qu, Qdu = (ca.diag(ca.DM(q)) for q in (cfg.q_x, pre.q_u, pre.q_du))

        U = [ca.SX.sym(f"u{k}", NU) for k in range(N)]
        if pre.shooting == "multiple":
            X = [ca.SX.sym(f"x{k}", NX) for k in range(N + 1)]
        else:
            X = [p_x0]
            for k in range(N):
                X.append(F(X[-1], U[k]))
        n_soft = (M + 1) if self.variant == "soft" else 0  # one slack per obstacle + one for the road, per stage
        S = [ca.SX.sym(f"s{k}", n_soft) for k in range(N)] if n_soft else []

        cost = 0
        for k in range(N):
            dx = X[k] - p_goal
            du = U[k] - (p_u0 if k == 0 else U[k - 1])
            cost += ca.bilin(Qx, dx, dx) + ca.bilin(Qu, U[k], U[k]) + ca.bilin(Qdu, du, du)
            if self.variant == "reference":
                cost += ca.dot(p_qref, (X[k] - p_ref) ** 2)
        dN = X[N] - p_goal
        cost += ca.bilin(Qx, dN, dN)

        w, lbw, ubw, g, lbg, ubg = [], [], [], [], [], []
        inf = np.inf
        y_max = self.half_width_m - e.width_m / 2 - cfg.safety.boundary_margin_m
        hard_y = self.variant == "hard"
        x_lb = [-inf, -y_max if hard_y else -inf, -inf, e.v_min_mps]
        x_ub = [inf, y_max if hard_y else inf, inf, e.v_max_mps]
        u_lb, u_ub = [e.a_min_mps2, -e.delta_max_rad], [e.a_max_mps2, e.delta_max_rad]
        self._ix, self._iu, self._is = [], [], []  # index of each block inside w

        def add_var(v, lo, hi, index_list):
            index_list.append(sum(int(x.numel()) for x in w))
            w.append(v)
            lbw.extend(lo)
            ubw.extend(hi)

        for k in range(N):
            if pre.shooting == "multiple":
                add_var(X[k], [0.0] * NX if k == 0 else x_lb, [0.0] * NX if k == 0 else x_ub, self._ix)
            add_var(U[k], u_lb, u_ub, self._iu)
            if n_soft:
                add_var(S[k], [0.0] * n_soft, [inf] * n_soft, self._is)
            if pre.shooting == "multiple":
                g.append(X[k + 1] - F(X[k], U[k]))
                lbg.extend([0.0] * NX)
                ubg.extend([0.0] * NX)
            else:
                g.append(X[k + 1][3])
                lbg.append(e.v_min_mps)
                ubg.append(e.v_max_mps)
                if hard_y:
                    g.append(X[k + 1][1])
                    lbg.append(-y_max)
                    ubg.append(y_max)
            g_s, lo_s, hi_s = self._safety(X[k + 1], k + 1, p_obs, S[k] if n_soft else None, y_max)
            g.extend(g_s)
            lbg.extend(lo_s)
            ubg.extend(hi_s)
            if n_soft:
                cost += cfg.safety.soft_weight * ca.sumsqr(S[k]) + cfg.safety.soft_l1_weight * ca.sum1(S[k])
        if pre.shooting == "multiple":
            add_var(X[N], x_lb, x_ub, self._ix)

        # x0 enters through the bounds of x_0 (multiple shooting) or the parameter (single shooting)
        self._x0_in_bounds = pre.shooting == "multiple"
        self._lbw, self._ubw = np.array(lbw, dtype=float), np.array(ubw, dtype=float)
        self._lbg, self._ubg = np.array(lbg, dtype=float), np.array(ubg, dtype=float)
        wv, pv, gv = ca.vertcat(*w), ca.vertcat(*params), ca.vertcat(*g)
        self._nw, self._ng = int(wv.numel()), int(gv.numel())
        opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": pre.tol,
                "ipopt.max_iter": pre.max_iter}
        if cfg.max_wall_time_s > 0:
            opts["ipopt.max_wall_time"] = cfg.max_wall_time_s
        cold_opts = dict(opts, **_parse_options(cfg.ipopt_extra))
        if pre.warm_start:  # a warm start near the optimum: small barrier, few iterations, else a cold retry
            opts.update({"ipopt.warm_start_init_point": "yes", "ipopt.warm_start_bound_push": 1e-6,
                         "ipopt.warm_start_mult_bound_push": 1e-6, "ipopt.warm_start_slack_bound_push": 1e-6,
                         "ipopt.mu_init": 1e-6, "ipopt.max_iter": min(cfg.warm_max_iter, pre.max_iter)})
        opts.update(_parse_options(cfg.ipopt_extra))
        plugin = "ipopt"
        if pre.shooting == "multiple" and cfg.backend == "fatrop":
            plugin = "fatrop"
            opts = {"print_time": False, "structure_detection": "auto", "expand": True,
                    "equality": [bool(lo == hi) for lo, hi in zip(lbg, ubg)],
                    "fatrop.print_level": 0, "fatrop.tol": pre.tol, "fatrop.max_iter": pre.max_iter}
            if pre.warm_start:
                opts.update({"fatrop.mu_init": 1e-6})
        if pre.shooting == "multiple" and cfg.backend == "sqp":
            plugin = "sqpmethod"  # exact-Hessian SQP (regularised) with the dense active-set QP qrqp
            opts = {"print_time": False, "print_header": False, "print_iteration": False, "print_status": False,
                    "qpsol": "qrqp", "qpsol_options": {"print_iter": False, "print_header": False,
                                                       "error_on_fail": False},
                    "max_iter": min(cfg.warm_max_iter, pre.max_iter), "tol_du": pre.tol, "tol_pr": pre.tol,
                    "convexify_strategy": "regularize", "error_on_fail": False}
        nlp = {"x": wv, "p": pv, "f": cost, "g": gv}
        self._solver = ca.nlpsol(f"mpc_{self.variant}", plugin, nlp, opts)
        # cold starts and failed warm starts use IPOPT from scratch (robust, the same optimum)
        self._cold = ca.nlpsol(f"mpc_{self.variant}_cold", "ipopt", nlp, cold_opts) if pre.warm_start else self._solver
        self._traj = ca.Function("traj", [wv, pv], [ca.horzcat(*X).T, ca.horzcat(*U).T])
        self._cost = ca.Function("cost", [wv, pv], [cost])
        self._F = F

    def _safety(self, xk, k: int, p_obs, sk, y_max: float):
        """Rows of g for stage k: obstacle clearance (hard: >= 0; soft: + slack >= 0) and soft road bounds."""
        if self.variant == "reference":
            return [], [], []
        cfg, e = self.cfg, self.cfg.ego
        rows, lo, hi = [], [], []
        t = k * cfg.dt_s
        for i in range(self.M):
            ox = p_obs[0, i] + p_obs[2, i] * t
            oy = p_obs[1, i] + p_obs[3, i] * t
            for c in range(self.C):
                off = (c - (self.C - 1) / 2) * (e.length_m / self.C)  # circle centres along the body
                cx = xk[0] + off * ca.cos(xk[2])
                cy = xk[1] + off * ca.sin(xk[2])
                h = ((cx - ox) / p_obs[4, i]) ** 2 + ((cy - oy) / p_obs[5, i]) ** 2 - 1.0
                rows.append(h + sk[i] if sk is not None else h)
                lo.append(0.0)
                hi.append(np.inf)
        if sk is not None:  # soft road boundary |y| <= y_max + s
            rows += [y_max + sk[self.M] - xk[1], y_max + sk[self.M] + xk[1]]
            lo += [0.0, 0.0]
            hi += [np.inf, np.inf]
        return rows, lo, hi

    # ------------------------------------------------------------------------------ solve

    def reset(self) -> None:
        """Forget the warm start (call at the start of an episode)."""
        self._warm = None

    def _check(self, name: str, arr, n: int) -> np.ndarray:
        a = np.asarray(arr, dtype=float).reshape(-1)
        if a.shape != (n,) or not np.all(np.isfinite(a)):
            raise MPCInputError(f"{name} must be {n} finite numbers, got {arr!r}")
        return a

    def _obstacle_params(self, x0: np.ndarray, obstacles: np.ndarray | None) -> np.ndarray:
        """(6, M) block: nearest M obstacles (by |dx|) as x-relative position, velocity and ellipse axes."""
        out = np.zeros((6, self.M))
        out[0] = -_FAR_M
        out[4:] = 1.0
        if self.M == 0:
            return out
        obs = np.zeros((0, 6)) if obstacles is None else np.asarray(obstacles, dtype=float).reshape(-1, 6)
        if not np.all(np.isfinite(obs)):
            raise MPCInputError("obstacles must be finite (columns x, y, psi, v, length, width)")
        sc, e = self.cfg.safety, self.cfg.ego
        dx = obs[:, 0] - x0[0]
        near = np.flatnonzero(np.abs(dx) <= sc.horizon_check_m)
        near = near[np.argsort(np.abs(dx[near]))][: self.M]
        r_ego = math.hypot(e.length_m / (2 * self.C), e.width_m / 2)  # radius of each covering circle
        for j, i in enumerate(near):
            x, y, psi, v, length, width = obs[i]
            out[:, j] = [dx[i], y, v * math.cos(psi), v * math.sin(psi),
                         math.sqrt(2) * length / 2 + r_ego + sc.margin_m, math.sqrt(2) * width / 2 + r_ego + sc.margin_m]
        return out

    def _initial_guess(self, x0r: np.ndarray, x0_abs: float) -> tuple[np.ndarray, dict]:
        """Shifted previous solution (warm) or a zero-control roll-out (cold)."""
        w0 = np.zeros(self._nw)
        warm = self._warm if self.pre.warm_start else None
        if warm is not None:
            X = warm["x"].copy()  # absolute x; this solve measures x from x0_abs
            X[:, 0] -= x0_abs
            X = np.vstack([X[1:], X[-1:]])
            X[0] = x0r
            U = np.vstack([warm["u"][1:], warm["u"][-1:]])
        else:  # cold: coast; the safety variants brake to a stop (clear of what lies ahead) and steer
            U = np.zeros((self.N, NU))  # slightly left, which breaks the symmetry of an obstacle dead ahead
            if self.variant != "reference":
                U[:, 0], U[:, 1] = self.cfg.ego.a_min_mps2 / 2, 0.02
            X = [x0r]
            for k in range(self.N):
                X.append(np.array(self._F(X[-1], U[k])).reshape(-1))
                X[-1][3] = max(X[-1][3], self.cfg.ego.v_min_mps)
            X = np.array(X)
        for k, i in enumerate(self._iu):
            w0[i:i + NU] = U[k]
        for k, i in enumerate(self._ix):
            w0[i:i + NX] = X[k]
        kw = {}
        if warm is not None and not warm.get("primal_only"):
            kw = {"lam_x0": warm["lam_x"], "lam_g0": warm["lam_g"]}
        return w0, kw

    def _solve(self, x0, u_prev, x_goal, x_ref=None, q_ref=None, obstacles=None, clipped=False) -> MPCSolution:
        cfg, e = self.cfg, self.cfg.ego
        x0 = self._check("x0", x0, NX)
        u_prev = self._check("u_prev", u_prev, NU)
        x_goal = self._check("x_goal", x_goal, NX)
        v_meas = x0[3]
        x0 = x0.copy()
        x0[3] = min(max(x0[3], e.v_min_mps), e.v_max_mps)  # a measured speed past the bounds stays feasible
        clipped = clipped or x0[3] != v_meas
        u_prev = np.clip(u_prev, [e.a_min_mps2, -e.delta_max_rad], [e.a_max_mps2, e.delta_max_rad])
        shift = np.array([x0[0], 0.0, 0.0, 0.0])
        x0r = x0 - shift
        ref = np.zeros(NX) if x_ref is None else x_ref - shift
        qr = np.zeros(NX) if q_ref is None else q_ref
        p = np.concatenate([x0r, u_prev, x_goal - shift, ref, qr, self._obstacle_params(x0, obstacles).T.reshape(-1)])
        lbw, ubw = self._lbw.copy(), self._ubw.copy()
        if self._x0_in_bounds:
            lbw[self._ix[0]:self._ix[0] + NX] = x0r
            ubw[self._ix[0]:self._ix[0] + NX] = x0r
        w0, warm_kw = self._initial_guess(x0r, x0[0])
        t0 = time.perf_counter()
        solver = self._solver if warm_kw else self._cold
        res = solver(x0=w0, p=p, lbx=lbw, ubx=ubw, lbg=self._lbg, ubg=self._ubg, **warm_kw)
        stats = solver.stats()
        iterations = int(stats.get("iter_count", 0))
        suboptimal_ok = self.variant == "reference" and cfg.actuate_suboptimal
        if warm_kw and not stats.get("success", False) and not suboptimal_ok:  # not converged: retry cold
            res = self._cold(x0=w0, p=p, lbx=lbw, ubx=ubw, lbg=self._lbg, ubg=self._ubg)
            stats = self._cold.stats()
            iterations += int(stats.get("iter_count", 0))
        dt = time.perf_counter() - t0
        w = np.array(res["x"]).reshape(-1)
        X, U = (np.array(a) for a in self._traj(w, p))
        X = X + shift
        ok = bool(stats.get("success", False)) and np.all(np.isfinite(w))
        usable = ok
        if not ok and suboptimal_ok and np.all(np.isfinite(U)):
            # IPOPT keeps every iterate inside the control box, and the reference MPC has no other
            # constraints: the iterate's controls, rolled out through the model, are a feasible plan.
            U = np.clip(U, [e.a_min_mps2, -e.delta_max_rad], [e.a_max_mps2, e.delta_max_rad])
            X = self._rollout(x0, U)
            usable = True
        if ok or usable:  # a usable iterate's multipliers are as good a start as any
            self._warm = {"x": X.copy(), "u": U.copy(), "lam_x": np.array(res["lam_x"]).reshape(-1),
                          "lam_g": np.array(res["lam_g"]).reshape(-1)}
        elif np.all(np.isfinite(w)):  # the last iterate is a better start than a roll-out; its duals are not
            self._warm = {"x": X.copy(), "u": U.copy(), "primal_only": True}
        else:
            self._warm = None
        cost = float(res["f"]) if ok else self.objective(x0, u_prev, x_goal, U, x_ref, q_ref)
        return MPCSolution(u=U, x=X, cost=cost, success=ok, usable=usable,
                           status=str(stats.get("return_status", "")),
                           iterations=iterations, solve_time_s=dt,
                           x_ref=None if x_ref is None else np.asarray(x_ref, dtype=float).copy(),
                           q_ref=None if q_ref is None else np.asarray(q_ref, dtype=float).copy(),
                           inputs_clipped=clipped)

    def _rollout(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """(N+1, 4) states of the control sequence U from x0 under the MPC's own model."""
        X = [np.asarray(x0, dtype=float)]
        for k in range(self.N):
            X.append(np.array(self._F(X[-1], U[k])).reshape(-1))
        return np.array(X)

    def objective(self, x0, u_prev, x_goal, U: np.ndarray, x_ref=None, q_ref=None) -> float:
        """The objective (mpc_re) of a control sequence U (N, 2) rolled out from x0 (no safety terms)."""
        X = self._rollout(x0, U)
        pre, cfg = self.pre, self.cfg
        Qx, Qu, Qdu = (np.array(q) for q in (cfg.q_x, pre.q_u, pre.q_du))
        qr = np.zeros(NX) if q_ref is None else np.asarray(q_ref)
        ref = np.zeros(NX) if x_ref is None else np.asarray(x_ref)
        J = 0.0
        for k in range(self.N):
            du = U[k] - (u_prev if k == 0 else U[k - 1])
            J += Qx @ (X[k] - x_goal) ** 2 + Qu @ U[k] ** 2 + Qdu @ du**2 + qr @ (X[k] - ref) ** 2
        return float(J + Qx @ (X[self.N] - x_goal) ** 2)


class ReferenceMPC(_Planner):
    """Ours: problem (mpc_re) with the learned reference term; ``solve(x0, u_prev, x_goal, z)``."""

    variant = "reference"

    def solve(self, x0, u_prev, x_goal, z) -> MPCSolution:
        """Plan from frenet state x0 given the previous control, the goal state and raw z (Table II order)."""
        x0 = self._check("x0", x0, NX)
        x_ref, q_ref, clipped = decode_z(z, x0, self.cfg)
        return self._solve(x0, u_prev, x_goal, x_ref, q_ref, clipped=clipped)


class HardMPC(_Planner):
    """Hard-MPC (mpc_org): hard clearance to constant-velocity predictions of oracle participants and
    hard road bounds |y| <= half width - ego half width - margin."""

    variant = "hard"

    def solve(self, x0, u_prev, x_goal, obstacles) -> MPCSolution:
        """Plan from x0 around ``obstacles`` (K, 6): x, y, psi, v, length, width in the centerline frame."""
        return self._solve(x0, u_prev, x_goal, obstacles=obstacles)


class SoftMPC(HardMPC):
    """Soft-MPC: Hard-MPC's constraints as slacks with quadratic + linear penalties in the cost."""

    variant = "soft"


def _parse_options(text: str) -> dict:
    """'a=1;b=yes' -> {'ipopt.a': 1.0, 'ipopt.b': 'yes'}."""
    out = {}
    for item in filter(None, (t.strip() for t in text.split(";"))):
        key, _, val = item.partition("=")
        try:
            out["ipopt." + key.strip()] = int(val) if val.strip().lstrip("-").isdigit() else float(val)
        except ValueError:
            out["ipopt." + key.strip()] = val.strip()
    return out
