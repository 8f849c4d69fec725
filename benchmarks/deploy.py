"""The exported controller against the platform's own ours: equivalence, latency on one core, and (with
``--trials``) the harness driving all of Table I's trials with it.

1. Exports the policy (default: the shipped ``policies/ours.pt``).
2. Lockstep on ``--episodes`` Table I episodes (seeds 1000+): the platform's ours drives and the export acts
   on every one of its observations (with the environment's double-precision state); per step the gap in z
   and in (a, delta), and the export's ``act()`` time with this process pinned to one core and
   onnxruntime on one thread.
3. ``--trials N``: ``compare --methods ours`` on Table I's first N trials with the policy file and with the
   export, same machine, trial by trial.

``python benchmarks/deploy.py [--episodes 20] [--trials 100] [--out DIR]``; prints Markdown tables.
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
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # one core, as a vehicle's controller would have
    cfg = make_config({"env.traffic.mode": "simplified"})
    ranges = np.subtract(*reversed(cfg.mpc.ranges.low_high()))
    rows = [{"seed": s, "step": k, "dz_abs": float(np.max(np.abs(z - zd))), "dz_rel": float(np.max(np.abs(z - zd)
                                                                                                   / ranges)),
             "du": float(np.max(np.abs(u - ud))), "act_s": t}
            for s, k, z, u, zd, ud, t in lockstep(cfg, policy, export, list(range(1000, 1000 + episodes)))]
    return pd.DataFrame(rows)


def report(df: pd.DataFrame) -> str:
    first = df[df.du > 1e-6].groupby("seed").step.min().reindex(df.seed.unique())
    t = df.act_s * 1e3
    return "\n".join([
        "| episodes | steps | max abs z gap | max z gap / range | steps with (a, delta) within 1e-6 | first step past "
        "1e-6 (median, min) | act() p50 / p99 / max ms |", "|---" * 7 + "|",
        f"| {df.seed.nunique()} | {len(df)} | {df.dz_abs.max():.2e} | {df.dz_rel.max():.2e} | "
        f"{100 * np.mean(df.du <= 1e-6):.1f} % | {first.median():.0f}, {first.min():.0f} | "
        f"{t.median():.2f} / {np.percentile(t, 99):.2f} / {t.max():.2f} |"])


def table1(policy: Path, export: Path, trials: int, out: Path) -> str:
    """Table I's first ``trials`` trials with the policy file and with the export, trial by trial."""
    runs = {}
    for name, pol in (("platform", policy), ("export", export)):
        runs[name] = out / f"table1-{name}"
        if not (runs[name] / "table.csv").exists():
            assert cli(["compare", "--methods", "ours", "--policy-ours", str(pol), "--trials", str(trials), "--seed",
                        "1000", "--workers", "2", "--eval.log-steps", "false", "--out", str(runs[name])]) == 0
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
    ap.add_argument("--policy", default=str(default_policy("ours")))
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--trials", type=int, default=0)
    ap.add_argument("--out", default=None, help="keep the export and the tables here")
    args = ap.parse_args()
    out = Path(args.out or tempfile.mkdtemp(prefix="deploy-"))
    export = out / "export"
    if not (export / "manifest.json").exists():
        assert cli(["export", "--policy", args.policy, "--out", str(export)]) == 0
    if args.trials:
        print(table1(Path(args.policy), export, args.trials, out))
    df = equivalence(Path(args.policy), export, args.episodes)
    df.to_csv(out / "lockstep.csv", index=False)
    print(report(df))


if __name__ == "__main__":
    main()
