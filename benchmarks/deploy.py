"""The exported controller against the platform's own ours (or ours-plus: ``--method``): equivalence, latency
on one core, and (with ``--trials``) the harness driving all of Table I's trials with it.

1. Exports the policy (default: the method's shipped ``policies/<method>.pt``).
2. Lockstep on ``--episodes`` Table I episodes (seeds 1000+): the platform's method drives and the export acts
   on every one of its observations (with the environment's double-precision state); per step the gap in z
   and in (a, delta). Then the export drives the same episodes itself in a process without torch, pinned to
   one core with onnxruntime on one thread: its ``act()`` and MPC solve times.
3. ``--trials N``: ``compare --methods <method>`` on Table I's first N trials with the policy file and with the
   export, same machine, trial by trial.

``python benchmarks/deploy.py [--method ours|ours-plus] [--episodes 20] [--trials 100] [--out DIR]``; prints
Markdown tables.
"""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from latent_mpc.cli import main as cli
from latent_mpc.config import make_config
from latent_mpc.harness.compare import default_policy
from latent_mpc.harness.deployed import lockstep


def equivalence(policy: Path, export: Path, episodes: int) -> pd.DataFrame:
    """One row per step of the lockstep episodes."""
    cfg = make_config({"env.traffic.mode": "simplified"})
    ranges = np.subtract(*reversed(cfg.mpc.ranges.low_high()))
    return pd.DataFrame([{"seed": s, "step": k, "dz_abs": float(np.max(np.abs(z - zd))),
                          "dz_rel": float(np.max(np.abs(z - zd) / ranges)), "du": float(np.max(np.abs(u - ud)))}
                         for s, k, z, u, zd, ud, _, _ in lockstep(cfg, policy, export,
                                                                   list(range(1000, 1000 + episodes)))])


LATENCY = """
import os, sys, time, json
os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, as a vehicle's controller would have
import numpy as np
from baselines.vanilla_rl import ControlGuard
from latent_mpc.config import make_config
from latent_mpc.harness.deployed import DeployedController, export_config
from latent_mpc.sim import RingRoadEnv
cfg = export_config(make_config({"env.traffic.mode": "simplified"}), sys.argv[1])
env = ControlGuard(RingRoadEnv(cfg.env))
ctl = DeployedController(sys.argv[1], env.unwrapped.road)
out = {"act": [], "solve": [], "converged": []}
for seed in range(1000, 1000 + int(sys.argv[2])):
    obs, info = env.reset(seed=seed)
    ctl.reset()
    while True:
        u = ctl(obs, info)
        st = ctl.controller.status
        out["act"].append(st.act_time_s); out["solve"].append(st.solve_time_s); out["converged"].append(st.converged)
        obs, _, term, trunc, info = env.step(u)
        if term or trunc:
            break
env.close()
assert "torch" not in sys.modules
print(json.dumps(out))
"""


def latency(export: Path, episodes: int) -> dict:
    """The export driving Table I's first ``episodes`` episodes itself, in a process without torch, pinned
    to one core with onnxruntime on one thread: per step its act() and MPC solve times [s] and convergence."""
    import json
    import subprocess
    import sys

    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run([sys.executable, "-c", LATENCY, str(export), str(episodes)], capture_output=True,
                         text=True, check=True, env=env, cwd=Path(__file__).resolve().parents[1])
    return {k: np.array(v) for k, v in json.loads(res.stdout.strip().splitlines()[-1]).items()}


def report(df: pd.DataFrame, lat: dict | None) -> str:
    first = df[df.du > 1e-6].groupby("seed").step.min().reindex(df.seed.unique())
    lines = [
        "| episodes | steps | max abs z gap | max z gap / range | max (a, delta) gap | steps with (a, delta) within "
        "1e-6 | first step past 1e-6 (median, min) |", "|---" * 7 + "|",
        f"| {df.seed.nunique()} | {len(df)} | {df.dz_abs.max():.2e} | {df.dz_rel.max():.2e} | {df.du.max():.2e} | "
        f"{100 * np.mean(df.du <= 1e-6):.1f} % | {first.median():.0f}, {first.min():.0f} |"]
    if lat is None:
        return "\n".join(lines)
    act, solve = lat["act"] * 1e3, lat["solve"] * 1e3
    lines += ["", "| the export driving, one core | steps | act() p50 / p99 / max ms | MPC solve p50 / p99 ms | "
              "converged % |", "|---" * 5 + "|",
              f"| {df.seed.nunique()} episodes | {len(act)} | {np.median(act):.2f} / {np.percentile(act, 99):.2f} / "
              f"{act.max():.2f} | {np.median(solve):.2f} / {np.percentile(solve, 99):.2f} | "
              f"{100 * np.mean(lat['converged']):.2f} |"]
    return "\n".join(lines)


def table1(method: str, policy: Path, export: Path, trials: int, out: Path) -> str:
    """Table I's first ``trials`` trials with the policy file and with the export, trial by trial."""
    runs = {}
    for name, pol in (("platform", policy), ("export", export)):
        runs[name] = out / f"table1-{name}"
        if not (runs[name] / "table.csv").exists():
            assert cli(["compare", "--methods", method, f"--policy-{method}", str(pol), "--trials", str(trials),
                        "--seed", "1000", "--workers", "2", "--eval.log-steps", "false", "--out", str(runs[name])]) == 0
    ep = {k: pd.read_csv(v / "episodes.csv").set_index("seed") for k, v in runs.items()}
    tab = {k: pd.read_csv(v / "table.csv").iloc[0] for k, v in runs.items()}
    same = int((ep["platform"].reason == ep["export"].reason).sum())
    steps = int((ep["platform"].steps == ep["export"].steps).sum())
    lines = ["| controller | success % | collision % | time-out % | speed m/s | converged % |", "|---" * 6 + "|"]
    lines += [f"| {k} | {r.success_pct:.0f} | {r.collision_pct:.0f} | {r.timeout_pct:.0f} | {r.mean_speed_mps:.2f} | "
              f"{r.converged_pct:.2f} |" for k, r in tab.items()]
    lines.append(f"\nSame outcome in {same} of {trials} trials; the same number of steps in {steps}.")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--method", default="ours", choices=("ours", "ours-plus"))
    ap.add_argument("--policy", default=None, help="the policy file (default: the method's shipped one)")
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--trials", type=int, default=0)
    ap.add_argument("--out", default=None, help="keep the export and the tables here")
    ap.add_argument("--latency", action=argparse.BooleanOptionalAction, default=True,
                    help="time the export driving itself on one core (--no-latency: on a busy machine, skip it)")
    args = ap.parse_args()
    policy = Path(args.policy or default_policy(args.method))
    out = Path(args.out or tempfile.mkdtemp(prefix="deploy-"))
    export = out / "export"
    if not (export / "manifest.json").exists():
        assert cli(["export", "--policy", str(policy), "--method", args.method, "--out", str(export)]) == 0
    if args.trials:
        print(table1(args.method, policy, export, args.trials, out))
    df = equivalence(policy, export, args.episodes)
    df.to_csv(out / "lockstep.csv", index=False)
    print(report(df, latency(export, args.episodes) if args.latency else None))


if __name__ == "__main__":
    main()
