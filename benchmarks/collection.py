"""Data-collection steps/s with 1 worker (env in this process) vs N worker processes (one SUMO each).

Uniformly random actions, as in SAC's exploration phase, for ours (every step solves the MPC) and for
vanilla-rl (no MPC). Prints median and p95 of steps/s over repeats and the parallel speed-up.
Run: ``.venv/bin/python benchmarks/collection.py [--steps 300] [--repeats 3] [--workers 2]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from latent_mpc.config import Config, replace_path
from latent_mpc.harness.train import _Collector, _EnvFactory


def rate(method: str, workers: int, steps: int, seed: int) -> float:
    cfg = replace_path(replace_path(Config(), "train.method", method), "train.workers", workers)
    col = _Collector(cfg, _EnvFactory(cfg), seed, 0)
    probe = col.env if col.env is not None else _EnvFactory(cfg)()
    low, high = probe.action_space.low, probe.action_space.high
    if col.env is None:
        probe.close()
    rng = np.random.default_rng(seed)
    if workers == 1:
        col.reset_single()
    else:
        col._start_vec()
    n, t0 = 0, time.perf_counter()
    while n < steps:
        if workers == 1 and col.obs is None:
            col.reset_single()
        out = col.step(rng.uniform(low, high, size=(workers, len(low))).astype(np.float32))
        n += workers if out is not None else 0
    dt = time.perf_counter() - t0
    col.close()
    if col.env is not None:
        col.env.close()
    return n / dt


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    print("| method | workers | median steps/s | p5 steps/s | speed-up |\n|---|---|---|---|---|")
    for method in ("ours", "vanilla-rl"):
        base = None
        for w in (1, args.workers):
            r = np.array([rate(method, w, args.steps, k) for k in range(args.repeats)])
            base = base or float(np.median(r))
            print(f"| {method} | {w} | {np.median(r):.1f} | {np.percentile(r, 5):.1f} | "
                  f"{np.median(r) / base:.2f}x |")


if __name__ == "__main__":
    main()
