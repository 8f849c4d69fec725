"""``python -m latent_mpc sweep``: one training run per (settings, seed), then every policy on the same trials.

Runs are jobs on ``eval.backend`` (local processes or Ray), each occupying ``train.workers + 1`` CPUs
(its collectors and its learner), so a sweep never oversubscribes the machine or the cluster. A run
directory that is finished is kept and one that was interrupted resumes from its checkpoint, so
a sweep started again continues where it stopped. Outputs in the sweep directory: one run directory
per combination, ``sweep.csv`` (one row per run) and ``aggregate.csv`` (over seeds per setting).
"""

from __future__ import annotations

import itertools
import json
import logging
from pathlib import Path

import numpy as np
import pandas as pd

from latent_mpc.atomic import replacing
from latent_mpc.config import Config, ConfigError, make_config, parse_value, replace_path
from latent_mpc.harness.compare import evaluate_methods, release_env
from latent_mpc.harness.dispatch import Job, run_jobs, session
from latent_mpc.harness.rundir import new_run_dir, write_run_info
from latent_mpc.harness.stats import wilson

log = logging.getLogger(__name__)
BOOTSTRAP = 2000  # resamples of the interval over seeds


def parse_sets(items: list[str]) -> dict[str, list[str]]:
    """``['sac.lr=1e-4,3e-4', ...]`` -> {'sac.lr': ['1e-4', '3e-4'], ...} (values parsed by the config)."""
    out: dict[str, list[str]] = {}
    for item in items:
        path, sep, values = item.partition("=")
        if not sep or not values:
            raise ConfigError(f"--set {item!r}: expected FIELD=V1,V2,... (e.g. sac.lr=1e-4,3e-4)")
        out[path.strip().replace("-", "_")] = [v for v in values.split(",") if v]
    return out


def _run_name(method: str, setting: dict[str, str], seed: int) -> str:
    parts = [f"{k.split('.')[-1]}={v}" for k, v in setting.items()]
    return "-".join([method, *parts, f"s{seed}"]).replace("/", "_")


def _train_job(cfg: Config, run: str) -> str:
    """Train one run in this process, or finish / keep it (a job of its own; a fresh SUMO here)."""
    from latent_mpc.harness.train import train

    release_env()  # a worker process that ran trials before holds a SUMO: free it for this run
    path = Path(run)
    if (path / "policy.pt").exists():
        return run
    if (path / "checkpoints").exists():
        return str(train(resume=path))
    return str(train(cfg, path))


def _interval(values: np.ndarray, stat, rng: np.random.Generator) -> tuple[float, float]:
    if len(values) < 2:
        return float("nan"), float("nan")
    boots = [stat(rng.choice(values, len(values))) for _ in range(BOOTSTRAP)]
    return float(np.percentile(boots, 2.5)), float(np.percentile(boots, 97.5))


def iqm(values: np.ndarray) -> float:
    """Interquartile mean (rliable's IQM): the mean of the middle 50 % of the values."""
    v = np.sort(np.asarray(values, dtype=float))
    n = len(v)
    lo, hi = int(np.floor(0.25 * n)), int(np.ceil(0.75 * n))
    return float(v[lo:hi].mean()) if hi > lo else float(v.mean())


def _evaluate(runs: list, method: str) -> list[dict]:
    """One sweep.csv row per run: validation curve ends, and its final and selected policy on the test trials."""
    rows = []
    flag = "ours" if method == "ours" else "vanilla-rl"
    for setting, seed, c, r in runs:
        r = Path(r)
        evals = pd.read_csv(r / "evals.csv") if (r / "evals.csv").exists() else pd.DataFrame()
        row = {"run": r.name, **setting, "seed": seed,
               "final_val_success_pct": 100 * evals.success_rate.iloc[-1] if len(evals) else np.nan,
               "selected_val_success_pct": 100 * evals.success_rate.max() if len(evals) else np.nan,
               "wall_s": json.loads((r / "policy.json").read_text()).get("wall_s", np.nan)}
        for which in ("policy", "best_policy"):
            pol = r / f"{which}.pt"
            if not pol.exists():
                continue
            ce = replace_path(c, "eval.log_steps", False)
            trials, _, _ = evaluate_methods(ce, [method], {flag: str(pol)}, f"{r.name} {which}")
            k, n = sum(t["success"] for t in trials), len(trials)
            lo, hi = wilson(k, n)
            tag = "final" if which == "policy" else "selected"
            row.update({f"{tag}_test_success_pct": 100 * k / n, f"{tag}_test_ci_low_pct": 100 * lo,
                        f"{tag}_test_ci_high_pct": 100 * hi,
                        f"{tag}_test_speed_mps": float(np.mean([t["mean_speed_mps"] for t in trials]))})
        rows.append(row)
    return rows


