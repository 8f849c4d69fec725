"""Environment steps/s without any MPC (full traffic: 9 participants, lidar on), and lidar scan time.

Prints median and p95 over repeats. Run: ``.venv/bin/python benchmarks/env_steps.py [--repeats R]``.
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np

warnings.filterwarnings("ignore", message=".*pyarrow.*")

from latent_mpc.config import EnvConfig  # noqa: E402
from latent_mpc.sim import RingRoadEnv  # noqa: E402
from latent_mpc.sim.controllers import KeepLane  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--steps", type=int, default=2000)
    args = ap.parse_args()
    env = RingRoadEnv(EnvConfig())
    ctl = KeepLane(env.road, env.cfg.ego, env.cfg.lidar)
    rates, scans, sumo = [], [], []
    obs, info = env.reset(seed=0)
    for rep in range(args.repeats):
        n, t0 = 0, time.perf_counter()
        while n < args.steps:
            obs, _, term, trunc, info = env.step(ctl(obs, info))
            n += 1
            if term or trunc:
                obs, info = env.reset(seed=rep * 1000 + n)
                ctl.reset()
        rates.append(n / (time.perf_counter() - t0))
        boxes = np.column_stack([info["oracle"][:, 3:6], info["oracle"][:, 7:9]])
        X, Y, yaw, _ = info["ego_global"]
        for _ in range(200):
            t = time.perf_counter()
            env.lidar.scan(X, Y, yaw, boxes)
            scans.append(time.perf_counter() - t)
        for _ in range(200):
            t = time.perf_counter()
            env.sim.move_ego(X, Y, yaw, env.cfg.ego.length_m)
            env.sim.step()
            sumo.append(time.perf_counter() - t)
        env.state[:2] = [X, Y]  # the ego stayed where it was: keep the env's state consistent
        obs, info = env.reset(seed=rep)
        ctl.reset()
    env.close()
    r = np.array(rates)
    print(f"env steps/s (keep-lane, full traffic, lidar 73 beams): median {np.median(r):.0f}, "
          f"p5 {np.percentile(r, 5):.0f} over {args.repeats} x {args.steps} steps")
    print(f"lidar scan: median {np.median(scans) * 1e6:.0f} us, p95 {np.percentile(scans, 95) * 1e6:.0f} us")
    print(f"SUMO moveToXY + simulationStep alone: median {np.median(sumo) * 1e6:.0f} us, "
          f"p95 {np.percentile(sumo, 95) * 1e6:.0f} us  (= {1 / np.median(sumo):.0f} steps/s ceiling)")


if __name__ == "__main__":
    main()
