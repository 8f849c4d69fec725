"""Problem (mpc_re) and the Hard/Soft-MPC baselines, each built once and solved many times.

All three share dynamics, goal/energy/comfort costs and box bounds; they differ only in their extra
terms: the learned reference ``||x_k - x_ref||^2_{Q_ref}`` (ours), hard collision and road-boundary
constraints (Hard-MPC) or the same as slack penalties (Soft-MPC). The problem is written in the
centerline frame with x measured from the current position (the dynamics do not depend on x, and
small numbers condition the solver better); solutions are shifted back before they are returned.

Solvers (``MPCConfig.solver``); every preset solves the same problem, they differ in how it is posed:
- ``paper``: IPOPT, single shooting, cold start, explicit Euler, tol 1e-6 -- the paper's stated
  set-up and the reference every other preset's optimum is compared with.
- ``fast`` (default): multiple shooting solved by fatrop (structure-exploiting interior point),
  the objective scaled so that the initial guess costs 100 (the optimum is unchanged; the raw
  objective is 1e7-4e8), a primal-only start at a normal barrier: the previous controls shifted
  and rolled out from the new state or, for ours, a z-dependent tracking roll-out when that costs
  less. A start that fails is retried once from the other; a solve that still fails is reported,
  never actuated.
- ``authors``: the authors' public code: multiple shooting with RK4 (4 sub-steps), IPOPT tol 1e-4,
  max_iter 100, warm start, Q_u = 0.1, Q_du = 1.

Imports numpy and casadi only.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from latent_mpc.config import MPCConfig
from latent_mpc.control.functions import DISABLE_ENV, Bound, Solver, cache_dir
from latent_mpc.control.model import discrete_step

NX, NU = 4, 2
#: 'fast' divides the objective so that the initial guess costs this much: O(100), like IPOPT's own
#: gradient scaling; with O(1) the tol-1e-4 stop left 17 % of slow-z optima > 0.1 % off 'paper'.
_SCALED_START_COST = 100.0
#: Columns of the obstacle array Hard/Soft-MPC take (centerline frame, as the env's oracle).
OBSTACLE_COLUMNS = ("x", "y", "psi", "v", "length", "width")


class MPCInputError(ValueError):
    """Non-finite input to an MPC solve; nothing was passed to CasADi."""


@dataclass(frozen=True)
class Preset:
    """How a solver name is realised."""

    shooting: str  # "single" | "multiple"
    integrator: str  # "euler" | "rk4"
    substeps: int
    backend: str  # "ipopt" | "fatrop"
    warm_start: bool  # primal start from the shifted previous plan
    scaled: bool  # objective scaled so that the initial guess costs _SCALED_START_COST
    tol: float
    max_iter: int
    q_u: tuple[float, float]
    q_du: tuple[float, float]
    mu_init: float  # initial barrier parameter (IPOPT's and fatrop's default: 0.1)


def preset(cfg: MPCConfig, references: bool = True) -> Preset:
    """The solver settings behind ``cfg.solver`` for a problem with or without ours' learned reference term
    (``cfg.tol``/``cfg.max_iter``/``cfg.mu_init`` override when > 0)."""
    def own(tol: float, max_iter: int) -> tuple[float, int]:
        return (cfg.tol or tol), (cfg.max_iter or max_iter)

    if cfg.solver == "paper":
        return Preset("single", "euler", 1, "ipopt", False, False, *own(1e-6, 1000), cfg.q_u, cfg.q_du,
                      cfg.mu_init or 0.1)
    if cfg.solver == "fast":
        # ours' fatrop from a primal warm start at mu_init 1e-3: a third fewer iterations than at 0.1, the
        # same optima (benchmarks/mpc_solvers.py). Hard/Soft-MPC keep 0.1: at 1e-3 Hard-MPC converged on
        # 97.7 % of Table I's steps against 98.95 % (docs/benchmarks.md); IPOPT keeps 0.1
        mu = cfg.mu_init or (1e-3 if cfg.backend == "fatrop" and references else 0.1)
        return Preset("multiple", "euler", 1, cfg.backend, cfg.warm_start, True, *own(1e-4, 200), cfg.q_u, cfg.q_du,
                      mu)
    return Preset("multiple", "rk4", 4, "ipopt", True, False, *own(1e-4, 100), (0.1, 0.1), (1.0, 1.0),
                  cfg.mu_init or 0.1)


@dataclass
class MPCSolution:
    """One solve: plan, optimal cost, solver verdict and timing. Only a converged plan is actuated: a solve
    that did not converge (IPOPT's "Solved_To_Acceptable_Level" included) returns NaN ``u``, ``x`` and
    ``cost``, so its iterate cannot be actuated by mistake."""

    u: np.ndarray  # (N, 2) controls (a [m/s^2], delta [rad]); NaN unless success
    x: np.ndarray  # (N+1, 4) states (x [m], y [m], psi [rad], v [m/s]) in the centerline frame; NaN unless success
    cost: float  # objective (unscaled) of the returned plan; NaN unless success
    success: bool  # the solver converged to its requested tolerance
    status: str  # "Solve_Succeeded" or the solver's own status ("<plugin>: <return_status>")
    iterations: int  # solver iterations, all starts together
    solve_time_s: float  # wall time of the solver calls alone
    starts: int = 1  # initial guesses tried (a failed first start is retried from the other one)
    x_ref: np.ndarray | None = None  # (4,) absolute reference state (ours)
    q_ref: np.ndarray | None = None  # (4,) reference weights Q_ref = z_Q * Q_x (ours)
    inputs_clipped: bool = False  # z or x0 were outside their ranges and were clipped


def converged(stats: dict) -> bool:
    """Whether a solver's ``stats()`` say it converged to the requested tolerance: CasADi reports
    ``success`` for IPOPT's "Solved_To_Acceptable_Level" too, which here is a failure."""
    return bool(stats.get("success", False)) and stats.get("return_status") != "Solved_To_Acceptable_Level"


#: the grid z is rounded to before the MPC reads it, in z's own units (2^-20: about 1e-6 m, rad, m/s or weight);
#: scaling by a power of two and rounding are exact, so two float64 implementations of one actor (the platform's,
#: an exported ONNX graph) whose outputs differ in their last bits give the same plan, which the nonconvex MPC
#: would otherwise part from within tens of steps (docs/deployment.md)
Z_GRID = 2.0**-20


def decode_z(z: np.ndarray, x0: np.ndarray, cfg: MPCConfig) -> tuple[np.ndarray, np.ndarray, bool]:
    """z -> (x_ref, Q_ref, clipped): Section IV-B's x_ref = z_x + x, Q_ref = z_Q (.) Q_x, Table II ranges; z is
    rounded to :data:`Z_GRID`, then clipped to the ranges (``clipped``: whether the ranges cut z)."""
    z = np.asarray(z, dtype=float).reshape(-1)
    if z.shape != (8,) or not np.all(np.isfinite(z)):
        raise MPCInputError(f"z must be 8 finite numbers, got {z!r}")
    low, high = (np.array(b) for b in cfg.ranges.low_high())
    zc = np.clip(z, low, high)
    zq = np.clip(np.round(z / Z_GRID) * Z_GRID, low, high)
    x_ref = np.array([x0[0] + zq[0], zq[1], zq[2], zq[3]])
    return x_ref, zq[4:] * np.array(cfg.q_x), bool(np.any(zc != z))


#: The problems built in this process, by (variant, config, road half-width, compile switch, cache): building
#: Hard-MPC's takes ~2 s (its SX graph, then loading its compiled solver), once per worker, not per controller.
_BUILT: dict[tuple, dict] = {}
_BUILT_FIELDS = ("_solver", "_f", "plugin", "_lbw", "_ubw", "_lbg", "_ubg", "_nw", "_ix", "_iu", "_iy")


class _Planner:
    """Builds the NLP once for one variant (``reference``, ``hard``, ``soft`` or ``guarded``, each a set of
    the traits below); solves many times.

    :meth:`save` serializes the built problem (its CasADi functions and bounds) and :meth:`load` solves
    it again without building it, as a deployed controller does (``latent_mpc.deploy``)."""

    variant = "reference"
    #: the learned reference term (ours: its speed cap, its cold start, the cheaper start first)
    references = True
    #: clearance to the obstacles: "none", "hard" (>= 0) or "soft" (a penalised slack per obstacle and stage)
    obstacles = "none"
    #: the road bound |y| <= y_max: "none", "hard" or "soft"
    road = "none"
    #: the built problem's CasADi functions, one serialized file each
    FUNCTIONS = ("solver", "traj", "cost", "F", "F_clip", "roll", "roll_clip", "cold")

    def __init__(self, cfg: MPCConfig | None = None, road_half_width_m: float = 5.25, saved: Path | None = None):
        self.cfg = cfg = cfg or MPCConfig()
        self.pre = preset(cfg, self.references)
        self.N = cfg.horizon
        self.half_width_m = road_half_width_m
        self.M = self.slots(cfg)
        self.C = cfg.safety.ego_circles
        self.v_max_mps = cfg.v_max_mps if self.references else cfg.ego.v_max_mps  # the cap is ours' only
        self._warm_u: np.ndarray | None = None  # (N, 2) controls of the last converged plan
        if saved is not None:
            self._load(Path(saved))
        else:  # built once per process: another planner of the same problem shares its functions and solver
            key = (self.variant, cfg, road_half_width_m, os.environ.get(DISABLE_ENV), str(cache_dir()))
            if key not in _BUILT:
                self._build()
                for name in ("_lbw", "_ubw", "_lbg", "_ubg"):
                    getattr(self, name).setflags(write=False)  # shared: a solve copies before it changes one
                _BUILT[key] = {name: getattr(self, name) for name in _BUILT_FIELDS}
            self.__dict__.update(_BUILT[key])
        self._call = {name: Bound(f) for name, f in self._f.items()}  # the same functions, called fast (the
        # solver's: the compiled one when cached, else the interpreter's)
        self._call["solver"] = Bound(self._solver.current)
        # where each state / control lands in the decision vector w, element by element
        self._x_at = (np.array(self._ix, dtype=int)[:, None] + np.arange(NX)).reshape(-1)
        self._u_at = (np.array(self._iu, dtype=int)[:, None] + np.arange(NU)).reshape(-1)

    # ------------------------------------------------------------------------------ save / load

    def save(self, root: Path) -> Path:
        """Write the built problem to ``root``: each of :data:`FUNCTIONS` as ``<name>.casadi`` and the
        bounds and block indices as ``problem.json``."""
        root = Path(root)
        root.mkdir(parents=True, exist_ok=True)
        for name, f in {"solver": self._solver.interpreted, **self._f}.items():
            f.save(str(root / f"{name}.casadi"))
        problem = {"variant": self.variant, "horizon": self.N, "plugin": self.plugin, "nw": self._nw,
                   "solver_options": self._solver.opts,
                   "ix": self._ix, "iu": self._iu, "iy": self._iy, **{k: getattr(self, f"_{k}").tolist()
                                                      for k in ("lbw", "ubw", "lbg", "ubg")}}
        (root / "problem.json").write_text(json.dumps(problem))
        return root

    @classmethod
    def load(cls, cfg: MPCConfig, root: Path, road_half_width_m: float = 5.25):
        """The problem :meth:`save` wrote to ``root``, for ``cfg`` (ValueError when it is another problem)."""
        return cls(cfg, road_half_width_m, saved=root)

    def _load(self, root: Path) -> None:
        problem = json.loads((root / "problem.json").read_text())
        want = {"variant": self.variant, "horizon": self.N}
        for key, value in want.items():
            if problem[key] != value:
                raise ValueError(f"{root}: a saved {key} of {problem[key]!r}, the configuration's is {value!r}")
        missing = [name for name in self.FUNCTIONS if not (root / f"{name}.casadi").exists()]
        if missing:
            raise ValueError(f"{root}: no {', '.join(missing)} (.casadi): written by another version of this "
                             "problem's functions; export the policy again")
        f = {name: ca.Function.load(str(root / f"{name}.casadi")) for name in self.FUNCTIONS}
        if f["solver"].size1_in("x0") != problem["nw"]:
            raise ValueError(f"{root}: the solver takes {f['solver'].size1_in('x0')} variables, problem.json says "
                             f"{problem['nw']}")
        self._f = {k: v for k, v in f.items() if k != "solver"}
        # compiled like a built one when the export names its options (older exports: interpreted)
        opts, mode = problem.get("solver_options"), self._compile_mode()
        self._solver = Solver(f["solver"].name(), problem["plugin"], f["solver"].oracle(), opts or {},
                              mode if opts is not None else "off", interpreted=f["solver"])
        self.plugin, self._nw, self._ix, self._iu = problem["plugin"], problem["nw"], problem["ix"], problem["iu"]
        self._iy = problem.get("iy", [])
        for k in ("lbw", "ubw", "lbg", "ubg"):
            setattr(self, f"_{k}", np.array(problem[k], dtype=float))

    # ------------------------------------------------------------------------------ build

    def _build(self) -> None:
        cfg, pre, N, M = self.cfg, self.pre, self.N, self.M
        e = cfg.ego
        F = discrete_step(e.wheelbase_m, cfg.dt_s, pre.integrator, pre.substeps)
        p_x0, p_u0, p_goal = ca.SX.sym("x0", NX), ca.SX.sym("u_prev", NU), ca.SX.sym("x_goal", NX)
        p_ref, p_qref = ca.SX.sym("x_ref", NX), ca.SX.sym("q_ref", NX)
        p_obs = ca.SX.sym("obs", 7, M)  # per obstacle: x, y, vx, vy, semi-axis a, semi-axis b, in use (1/0)
        p_scale = ca.SX.sym("scale")  # the objective is divided by this (the optimum does not change)
        params = [p_x0, p_u0, p_goal, p_ref, p_qref, ca.vec(p_obs), p_scale]
        Qx, Qu, Qdu = (ca.diag(ca.DM(q)) for q in (cfg.q_x, pre.q_u, pre.q_du))
        multiple = pre.shooting == "multiple"

        U = [ca.SX.sym(f"u{k}", NU) for k in range(N)]
        X = [ca.SX.sym(f"x{k}", NX) for k in range(N + 1)] if multiple else [p_x0]
        # one slack per obstacle (+ one for the road), per stage
        n_soft = (M if self.obstacles == "soft" else 0) + (self.road == "soft")
        S = [ca.SX.sym(f"s{k}", n_soft) for k in range(N)] if n_soft else []

        inf = np.inf
        y_max = self.half_width_m - e.width_m / 2 - cfg.safety.boundary_margin_m
        hard_y = self.road == "hard"
        x_lb = [-inf, -y_max if hard_y else -inf, -inf, e.v_min_mps]
        x_ub = [inf, y_max if hard_y else inf, inf, self.v_max_mps]
        u_lb, u_ub = [e.a_min_mps2, -e.delta_max_rad], [e.a_max_mps2, e.delta_max_rad]
        w, lbw, ubw, g, lbg, ubg = [], [], [], [], [], []
        self._ix, self._iu = [], []  # index of each block inside w
        self._iy = []  # per stage: the first g row of its road bound (single-shooting hard, soft), for local bounds

        def add_var(v, lo, hi, index_list):
            if index_list is not None:
                index_list.append(sum(int(x.numel()) for x in w))
            w.append(v)
            lbw.extend(lo)
            ubw.extend(hi)

        def add_rows(rows, lo, hi):
            g.extend(rows)
            lbg.extend(lo)
            ubg.extend(hi)

        # Stage by stage (x_k, u_k, s_k; then x_N), each stage's dynamics before its path rows: the order
        # fatrop's structure detection needs. Path rows of stage k act on x_{k+1} = F(x_k, u_k).
        for k in range(N):
            if multiple:
                add_var(X[k], [0.0] * NX if k == 0 else x_lb, [0.0] * NX if k == 0 else x_ub, self._ix)
            add_var(U[k], u_lb, u_ub, self._iu)
            if n_soft:
                add_var(S[k], [0.0] * n_soft, [inf] * n_soft, None)
            x_next = F(X[k], U[k])
            if multiple:
                add_rows([X[k + 1] - x_next], [0.0] * NX, [0.0] * NX)
            else:
                X.append(x_next)
                add_rows([x_next[3]], [e.v_min_mps], [self.v_max_mps])
                if hard_y:
                    self._iy.append(len(lbg))
                    add_rows([x_next[1]], [-y_max], [y_max])
            rows = self._safety(x_next, k + 1, p_obs, S[k] if n_soft else None, y_max)
            if self.road == "soft":  # its two road rows close the stage's rows
                self._iy.append(len(lbg) + len(rows[0]) - 2)
            add_rows(*rows)
        if multiple:
            add_var(X[N], x_lb, x_ub, self._ix)

        cost = 0
        for k in range(N):
            dx = X[k] - p_goal
            du = U[k] - (p_u0 if k == 0 else U[k - 1])
            cost += ca.bilin(Qx, dx, dx) + ca.bilin(Qu, U[k], U[k]) + ca.bilin(Qdu, du, du)
            if self.references:
                cost += ca.dot(p_qref, (X[k] - p_ref) ** 2)
            if n_soft:
                cost += cfg.safety.soft_weight * ca.sumsqr(S[k]) + cfg.safety.soft_l1_weight * ca.sum1(S[k])
        dN = X[N] - p_goal
        cost += ca.bilin(Qx, dN, dN)

        self._lbw, self._ubw = np.array(lbw, dtype=float), np.array(ubw, dtype=float)
        self._lbg, self._ubg = np.array(lbg, dtype=float), np.array(ubg, dtype=float)
        wv, pv, gv = ca.vertcat(*w), ca.vertcat(*params), ca.vertcat(*g)
        self._nw = int(wv.numel())
        if pre.backend == "fatrop" and multiple:
            plugin = "fatrop"
            opts = {"print_time": False, "structure_detection": "auto", "expand": True,
                    "equality": [bool(lo == hi) for lo, hi in zip(lbg, ubg)],
                    "fatrop.print_level": 0, "fatrop.tol": pre.tol, "fatrop.max_iter": pre.max_iter,
                    "fatrop.mu_init": pre.mu_init}
        else:
            plugin = "ipopt"
            opts = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": pre.tol,
                    "ipopt.max_iter": pre.max_iter, "ipopt.mu_init": pre.mu_init}
            if cfg.max_wall_time_s > 0:
                opts["ipopt.max_wall_time"] = cfg.max_wall_time_s
            opts.update(_parse_options(cfg.ipopt_extra))
        self.plugin = plugin
        x, u = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
        xn = F(x, u)  # the model step with the speed kept in its bounds, so a roll-out is feasible
        F_clip = ca.Function("F_clip", [x, u], [ca.vertcat(xn[:3], ca.fmin(ca.fmax(xn[3], e.v_min_mps),
                                                                            self.v_max_mps))])
        oracle = ca.Function("nlp", [wv, pv], [cost / p_scale, gv], ["x", "p"], ["f", "g"])
        self._solver = Solver(f"mpc_{self.variant}", plugin, oracle, opts, self._compile_mode())
        self._f = {"traj": ca.Function("traj", [wv, pv], [ca.horzcat(*X).T, ca.horzcat(*U).T]),
                   "cost": ca.Function("cost", [wv, pv], [cost]), "F": F, "F_clip": F_clip,
                   "roll": F.mapaccum("roll", N), "roll_clip": F_clip.mapaccum("roll_clip", N),
                   "cold": self._cold_law(F_clip)}

    def _cold_law(self, F_clip: ca.Function) -> ca.Function:
        """cold(x0, target) -> (N, 2) controls of a start that needs no previous plan, one SX graph.

        Ours: track ``target`` (the weight-blended goal and reference state) with a proportional speed
        and heading law, so the start already reflects z. Hard/Soft-MPC: brake to a stop steering
        slightly left, which keeps clear of what lies ahead and breaks the symmetry of an obstacle
        dead ahead.
        """
        e, N = self.cfg.ego, self.N
        x0, target = ca.SX.sym("x0", NX), ca.SX.sym("target", NX)
        if not self.references:
            return ca.Function("cold", [x0, target], [ca.repmat(ca.DM([_brake_start(e)]), N, 1)])
        x = ca.SX.sym("x", NX)
        a = ca.fmin(ca.fmax(target[3] - x[3], e.a_min_mps2), e.a_max_mps2)  # 1/s gain on the speed error
        heading = ca.atan2(target[1] - x[1], 1.5 * ca.fmax(x[3], 1.0))  # aim 1.5 s ahead at the target y
        delta = ca.fmin(ca.fmax(0.5 * (heading - x[2]), -e.delta_max_rad), e.delta_max_rad)
        u = ca.vertcat(a, delta)
        law = ca.Function("law", [x, target], [F_clip(x, u), u]).mapaccum("laws", N)
        _, U = law(x0, ca.repmat(target, 1, N))
        return ca.Function("cold", [x0, target], [U.T])

    def _safety(self, xk, k: int, p_obs, sk, y_max: float):
        """Rows of g for stage k: obstacle clearance (hard: >= 0; soft: + slack >= 0) and soft road bounds."""
        if self.obstacles == "none" and self.road != "soft":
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
                # clearance in units of the ellipse's semi-axes (>= 0 outside): the same feasible set as
                # the squared form, with bounded gradients; an unused slot is the constant row 1 >= 0
                dist = ca.sqrt(((cx - ox) / p_obs[4, i]) ** 2 + ((cy - oy) / p_obs[5, i]) ** 2 + 1e-9)
                h = p_obs[6, i] * (dist - 1.0) + (1.0 - p_obs[6, i])
                rows.append(h + sk[i] if self.obstacles == "soft" else h)
                lo.append(0.0)
                hi.append(np.inf)
        if self.road == "soft":  # soft road boundary |y| <= y_max + s
            rows += [y_max + sk[self.M] - xk[1], y_max + sk[self.M] + xk[1]]
            lo += [0.0, 0.0]
            hi += [np.inf, np.inf]
        return rows, lo, hi

    # ------------------------------------------------------------------------------ solve

    def slots(self, cfg: MPCConfig) -> int:
        """How many obstacles the problem keeps clear of (0 without clearance)."""
        return cfg.safety.max_obstacles if self.obstacles != "none" else 0

    def _compile_mode(self) -> str:
        """``mpc.compile`` for the fast preset's fatrop problem; every other preset is interpreted."""
        return self.cfg.compile if self.pre.backend == "fatrop" and self.pre.shooting == "multiple" else "off"

    def reset(self) -> None:
        """Forget the warm start (call at the start of an episode); swap in the compiled solver once it is
        cached (it computes the same bits)."""
        self._warm_u = None
        self._solver.refresh()
        if self._call["solver"].f is not self._solver.current:
            self._call["solver"] = Bound(self._solver.current)

    def _check(self, name: str, arr, n: int) -> np.ndarray:
        a = np.asarray(arr, dtype=float).reshape(-1)
        if a.shape != (n,) or not np.all(np.isfinite(a)):
            raise MPCInputError(f"{name} must be {n} finite numbers, got {arr!r}")
        return a

    def _obstacle_params(self, x0: np.ndarray, obstacles: np.ndarray | None) -> np.ndarray:
        """(7, M) block: nearest M obstacles (by |dx|) as x-relative position, velocity, ellipse axes, in use."""
        out = np.zeros((7, self.M))
        out[4:6] = 1.0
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
            a_m = math.sqrt(2) * length / 2 + r_ego + sc.margin_m  # semi-axes of the clearance ellipse
            b_m = math.sqrt(2) * width / 2 + r_ego + sc.margin_m
            out[:, j] = [dx[i], y, v * math.cos(psi), v * math.sin(psi), a_m, b_m, 1.0]
        return out

    def _cold_controls(self, x0r: np.ndarray, x_goal: np.ndarray, ref: np.ndarray, qr: np.ndarray) -> np.ndarray:
        """(N, 2) controls of the cold start (:meth:`_cold_law`) towards the blend of goal and reference."""
        qx = np.asarray(self.cfg.q_x, dtype=float)
        return self._call["cold"](x0r, (qx * x_goal + qr * ref) / np.maximum(qx + qr, 1e-9))[0]

    def model_step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """One model step, speed kept inside its bounds (so a roll-out is feasible)."""
        return self._call["F_clip"](x, u)[0]

    def _guess(self, x0r: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Decision vector of the roll-out of controls U from x0r (slacks zero)."""
        w0 = np.zeros(self._nw)
        w0[self._u_at] = U.reshape(-1)
        if self._ix:
            w0[self._x_at] = self._rollout(x0r, U, clip_speed=True).reshape(-1)
        return w0

    def _starts(self, x0r, p, x_goal_r, ref, qr) -> list[tuple[float, np.ndarray]]:
        """(objective, initial guess) pairs in the order they are tried: the shifted previous plan and the
        cold start, the cheaper first for ours (and for the guarded problem, Hard/Soft-MPC's braking start
        too); Hard/Soft-MPC try the previous plan first (their objective ignores the clearance it keeps)."""
        guesses = [self._guess(x0r, self._cold_controls(x0r, x_goal_r, ref, qr))]
        if self.references and self.obstacles != "none":  # guarded: ours' start may head into an obstacle
            e = self.cfg.ego  # then Hard/Soft-MPC's (brake, steering slightly left) is tried as well
            guesses.append(self._guess(x0r, np.tile(_brake_start(e), (self.N, 1))))
        if self._warm_u is not None and self.pre.warm_start:
            guesses.insert(0, self._guess(x0r, np.vstack([self._warm_u[1:], self._warm_u[-1:]])))
        starts = [(self._call["cost"](w0, p)[0], w0) for w0 in guesses]
        return sorted(starts, key=lambda s: s[0]) if self.references else starts

    def _road_bounds(self, bounds: np.ndarray, lbw: np.ndarray, ubw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Local road bounds: ``bounds`` (N, 2) the road's (right, left) boundary y at stages 1..N [m], written
        into the variable bounds ``lbw``, ``ubw`` (multiple-shooting hard) or into the road rows' bounds
        (single-shooting hard; soft: ``y_max + s - y >= y_max - y_hi``, ``y_max + s + y >= y_max + y_lo``, so
        a constant half-width gives the unchanged problem); the rows' (lbg, ubg) to solve with."""
        b = np.asarray(bounds, dtype=float).reshape(self.N, 2)
        margin = self.cfg.ego.width_m / 2 + self.cfg.safety.boundary_margin_m
        lo, hi = b[:, 0] + margin, b[:, 1] - margin
        lbg, ubg = self._lbg.copy(), self._ubg.copy()
        iy = np.array(self._iy, dtype=int)
        if self.road == "hard" and self._ix:  # y of x_1 .. x_N
            at = np.array(self._ix[1:], dtype=int) + 1
            lbw[at], ubw[at] = lo, hi
        elif self.road == "hard":
            lbg[iy], ubg[iy] = lo, hi
        elif self.road == "soft":
            y_max = self.half_width_m - margin
            lbg[iy], lbg[iy + 1] = y_max - hi, y_max + lo
        return lbg, ubg

    def _solve(self, x0, u_prev, x_goal, x_ref=None, q_ref=None, obstacles=None, clipped=False,
               road_bounds=None) -> MPCSolution:
        e = self.cfg.ego
        x0 = self._check("x0", x0, NX)
        u_prev = self._check("u_prev", u_prev, NU)
        x_goal = self._check("x_goal", x_goal, NX)
        v_meas = x0[3]
        x0 = x0.copy()
        x0[3] = min(max(x0[3], e.v_min_mps), self.v_max_mps)  # a measured speed past the bounds stays feasible
        clipped = clipped or x0[3] != v_meas
        u_prev = np.clip(u_prev, [e.a_min_mps2, -e.delta_max_rad], [e.a_max_mps2, e.delta_max_rad])
        shift = np.array([x0[0], 0.0, 0.0, 0.0])
        x0r = x0 - shift
        ref = np.zeros(NX) if x_ref is None else x_ref - shift
        qr = np.zeros(NX) if q_ref is None else q_ref
        p = np.concatenate([x0r, u_prev, x_goal - shift, ref, qr, self._obstacle_params(x0, obstacles).T.reshape(-1),
                            [1.0]])
        lbw, ubw = self._lbw.copy(), self._ubw.copy()
        if self._ix:  # multiple shooting: x_0 is fixed by its bounds
            lbw[self._ix[0]:self._ix[0] + NX] = x0r
            ubw[self._ix[0]:self._ix[0] + NX] = x0r
        lbg, ubg = (self._lbg, self._ubg) if road_bounds is None else self._road_bounds(road_bounds, lbw, ubw)
        starts = self._starts(x0r, p, x_goal - shift, ref, qr)
        solver = self._call["solver"]
        iterations, dt, status, n = 0, 0.0, "", 0
        best: tuple[float, np.ndarray] | None = None  # (cost, w) of the best converged start
        for cost0, w0 in starts:
            if best is not None and not self.cfg.all_starts:
                break
            n += 1
            if self.pre.scaled:
                p[-1] = max(1.0, cost0) / _SCALED_START_COST
            t0 = time.perf_counter()
            w = solver(w0, p, lbw, ubw, lbg, ubg, 0.0, 0.0)[0]
            dt += time.perf_counter() - t0
            stats = solver.stats()
            iterations += int(stats.get("iter_count", 0))
            if converged(stats) and bool(np.all(np.isfinite(w))):
                cost = self._call["cost"](w, p)[0]
                if best is None or cost < best[0]:
                    best = (cost, w)
            elif best is None:
                status = f"{self.plugin}: {stats.get('return_status', 'failed')}"
        ok = best is not None
        if ok:
            cost, w = best
            X, U = self._call["traj"](w, p)
            X = X + shift
        else:
            cost, X, U = np.nan, np.full((self.N + 1, NX), np.nan), np.full((self.N, NU), np.nan)
        self._warm_u = U.copy() if ok else None
        status = "Solve_Succeeded" if ok else status
        return MPCSolution(u=U, x=X, cost=cost, success=ok, status=status, iterations=iterations,
                           solve_time_s=dt, starts=n,
                           x_ref=None if x_ref is None else np.asarray(x_ref, dtype=float).copy(),
                           q_ref=None if q_ref is None else np.asarray(q_ref, dtype=float).copy(),
                           inputs_clipped=clipped)

    def _rollout(self, x0: np.ndarray, U: np.ndarray, clip_speed: bool = False) -> np.ndarray:
        """(N+1, 4) states of the control sequence U from x0 under the MPC's own model."""
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        return np.vstack([x0, self._call["roll_clip" if clip_speed else "roll"](x0, np.asarray(U, dtype=float).T)[0].T])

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

    def solve(self, x0, u_prev, x_goal, z, obstacles=None) -> MPCSolution:
        """Plan from frenet state x0 given the previous control, the goal state and raw z (Table II order);
        ``obstacles`` (K, 6) only for a problem that keeps clear of them (:class:`GuardedMPC`)."""
        x0 = self._check("x0", x0, NX)
        if obstacles is not None and self.obstacles == "none":
            raise MPCInputError(f"{type(self).__name__} keeps no clearance: obstacles are for a GuardedMPC")
        x_ref, q_ref, clipped = decode_z(z, x0, self.cfg)
        return self._solve(x0, u_prev, x_goal, x_ref, q_ref, obstacles=obstacles, clipped=clipped)


class HardMPC(_Planner):
    """Hard-MPC (mpc_org): hard clearance to constant-velocity predictions of oracle participants and
    hard road bounds |y| <= half width - ego half width - margin."""

    variant, references, obstacles, road = "hard", False, "hard", "hard"

    def solve(self, x0, u_prev, x_goal, obstacles, road_bounds=None) -> MPCSolution:
        """Plan from x0 around ``obstacles`` (K, 6): x, y, psi, v, length, width in the centerline frame;
        ``road_bounds`` (N, 2): the road's (right, left) boundary y at each stage [m] where it is not the
        constant half-width the problem was built with (an open road whose lanes begin or end)."""
        return self._solve(x0, u_prev, x_goal, obstacles=obstacles, road_bounds=road_bounds)


class SoftMPC(HardMPC):
    """Soft-MPC: Hard-MPC's constraints as slacks with quadratic + linear penalties in the cost."""

    variant, obstacles, road = "soft", "soft", "soft"


class GuardedMPC(ReferenceMPC):
    """Ours' problem with Soft-MPC's clearance kept to obstacles the caller supplies (``ours-plus``: the
    lidar's, ``sim.perception``), predicted at constant velocity: the learned reference chooses the
    manoeuvre, the penalised slacks keep it clear; no road bound (as ours). ``solve(x0, u_prev, x_goal, z,
    obstacles)``."""

    variant, obstacles = "guarded", "soft"

    def slots(self, cfg: MPCConfig) -> int:
        """``mpc.perceived_obstacles``: the lidar rarely shows more than two cars within its 50 m."""
        return cfg.perceived_obstacles


def _brake_start(e) -> list[float]:
    """Hard/Soft-MPC's cold-start control (a [m/s^2], delta [rad]): half the braking, slightly left."""
    return [e.a_min_mps2 / 2, 0.02]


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
