"""A soak: many episodes in one process, cycling every method and both traffic modes, watching resources.

Each episode runs through the same code as ``compare`` (``run_trials``: a fresh method wrapper and
controller, the policy loaded, the process's one SUMO reused or restarted when the traffic mode
changes), and records resident memory, open file descriptors, threads and temporary entries after
it, plus the episode's fallback and ego-lost counts and whether any logged number is NaN where it
never may be. ``benchmarks/soak.py`` runs the long version; a test runs a short one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import threading
import time

import numpy as np
import pandas as pd
import psutil

from latent_mpc.config import METHODS, TRAFFIC_MODES, TRAINABLE, Config, replace_path
from latent_mpc.harness.compare import default_policy, release_env, run_trials

#: Step-log columns that must always be finite (others, e.g. solve time for Vanilla-RL, may be NaN).
ALWAYS_FINITE = ("t", "X", "Y", "yaw", "v", "x", "y", "psi", "reward")


def resources() -> dict[str, float]:
    """This process's resident memory [MB], open file descriptors, threads and temp-dir entries."""
    proc = psutil.Process()
    return {"rss_mb": proc.memory_info().rss / 2**20, "fds": len(os.listdir(f"/proc/{os.getpid()}/fd")),
            "threads": threading.active_count(), "os_threads": proc.num_threads(),
            "tmp_entries": len(os.listdir(tempfile.gettempdir()))}


@contextlib.contextmanager
def private_tempdir():
    """Point ``tempfile`` (and child processes, via TMPDIR) at a fresh directory, so what is left counts."""
    old_env, old_dir = os.environ.get("TMPDIR"), tempfile.tempdir
    with tempfile.TemporaryDirectory(prefix="latent-mpc-soak-") as d:
        os.environ["TMPDIR"], tempfile.tempdir = d, d
        try:
            yield d
        finally:
            tempfile.tempdir = old_dir
            if old_env is None:
                os.environ.pop("TMPDIR", None)
            else:
                os.environ["TMPDIR"] = old_env


def soak(cfg: Config, episodes: int, policies: dict[str, str | None], seed: int = 0, progress=None) -> pd.DataFrame:
    """Run ``episodes`` episodes cycling the methods that can drive (no policy needed, or one given or
    shipped), the traffic mode switching after each cycle: one row each."""
    methods = [m for m in METHODS if m not in TRAINABLE or policies.get(m) or default_policy(m).exists()]
    rows = []
    t0 = time.perf_counter()
    with private_tempdir():
        try:
            for i in range(episodes):
                method = methods[i % len(methods)]
                mode = TRAFFIC_MODES[(i // len(methods)) % len(TRAFFIC_MODES)]
                c = replace_path(cfg, "env.traffic.mode", mode)
                ep, steps, _ = run_trials(c, method, policies.get(method), [seed + i], i, log_steps=True)
                r = ep[0]
                bad = [col for col in ALWAYS_FINITE if col in steps and not np.all(np.isfinite(steps[col]))]
                rows.append({"episode": i, "method": method, "traffic": mode, "reason": r["reason"],
                             "steps": r["steps"], "return": r["return"], "fallbacks": r["fallbacks"],
                             "converged_pct": r["converged_pct"], "ego_lost": r["ego_lost"],
                             "nan_columns": ",".join(bad), "nan_in_summary": not np.isfinite(r["return"]),
                             "wall_s": time.perf_counter() - t0, **resources()})
                if progress is not None:
                    progress.update(1, steps=r["steps"], note=f"{method} {mode} rss {rows[-1]['rss_mb']:.0f} MB")
        finally:
            release_env()
    return pd.DataFrame(rows)


def growth(df: pd.DataFrame, warmup: int) -> dict[str, float]:
    """Resource growth after the first ``warmup`` episodes: RSS [MB] total and per episode (fit), fds, threads."""
    tail = df.iloc[warmup:]
    if len(tail) < 2:
        return {"rss_growth_mb": 0.0, "rss_mb_per_episode": 0.0, "fd_growth": 0, "thread_growth": 0,
                "tmp_growth": 0}
    slope = float(np.polyfit(tail.episode, tail.rss_mb, 1)[0])
    return {"rss_growth_mb": float(tail.rss_mb.max() - tail.rss_mb.iloc[0]), "rss_mb_per_episode": slope,
            "fd_growth": int(tail.fds.max() - tail.fds.iloc[0]),
            "thread_growth": int(tail.os_threads.max() - tail.os_threads.iloc[0]),
            "tmp_growth": int(tail.tmp_entries.max() - tail.tmp_entries.iloc[0])}
