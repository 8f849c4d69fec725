"""``RingRoadEnv.step()`` against SUMO's floor, measured in the same run on the same simulation.

Floor: what every environment of this kind pays per step -- libsumo ``moveToXY`` of the ego,
``simulationStep`` and reading the subscriptions. Env: the time inside ``RingRoadEnv.step()``
(full traffic, lidar on, the keep-lane controller driving; the controller's own time excluded),
with the participants' oracle built (as Hard/Soft-MPC and the episode logs use it) and without
(as training ours and Vanilla-RL use it). Each repeat times a block of env steps and then a block
of floor steps from the same state; medians and p95 of the per-repeat rates and their ratio.

Run: ``.venv/bin/python benchmarks/env_steps.py [--repeats 7] [--steps 1500]``.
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


def env_rate(env: RingRoadEnv, ctl: KeepLane, steps: int, seed: int) -> tuple[float, list[float]]:
    """Steps/s inside env.step() over ``steps`` steps (resets not timed), and the lidar scan times."""
    obs, info = env.reset(seed=seed)
    ctl.reset()
    busy, n = 0.0, 0
    while n < steps:
        a = ctl(obs, info)
        t = time.perf_counter()
        obs, _, term, trunc, info = env.step(a)
        busy += time.perf_counter() - t
        n += 1
        if term or trunc:
            obs, info = env.reset(seed=seed + n)
            ctl.reset()
    boxes = np.column_stack([info["oracle"][:, 3:6], info["oracle"][:, 7:9]]) if "oracle" in info else None
    scans = []
    if boxes is not None:
        X, Y, yaw, _ = info["ego_global"]
        for _ in range(200):
            t = time.perf_counter()
            env.lidar.scan(X, Y, yaw, boxes)
            scans.append(time.perf_counter() - t)
    return n / busy, scans


def floor_rate(env: RingRoadEnv, steps: int, seed: int) -> float:
    """Steps/s of moveToXY (ego held in place) + simulationStep + reading the subscriptions."""
    env.reset(seed=seed)
    X, Y, yaw, _ = env.state
    t = time.perf_counter()
    for _ in range(steps):
        env.sim.move_ego(X, Y, yaw, env.cfg.ego.length_m)
        env.sim.step()
        env.sim.read()
    return steps / (time.perf_counter() - t)


def breakdown(env: RingRoadEnv, ctl: KeepLane, steps: int) -> dict[str, float]:
    """Mean time per env step [us] inside the main parts of ``env.step()`` (wrapped timers; no oracle)."""
    import latent_mpc.sim.env as E

    spent: dict[str, float] = {}

    def timed(name, fn):
        def wrapper(*a, **k):
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[name] = spent.get(name, 0.0) + time.perf_counter() - t
        return wrapper

    sim = env.sim
    patches = [(sim, "move_ego", "SUMO moveToXY"), (sim, "step", "SUMO simulationStep"),
               (sim, "read", "SUMO subscriptions"), (sim, "ego_collisions", "SUMO getCollisions"),
               (env.lidar, "scan", "lidar scan"), (E, "to_frenet", "centerline projection (ego)"),
               (E, "box_corners", "box corners"), (E, "boxes_overlap", "collision test (SAT)"),
               (E.SumoSim, "poses", "participant poses from SUMO"), (E, "bicycle_step", "bicycle model"),
               (E, "effective_control", "f_c and actuators")]
    saved = [(obj, attr, getattr(obj, attr)) for obj, attr, _ in patches]
    for obj, attr, name in patches:
        setattr(obj, attr, timed(name, getattr(obj, attr)))
    env.oracle = False
    try:
        obs, info = env.reset(seed=7)
        ctl.reset()
        spent.clear()
        total = 0.0
        for k in range(steps):
            a = ctl(obs, info)
            t = time.perf_counter()
            obs, _, term, trunc, info = env.step(a)
            total += time.perf_counter() - t
            if term or trunc:  # a reset calls some of the same parts: keep its time out
                before = dict(spent)
                obs, info = env.reset(seed=8 + k)
                ctl.reset()
                spent.clear()
                spent.update(before)
    finally:
        for obj, attr, fn in saved:
            setattr(obj, attr, fn)
        env.oracle = True
    out = {k: 1e6 * v / steps for k, v in spent.items()}
    out["everything else (numpy glue, rewards, info dict)"] = 1e6 * total / steps - sum(out.values())
    out["env.step() in all"] = 1e6 * total / steps
    return out


def stats(x: list[float]) -> str:
    return f"median {np.median(x):,.0f}, p95 {np.percentile(x, 95):,.0f}, p5 {np.percentile(x, 5):,.0f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--steps", type=int, default=1500)
    ap.add_argument("--breakdown", action="store_true", help="also time the parts of env.step()")
    args = ap.parse_args()
    env = RingRoadEnv(EnvConfig())
    ctl = KeepLane(env.road, env.cfg.ego, env.cfg.lidar)
    with_oracle, without, floor, scans = [], [], [], []
    try:
        for rep in range(args.repeats):
            env.oracle = True
            r, s = env_rate(env, ctl, args.steps, 1000 * rep)
            with_oracle.append(r)
            scans += s
            env.oracle = False
            without.append(env_rate(env, ctl, args.steps, 1000 * rep)[0])
            env.oracle = True
            floor.append(floor_rate(env, args.steps // 2, 1000 * rep))
    finally:
        env.close()
    f = np.array(floor)
    print(f"{args.repeats} repeats x {args.steps} steps, full traffic (9 participants), lidar 73 beams")
    print("| what | steps/s | ratio to the floor (median of per-repeat ratios) |\n|---|---|---|")
    print(f"| SUMO floor: moveToXY + simulationStep + subscriptions | {stats(floor)} | 1 |")
    for name, r in (("env.step(), oracle built (Hard/Soft-MPC, logs)", with_oracle),
                    ("env.step(), no oracle (training ours / Vanilla-RL)", without)):
        ratio = np.array(r) / f
        print(f"| {name} | {stats(r)} | {np.median(ratio):.2f}x (p5 {np.percentile(ratio, 5):.2f}x) |")
    print(f"lidar scan: median {np.median(scans) * 1e6:.0f} us, p95 {np.percentile(scans, 95) * 1e6:.0f} us")
    if args.breakdown:
        env = RingRoadEnv(EnvConfig())
        try:
            parts = breakdown(env, KeepLane(env.road, env.cfg.ego, env.cfg.lidar), args.steps)
        finally:
            env.close()
        print("| part of env.step() (no oracle; timers add ~1 us each) | us per step |\n|---|---|")
        for name, us in parts.items():
            print(f"| {name} | {us:.0f} |")


if __name__ == "__main__":
    main()