def sweep(given: dict, method: str, seeds: list[int], settings: dict[str, list[str]], out: str | Path | None,
          defaults: dict | None = None) -> Path:
    """Train every combination of ``settings`` x ``seeds`` (each run's configuration made from ``given``,
    its setting and seed over ``defaults`` and the method's training preset), evaluate each final and
    selected policy on ``eval.trials`` trials from ``eval.seed`` (without the training preset, as a
    comparison does), write sweep.csv and aggregate.csv."""
    given = {**given, "train.method": method}
    base = make_config(given, defaults)
    combos = [dict(zip(settings, values)) for values in itertools.product(*settings.values())] or [{}]
    configs: list[tuple[dict, dict]] = []  # every setting checked before anything is written
    for setting in combos:
        values = dict(given)
        for path, text in setting.items():
            try:
                values[path] = parse_value(Config, path, text)
                make_config(values, defaults, train=True)
            except ValueError as exc:  # a ConfigError, or a value its type cannot parse
                raise ConfigError(f"--set {path}={text}: {exc}") from exc
        configs.append((setting, values))
    if out and (Path(out) / "run.json").exists():  # the same sweep started again: finish what is missing
        root = Path(out)
        log.info(f"[sweep] continuing {root}: finished runs are kept, interrupted ones resume")
    else:
        root = new_run_dir("sweep", seeds[0], out)
        write_run_info(root, base, seeds[0], {"kind": "sweep", "method": method, "seeds": seeds,
                                              "settings": settings})
    grid = [(st, sd, {**v, "train.seed": sd}, str(root / _run_name(method, st, sd))) for st, v in configs for sd in seeds]
    runs = [(st, sd, make_config(v, defaults), r) for st, sd, v, r in grid]
    ev = base.eval
    jobs = [Job(Path(r).name, _train_job, (make_config(v, defaults, train=True), r), cpus=base.train.workers + 1)
            for _, _, v, r in grid]
    log.info(f"[sweep] {len(jobs)} training run(s) on the {ev.backend} backend")
    with session(ev.backend, ev.workers, ev.ray_address):  # one Ray session for the trainings and evaluations
        run_jobs(jobs, ev.backend, ev.workers, ev.ray_address, ev.retries,
                 on_result=lambda job, r: log.info(f"[sweep] finished {job.key}"))
        rows = _evaluate(runs, method)
    table = pd.DataFrame(rows)
    with replacing(root / "sweep.csv") as tmp:
        table.to_csv(tmp, index=False)
    rng = np.random.default_rng(0)
    agg = []
    keys = list(settings)
    for values, g in (table.groupby(keys, sort=False) if keys else [((), table)]):
        values = values if isinstance(values, tuple) else (values,)
        for tag in ("final", "selected"):
            col = f"{tag}_test_success_pct"
            if col not in g:
                continue
            v = g[col].to_numpy(dtype=float)
            lo, hi = _interval(v, np.mean, rng)
            ilo, ihi = _interval(v, iqm, rng)
            agg.append({**dict(zip(keys, values)), "policy": tag, "seeds": len(v), "mean_success_pct": v.mean(),
                        "mean_ci_low_pct": lo, "mean_ci_high_pct": hi, "iqm_success_pct": iqm(v),
                        "iqm_ci_low_pct": ilo, "iqm_ci_high_pct": ihi,
                        "mean_speed_mps": g[f"{tag}_test_speed_mps"].mean()})
    with replacing(root / "aggregate.csv") as tmp:
        pd.DataFrame(agg).to_csv(tmp, index=False)
    return root
