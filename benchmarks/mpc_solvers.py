"""MPC solve times and convergence: every preset on the same problems, in one run.

Ours (ReferenceMPC) runs in closed loop (the model driven by each preset's own first control) under
the z regimes of ``latent_mpc.control.probe.z_sequence``: ``slow`` (z drifts by ~1 % of its range
per step from a lane-keeping z), ``jump`` (on 30 % of steps a fresh uniform draw from Table II, else
a ~5 % move, as a stochastic training policy does) and, for the default preset only, ``slow-any``
(the slow drift from a uniform draw of the whole box). At every step the same problem is also
solved by the ``paper`` preset (cold, IPOPT, tol 1e-6), which gives the speed-up and the cost gap
(preset - paper) / paper where both converge. Hard-/Soft-MPC run in closed loop among six
constant-speed cars (the paper preset for a few steps only: it is slow).

Prints per preset: median and p95 solve time, converged %, mean iterations and starts, cost gap
(share within +-0.1 %; share at most 0.1 % worse, since the problem is nonconvex and a warm-started
plan often keeps a better local optimum than a cold start finds; mean, max, min) and the speed-up
against ``paper`` measured in the same run. The default preset is measured compiled (``mpc.compile
wait``: the first run compiles each problem once, 15-150 s, into the cache), interpreted, and as it was
before issue 45 (interpreted, fatrop's mu_init 0.1).
Run: ``.venv/bin/python benchmarks/mpc_solvers.py [--steps 200] [--seeds 0,1]``.
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np

from latent_mpc.config import MPCConfig
from latent_mpc.control import HardMPC, ReferenceMPC, SoftMPC
from latent_mpc.control.probe import closed_loop, safety_loop, z_sequence

PRESETS = {  # name -> MPCConfig overrides; the problems of those marked * are also solved by 'paper'
    "fast (fatrop) *": {"solver": "fast", "backend": "fatrop", "compile": "wait"},
    "fast (fatrop), interpreted *": {"solver": "fast", "backend": "fatrop", "compile": "off"},
    "fast (fatrop), interpreted, mu_init 0.1 (before #45) *": {"solver": "fast", "backend": "fatrop",
                                                                "compile": "off", "mu_init": 0.1},
    "fast (fatrop), best of warm and cold start *": {"solver": "fast", "all_starts": True},
    "fast (ipopt) *": {"solver": "fast", "backend": "ipopt"},
    "fast (fatrop), cold start only": {"solver": "fast", "warm_start": False},
    "authors (RK4: another discretisation)": {"solver": "authors"},
}


def row(name: str, t: np.ndarray, it, ok, starts, gap=None, base_median_ms: float | None = None) -> str:
    med, p95 = np.median(t) * 1e3, np.percentile(t, 95) * 1e3
    if gap is not None and len(gap):
        g = (f"{100 * np.mean(np.abs(gap) <= 1e-3):.1f} | {100 * np.mean(gap <= 1e-3):.1f} | {100 * gap.mean():+.3f} | "
             f"{100 * gap.max():+.2f} | {100 * gap.min():+.2f}")
    else:
        g = "- | - | - | - | -"
    speed = f"{base_median_ms / med:.1f}x" if base_median_ms else "-"
    return (f"| {name} | {len(t)} | {med:.2f} | {p95:.2f} | {100 * np.mean(ok):.1f} | {np.mean(it):.1f} | "
            f"{np.mean(starts):.2f} | {g} | {speed} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=200, help="closed-loop steps per regime and seed")
    ap.add_argument("--seeds", default="0,1", help="comma-separated z-sequence seeds")
    ap.add_argument("--safety-steps", type=int, default=150, help="closed-loop steps for Hard/Soft-MPC (fast)")
    ap.add_argument("--safety-paper-steps", type=int, default=5, help="Hard/Soft-MPC paper preset steps (slow)")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    paper = ReferenceMPC(MPCConfig(solver="paper"))
    print("| preset | regime | solves | median ms | p95 ms | converged % | iters | starts | within 0.1 % of paper % | "
          "at most 0.1 % worse % | mean gap % | max gap % | min gap % | speed-up vs paper |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for regime in ("slow", "jump", "slow-any"):
        zs = [z_sequence(np.random.default_rng(s), args.steps, regime) for s in seeds]
        res = {}
        for name, kw in PRESETS.items():
            if regime == "slow-any" and name != "fast (fatrop) *":
                continue
            m = ReferenceMPC(dataclasses.replace(MPCConfig(), **kw))
            runs = [closed_loop(m, z, paper if name.endswith("*") else None) for z in zs]
            res[name] = {k: np.concatenate([r[k] for r in runs]) for k in runs[0]}
        pap = res["fast (fatrop) *"]  # paper's cold solves of the default preset's problems
        base = float(np.median(pap["t_paper"]) * 1e3)
        print(row(f"ours/paper | {regime}", pap["t_paper"], np.zeros(1), pap["ok_paper"], np.ones(1)))
        for name, r in res.items():
            print(row(f"ours/{name} | {regime}", r["t"], r["it"], r["ok"], r["starts"], r["gap"], base))
    for cls in (HardMPC, SoftMPC):
        rp = safety_loop(cls(MPCConfig(solver="paper")), args.safety_paper_steps)
        base = float(np.median(rp["t"]) * 1e3)
        print(row(f"{cls.__name__}/paper | cars", rp["t"], rp["it"], rp["ok"], rp["starts"]))
        for name in ("fast (fatrop) *", "fast (fatrop), interpreted *", "fast (fatrop), interpreted, mu_init 0.1 "
                     "(before #45) *", "fast (ipopt) *"):
            r = safety_loop(cls(dataclasses.replace(MPCConfig(), **PRESETS[name])), args.safety_steps)
            print(row(f"{cls.__name__}/{name.rstrip(' *')} | cars", r["t"], r["it"], r["ok"], r["starts"], None, base))


if __name__ == "__main__":
    main()
