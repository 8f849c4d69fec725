"""Soak: 1,000 episodes in one process, cycling all four methods and both traffic modes.

Reports crashes (any exception ends the run with it), NaN in the logs, resident-memory growth after
the first 50 episodes (total and fitted per episode), open file descriptors, threads, temporary
entries, episodes/s, and every fallback and ego-lost count; writes ``soak.parquet`` and ``soak_rss.png``.
Run: ``.venv/bin/python benchmarks/soak.py [--episodes 1000] [--max-steps 100] [--out analysis/results/soak]``.
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

warnings.filterwarnings("ignore", message=".*pyarrow.*")

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from latent_mpc.config import Config, replace_path  # noqa: E402
from latent_mpc.harness.progress import Progress  # noqa: E402
from latent_mpc.harness.soak import growth, soak  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--max-steps", type=int, default=100, help="episode time limit [steps]")
    ap.add_argument("--warmup", type=int, default=50, help="episodes before growth is measured")
    ap.add_argument("--seed", type=int, default=50_000)
    ap.add_argument("--out", default="analysis/results/soak")
    args = ap.parse_args()
    cfg = replace_path(Config(), "env.episode.max_steps", args.max_steps)
    cfg = replace_path(cfg, "eval.log_steps", True)
    df = soak(cfg, args.episodes, {}, args.seed, Progress(args.episodes, "soak", every_s=10.0))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    df.to_parquet(out / "soak.parquet", compression="zstd", index=False)
    g = growth(df, args.warmup)
    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.plot(df.episode, df.rss_mb, lw=1)
    ax.axvline(args.warmup, color="grey", ls=":", lw=1)
    ax.set(xlabel="episode", ylabel="resident memory [MB]",
           title=f"soak: {len(df)} episodes, growth after {args.warmup}: {g['rss_growth_mb']:.1f} MB")
    fig.tight_layout()
    fig.savefig(out / "soak_rss.png", dpi=120)
    wall = float(df.wall_s.iloc[-1])
    print(f"episodes {len(df)} in {wall:.0f} s ({len(df) / wall:.2f}/s), crashes 0")
    print(f"NaN: {int((df.nan_columns != '').sum())} episodes with NaN in always-finite columns, "
          f"{int(df.nan_in_summary.sum())} with a NaN return")
    print("growth after warm-up: " + ", ".join(f"{k} {v:.3g}" for k, v in g.items()))
    print(f"fds {df.fds.min()}..{df.fds.max()}, OS threads {df.os_threads.min()}..{df.os_threads.max()}, "
          f"tmp entries {df.tmp_entries.min()}..{df.tmp_entries.max()}")
    df["success"] = df.reason == "success"
    per = df.groupby(["method", "traffic"]).agg(episodes=("episode", "size"), fallbacks=("fallbacks", "sum"),
                                                 ego_lost=("ego_lost", "sum"), success=("success", "mean"),
                                                 converged_pct=("converged_pct", "mean"))
    print(per.to_string())


if __name__ == "__main__":
    main()
