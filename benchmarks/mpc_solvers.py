"""MPC solve times: paper set-up vs fast vs authors, and Hard/Soft-MPC, measured in one run.

Closed loop: the state is stepped by the bicycle model under each solver's own first control while
z changes every few steps. Random: independent problems (cold for 'paper', warm chain for others).
Prints median, p95, mean iterations, success rate, cost agreement with 'paper' and the speed-up.
Run: ``.venv/bin/python benchmarks/mpc_solvers.py [--steps 200]``.
"""

from __future__ import annotations

import argparse

import numpy as np

from latent_mpc.config import MPCConfig
from latent_mpc.control import HardMPC, ReferenceMPC, SoftMPC
from latent_mpc.sim.vehicle import bicycle_step

GOAL_M = 275.0


def z_sequence(rng: np.random.Generator, n: int, hold: int) -> list[np.ndarray]:
    """Piecewise-constant random decision vectors inside Table II (a policy changes z over time)."""
    zs = []
    for k in range(n):
        if k % hold == 0:
            z = np.r_[rng.uniform(-10, 20), rng.uniform(-5, 5), rng.uniform(-0.3, 0.3), rng.uniform(0, 12),
                      rng.uniform(0, 5, 4)]
        zs.append(z)
    return zs


def closed_loop(solver: str, zs: list[np.ndarray], paper: ReferenceMPC) -> dict:
    """Run one solver in closed loop; at every step also solve the same problem with 'paper' for cost."""
    m = ReferenceMPC(MPCConfig(solver=solver))
    x, u = np.array([0.0, 0.0, 0.0, 2.0]), np.zeros(2)
    goal = np.array([GOAL_M, 0.0, 0.0, 10.0])
    t, it, ok, rel = [], [], [], []
    for z in zs:
        s = m.solve(x, u, goal, z)
        t.append(s.solve_time_s)
        it.append(s.iterations)
        ok.append(s.success)
        if solver != "paper" and solver != "authors":
            r = paper.solve(x, u, goal, z)
            if r.success and s.success:
                rel.append(abs(s.cost - r.cost) / abs(r.cost))
        u = s.u[0] if s.success else np.array([-4.0, 0.0])
        x = bicycle_step(x, u, m.cfg.ego, m.cfg.dt_s)
        goal[0] = max(goal[0], x[0] + 50.0)
    return {"t": np.array(t), "it": np.array(it), "ok": np.array(ok), "rel": np.array(rel)}


def safety_loop(cls, solver: str, steps: int, rng: np.random.Generator) -> dict:
    """Hard/Soft-MPC closed loop among 4 cars at constant speed (oracle, constant-velocity prediction)."""
    m = cls(MPCConfig(solver=solver))
    obs = np.array([[25.0, 0.3, 0.0, 4.0, 4.69, 1.85], [45.0, 3.5, 0.0, 5.0, 4.69, 1.85],
                    [60.0, -3.5, 0.0, 6.0, 4.69, 1.85], [90.0, 0.0, 0.0, 5.0, 4.69, 1.85]])
    x, u = np.array([0.0, 0.0, 0.0, 6.0]), np.zeros(2)
    goal = np.array([GOAL_M, 0.0, 0.0, 10.0])
    t, it, ok = [], [], []
    for _ in range(steps):
        s = m.solve(x, u, goal, obs)
        t.append(s.solve_time_s)
        it.append(s.iterations)
        ok.append(s.success)
        u = s.u[0] if s.success else np.array([-4.0, 0.0])
        x = bicycle_step(x, u, m.cfg.ego, m.cfg.dt_s)
        obs[:, 0] += obs[:, 3] * m.cfg.dt_s
    return {"t": np.array(t), "it": np.array(it), "ok": np.array(ok), "rel": np.array([])}


def wall_budget(budget_s: float, n: int, rng: np.random.Generator) -> str:
    """How long cold solves really take under IPOPT's max_wall_time (checked between iterations only)."""
    m = ReferenceMPC(MPCConfig(solver="fast", warm_start=False, max_wall_time_s=budget_s))
    low, high = (np.array(b) for b in MPCConfig().ranges.low_high())
    t, hit = [], 0
    for _ in range(n):
        s = m.solve(np.array([0.0, 0.0, 0.0, 5.0]), np.zeros(2), np.array([GOAL_M, 0, 0, 10.0]),
                    rng.uniform(low, high))
        t.append(s.solve_time_s)
        hit += "WallTime" in s.status
    t = np.array(t) * 1e3
    return (f"| {budget_s * 1e3:.0f} ms budget | {np.median(t):.1f} | {np.percentile(t, 95):.1f} | {t.max():.1f} | "
            f"{hit}/{n} |")


def row(name: str, r: dict, base_median: float | None) -> str:
    med, p95 = np.median(r["t"]) * 1e3, np.percentile(r["t"], 95) * 1e3
    rel = f"{r['rel'].max():.1e}" if len(r["rel"]) else "-"
    speed = f"{base_median / med:.1f}x" if base_median else "-"
    return (f"| {name:<22} | {len(r['t']):>5} | {med:8.2f} | {p95:8.2f} | {r['it'].mean():6.1f} | "
            f"{100 * r['ok'].mean():5.1f} | {rel:>8} | {speed:>7} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=200, help="closed-loop steps per reference solver")
    ap.add_argument("--hold", type=int, default=5, help="steps each random z is held")
    ap.add_argument("--safety-steps", type=int, default=60, help="closed-loop steps for Hard/Soft-MPC (fast)")
    ap.add_argument("--safety-paper-steps", type=int, default=5, help="Hard/Soft-MPC paper set-up steps (slow)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    zs = z_sequence(rng, args.steps, args.hold)
    paper = ReferenceMPC(MPCConfig(solver="paper"))
    res = {s: closed_loop(s, zs, paper) for s in ("paper", "fast", "authors")}
    base = float(np.median(res["paper"]["t"]) * 1e3)
    print("| solver                 | solves | median ms | p95 ms | iters | ok % | cost rel | speed-up |")
    print("|---|---|---|---|---|---|---|---|")
    for s in ("paper", "fast", "authors"):
        print(row(f"ours/{s}", res[s], base))
    for cls in (HardMPC, SoftMPC):
        rp = safety_loop(cls, "paper", args.safety_paper_steps, rng)
        rf = safety_loop(cls, "fast", args.safety_steps, rng)
        bp = float(np.median(rp["t"]) * 1e3)
        print(row(f"{cls.__name__}/paper", rp, None))
        print(row(f"{cls.__name__}/fast", rf, bp))
    print("\nWall-time budget (cold solves of random z; IPOPT checks the clock between iterations):")
    print("| budget | median ms | p95 ms | max ms | stopped by budget |\n|---|---|---|---|---|")
    for b in (0.005, 0.02):
        print(wall_budget(b, 30, rng))


if __name__ == "__main__":
    main()
