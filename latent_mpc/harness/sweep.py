"""``python -m latent_mpc sweep``: the one seed-study path. One training run per (method, settings, seed),
then each run's final and selected policy on the same trials.

Runs are jobs on ``eval.backend`` (local processes or Ray), each occupying ``train.workers + 1`` CPUs
(its collectors and its learner), so a sweep never oversubscribes the machine or the cluster. A run
directory that is finished is kept and one that was interrupted resumes from its checkpoint; each
policy's evaluation is a comparison run of its own, ``<run>/table1-policy/`` and
``<run>/table1-best_policy/`` (its record names the policy's sha256), kept once written, and the
selected policy is not evaluated again where it is the final one. So a sweep started again continues
where it stopped (``make study``). Outputs in the sweep directory: one run directory per combination
(``<method>[-<field>=<value>...]-s<seed>``), ``sweep.csv`` (one row per run) and ``aggregate.csv``
(over seeds, per method and setting: mean and IQM with bootstrap intervals).
"""

from __future__ import annotations

import itertools
import json
import logging
from pathlib import Path

import numpy as np
import pandas as pd

from latent_mpc.atomic import replacing
from latent_mpc.config import TRAINABLE, Config, ConfigError, make_config, parse_value, replace_path
from latent_mpc.harness.compare import compare, release_env
from latent_mpc.harness.dispatch import Job, run_jobs, session
from latent_mpc.harness.rundir import new_run_dir, write_run_info
from latent_mpc.harness.stats import over_seeds

log = logging.getLogger(__name__)
WHICH = {"policy": "final", "best_policy": "selected"}  # a run's policy files and their names in the tables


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


def _same_policy(run: Path) -> bool:
    """Whether a run's selected policy is its final one (saved at the same step)."""
    side = [run / f"{w}.json" for w in WHICH]
    return all(p.exists() for p in side) and len({json.loads(p.read_text())["step"] for p in side}) == 1


def _evaluate(cfg: Config, method: str, run: Path) -> dict:
    """A run's sweep.csv columns: its validation curve's ends, and its final and selected policy on the
    sweep's trials (each a comparison run under ``run``, reused when there)."""
    evals = pd.read_csv(run / "evals.csv") if (run / "evals.csv").exists() else pd.DataFrame()
    row = {"final_val_success_pct": 100 * evals.success_rate.iloc[-1] if len(evals) else np.nan,
           "selected_val_success_pct": 100 * evals.success_rate.max() if len(evals) else np.nan,
           "wall_s": json.loads((run / "policy.json").read_text()).get("wall_s", np.nan)}
    for which, tag in WHICH.items():
        src = "policy" if which == "best_policy" and _same_policy(run) else which
        out = run / f"table1-{src}"
        if not (run / f"{src}.pt").exists():
            continue
        if not (out / "table.csv").exists():
            compare(replace_path(cfg, "eval.log_steps", False), [method], {method: str(run / f"{src}.pt")}, out)
        t = pd.read_csv(out / "table.csv").iloc[0]
        row.update({f"{tag}_test_success_pct": t.success_pct, f"{tag}_test_ci_low_pct": t.success_ci_low_pct,
                    f"{tag}_test_ci_high_pct": t.success_ci_high_pct, f"{tag}_test_collision_pct": t.collision_pct,
                    f"{tag}_test_speed_mps": t.mean_speed_mps, f"{tag}_test_converged_pct": t.converged_pct})
    return row


def _aggregate(table: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """Over seeds, per method and setting: the final and selected policies' mean and IQM success with
    percentile-bootstrap intervals."""
    agg = []
    for values, g in table.groupby(["method", *keys], sort=False):
        for tag in WHICH.values():
            col = f"{tag}_test_success_pct"
            if col not in g:
                continue
            o = over_seeds(g[col])
            agg.append({**dict(zip(["method", *keys], values)), "policy": tag, "seeds": len(g),
                        "mean_success_pct": o["mean"], "mean_ci_low_pct": o["mean_lo"],
                        "mean_ci_high_pct": o["mean_hi"], "iqm_success_pct": o["iqm"], "iqm_ci_low_pct": o["iqm_lo"],
                        "iqm_ci_high_pct": o["iqm_hi"],
                        "mean_speed_mps": g[f"{tag}_test_speed_mps"].mean()})
    return pd.DataFrame(agg)


def sweep(given: dict, methods: list[str], seeds: list[int], settings: dict[str, list[str]],
          out: str | Path | None, defaults: dict | None = None) -> Path:
    """Train every combination of ``methods`` x ``settings`` x ``seeds`` (each run's configuration made from
    ``given``, its method, setting and seed over ``defaults`` and the method's training preset), evaluate
    each final and selected policy on ``eval.trials`` trials from ``eval.seed`` (without the training
    preset, as a comparison does), write sweep.csv and aggregate.csv."""
    for m in methods:
        if m not in TRAINABLE:
            raise ConfigError(f"train.method: {m!r} is not trainable; choose from {', '.join(TRAINABLE)}")
    base = make_config({**given, "train.method": methods[0]}, defaults)
    combos = [dict(zip(settings, values)) for values in itertools.product(*settings.values())] or [{}]
    grid = []  # (method, setting, seed, training config, evaluation config, run name), all checked first
    for m, setting in itertools.product(methods, combos):
        values = {**given, "train.method": m}
        for path, text in setting.items():
            try:
                values[path] = parse_value(Config, path, text)
                make_config(values, defaults, train=True)
            except ValueError as exc:  # a ConfigError, or a value its type cannot parse
                raise ConfigError(f"--set {path}={text}: {exc}") from exc
        grid += [(m, setting, sd, make_config({**values, "train.seed": sd}, defaults, train=True),
                  make_config({**values, "train.seed": sd}, defaults), _run_name(m, setting, sd)) for sd in seeds]
    if out and (Path(out) / "run.json").exists():  # the same sweep started again: finish what is missing
        root = Path(out)
        log.info(f"[sweep] continuing {root}: finished runs and evaluations are kept, interrupted runs resume")
    else:
        root = new_run_dir("sweep", seeds[0], out)
        write_run_info(root, base, seeds[0], {"kind": "sweep", "methods": methods, "seeds": seeds,
                                              "settings": settings})
    ev = base.eval
    jobs = [Job(name, _train_job, (train_cfg, str(root / name)), cpus=base.train.workers + 1)
            for _, _, _, train_cfg, _, name in grid]
    log.info(f"[sweep] {len(jobs)} training run(s) on the {ev.backend} backend")
    with session(ev.backend, ev.workers, ev.ray_address):  # one Ray session for the trainings and evaluations
        run_jobs(jobs, ev.backend, ev.workers, ev.ray_address, ev.retries,
                 on_result=lambda job, r: log.info(f"[sweep] finished {job.key}"))
        rows = [{"run": name, "method": m, **setting, "seed": sd, **_evaluate(eval_cfg, m, root / name)}
                for m, setting, sd, _, eval_cfg, name in grid]
    table = pd.DataFrame(rows)
    with replacing(root / "sweep.csv") as tmp:
        table.to_csv(tmp, index=False)
    with replacing(root / "aggregate.csv") as tmp:
        _aggregate(table, list(settings)).to_csv(tmp, index=False)
    return root
