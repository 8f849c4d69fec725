"""Training throughput: env steps/s and SAC updates/s of the training loop's collection with 1 and 2
worker processes (one SUMO each), learning off, learning after each step (serial) and learning while
the workers step (overlapped, as ``train`` does).

Uniformly random actions (SAC's exploration phase) for ours (every env step solves the MPC) and
Vanilla-RL; the learner does the recipe's ``sac.updates_per_round / sac.update_every`` gradient steps
per env step on a pre-filled buffer, with ``--threads`` torch threads (default: ``train.threads``).
Prints the median and p5 over repeats, and where a step's time goes: its wall time per worker against
the mean MPC solve and ``env.step()`` times of the same steps (the platform's own share is the rest).
Run: ``.venv/bin/python benchmarks/collection.py [--steps 400] [--repeats 3] [--threads 1] [--methods ours]
[--workers 1]``.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import torch

from latent_mpc.config import TrainConfig, make_config
from latent_mpc.harness.train import Collector, EnvFactory, new_agent, probe_spaces


def rates(method: str, workers: int, steps: int, mode: str, seed: int) -> tuple[float, ...]:
    """(env steps/s, updates/s, ms per env step, its mean MPC solve ms, its mean env.step() ms, % of its MPC
    solves converged) of ``steps`` env steps; mode: 'collect' | 'serial' | 'overlap'."""
    cfg = make_config({"train.method": method, "train.workers": workers}, train=True)
    spaces = probe_spaces(EnvFactory(cfg))
    agent = new_agent(cfg, spaces, seed)  # as train() builds it
    low, high, dim, obs_range = spaces.low, spaces.high, spaces.obs_dim, spaces.obs_range
    rng = np.random.default_rng(seed)
    n0 = 2000
    agent.store(rng.uniform(*obs_range, size=(n0, dim)), rng.uniform(low, high, size=(n0, len(low))),
                rng.normal(size=n0), rng.uniform(*obs_range, size=(n0, dim)), rng.random(n0) < 0.02)
    agent.update(5)
    col = Collector(cfg, EnvFactory(cfg), seed, 0)
    col.start()
    random = lambda obs: rng.uniform(low, high, size=(len(obs), len(low)))  # noqa: E731
    ups = 0.0 if mode == "collect" else cfg.sac.updates_per_round / cfg.sac.update_every
    n, done_updates, t0 = 0, 0, time.perf_counter()
    try:
        while n < steps:
            owed = math.floor(n * ups) - done_updates
            col.send(random)
            if mode == "overlap" and owed > 0:
                agent.update(owed)
                done_updates += owed
            out = col.receive()
            if mode == "serial" and owed > 0:
                agent.update(owed)
                done_updates += owed
            n += workers if out is not None else 0
        dt = time.perf_counter() - t0
    finally:
        col.close()
    tot = col.totals  # the steps received (the first reset's are not steps)
    per_step = 1e3 / tot["steps"]
    converged = 100 * tot["converged"] / tot["solves"] if tot["solves"] else np.nan
    return (n / dt, done_updates / dt, 1e3 * dt * workers / n, tot["solve_s"] * per_step, tot["env_step_s"] * per_step,
            converged)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", type=int, default=TrainConfig().threads)
    ap.add_argument("--methods", default="ours,vanilla-rl", help="comma-separated")
    ap.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    print(f"{args.repeats} repeats x {args.steps} env steps, torch threads {args.threads}")
    print("| method | workers | learning | env steps/s (median, p5) | updates/s | vs serial | ms a step per worker | "
          "MPC solve ms | env.step() ms | step / (solve + env.step) | converged % |\n|---|---|---|---|---|---|---|---|---|---|---|")
    for method in args.methods.split(","):
        for w in (int(n) for n in args.workers.split(",")):
            serial = None
            for mode in ("collect", "serial", "overlap"):
                r = np.array([rates(method, w, args.steps, mode, k) for k in range(args.repeats)])
                med = float(np.median(r[:, 0]))
                serial = med if mode == "serial" else serial
                rel = f"{med / serial:.2f}x" if mode == "overlap" else ("1" if mode == "serial" else "-")
                step, solve, env = (float(np.mean(r[:, i])) for i in (2, 3, 4))
                print(f"| {method} | {w} | {mode} | {med:.1f}, {np.percentile(r[:, 0], 5):.1f} | "
                      f"{np.median(r[:, 1]):.1f} | {rel} | {step:.2f} | {solve:.2f} | {env:.2f} | "
                      f"{step / (solve + env):.2f} | {np.mean(r[:, 5]):.2f} |", flush=True)


if __name__ == "__main__":
    main()
