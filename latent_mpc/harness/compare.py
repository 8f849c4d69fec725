"""``compare``, ``noise`` and ``transfer``: evaluate methods on identical seeded trials; write the tables.

Every method gets fresh controllers and the same trial seeds (``eval.split``: ``dev`` trial i uses seed
+ i, ``test`` the release's test block ``config.TEST_BLOCK``), so each trial starts identically for every
method; a table on the test block is refused from a dirty tree. Trials run in jobs of CHUNK on
``eval.backend`` (this process or local worker processes, or a Ray cluster; see ``dispatch``); a worker
that dies has only its unfinished trials run again, and ``compare --resume`` continues an interrupted
comparison.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import shutil
import time
from pathlib import Path

import numpy as np
import pandas as pd

from latent_mpc.atomic import replacing, sha256_file, write_text
from latent_mpc.config import METHODS, TEST_BLOCK, TRAINABLE, Config, ConfigError, EvalConfig, replace_path
from latent_mpc import faults
from latent_mpc.harness.deployed import DeployedController, export_config, export_record, is_export
from latent_mpc.harness.dispatch import Job, JobStore, run_jobs
from latent_mpc.harness.episodes import rates, run_episode
from latent_mpc.harness.logs import EpisodeLogger
from latent_mpc.learning.policy import load_policy, policy_config, policy_interface
from latent_mpc.methods.registry import USES_ORACLE, ObservationNoise, controller, method_env
from latent_mpc.harness.progress import Progress
from latent_mpc.harness.rundir import REPO, git_revision, new_run_dir, stored_config, write_run_info
from latent_mpc.harness.stats import wilson

log = logging.getLogger(__name__)

POLICY_DIR = REPO / "policies"
CHUNK = 5  # trials per worker job
#: What a resumed comparison may change: where it runs, not what it computes.
RESUME_MAY_CHANGE = ("eval.backend", "eval.workers", "eval.ray_address")
#: A larger vehicle for the transfer study (a police-car-like sedan): longer, wider, longer wheelbase.
TRANSFER_EGO = {"length_m": 5.1, "width_m": 2.0, "wheelbase_m": 3.05, "throttle_gain_mps2": 3.5,
                "brake_gain_mps2": 7.0}

_WORKER: dict = {}  # per-process cache: the one environment of this process
def default_policy(method: str) -> Path:
    """Shipped policy of a trainable method."""
    return POLICY_DIR / f"{method}.pt"


def _env_for(cfg: Config):
    """This process's RingRoadEnv for ``cfg.env`` (libsumo: one per process, rebuilt if the config changes)."""
    from latent_mpc.sim import RingRoadEnv

    key = json.dumps(dataclasses.asdict(cfg.env), sort_keys=True, default=str)
    if _WORKER.get("key") != key:
        if "env" in _WORKER:
            _WORKER["env"].close()
        _WORKER.update(key=key, env=RingRoadEnv(cfg.env))
    return _WORKER["env"]


def release_env() -> None:
    """Close this process's cached environment, so its SUMO is free for whoever runs next here."""
    if "env" in _WORKER:
        _WORKER.pop("env").close()
        _WORKER.pop("key")


def run_trials(cfg: Config, method: str, policy: str | None, seeds: list[int], first_index: int,
               log_steps: bool) -> tuple[list[dict], pd.DataFrame | None, pd.DataFrame | None]:
    """Run ``seeds`` for one method in this process; returns episode rows and optional step logs.

    A learned method runs under its policy file's interface (:func:`policy_config`); an export directory
    in its place drives through the exported controller (``harness.deployed``) in the control env."""
    deployed = method in TRAINABLE and is_export(policy)
    if method in TRAINABLE:
        policy = policy or str(default_policy(method))
        cfg = export_config(cfg, policy) if deployed else policy_config(cfg, method, policy)
    base = _env_for(cfg)
    # the noise is on the observation itself, under the method: what ours-plus perceives from its scan is noisy
    sensed = ObservationNoise(base, cfg.eval.noise_pct) if cfg.eval.noise_pct > 0 else base
    env = method_env("vanilla-rl" if deployed else method, sensed, cfg.mpc)  # an export takes (a, delta)
    if deployed:
        ctl = DeployedController(policy, base.road)
    else:
        agent = load_policy(policy, method, env.observation_space.shape[0], cfg, env.action_space) \
            if method in TRAINABLE else None
        ctl = controller(method, env, cfg, agent)
    logger = EpisodeLogger(cfg.env.ego.length_m, cfg.env.ego.width_m) if log_steps else None
    rows = []
    for j, s in enumerate(seeds):
        faults.before_trial(s)
        row = run_episode(env, ctl, s, first_index + j, logger)
        row["method"] = method
        rows.append(row)
    if logger is None:
        return rows, None, None
    steps, veh = pd.DataFrame(logger.steps), pd.DataFrame(logger.vehicles)
    steps.insert(0, "method", method)
    veh.insert(0, "method", method)
    return rows, steps, veh


def headline_check(cfg: Config) -> None:
    """A table on the test block comes from one committed revision: refused from a dirty tree unless
    ``eval.allow_dirty``."""
    if cfg.eval.split != "test" or cfg.eval.allow_dirty:
        return
    revision = git_revision()
    if revision.endswith("-dirty"):
        raise ConfigError(f"eval.split: a test-block table runs from a committed tree, and {revision} has "
                          "uncommitted changes; commit them (or give --eval.allow-dirty, recorded in run.json)")


def _policy_files(methods: list[str], policies: dict[str, str | None]) -> dict[str, str]:
    """The policy file each learned method of ``methods`` uses: the given one, else the shipped one."""
    return {m: str(policies.get(m) or default_policy(m)) for m in methods if m in TRAINABLE}


def _policy_record(policies: dict[str, str]) -> dict[str, dict]:
    """For the run's record: each learned method's policy file (or export: its manifest), its sha256 and the
    fields its trials take from it."""
    records = {m: export_record(path) if is_export(path) else (sha256_file(path), policy_interface(m, path))
               for m, path in policies.items()}
    return {"policies": policies, "policy_sha256": {m: r[0] for m, r in records.items()},
            "policy_interfaces": {m: r[1] for m, r in records.items()}}


def evaluate_methods(cfg: Config, methods: list[str], policies: dict[str, str | None], label: str = "trials",
                     store: JobStore | None = None) -> tuple[list[dict], list[pd.DataFrame], list[pd.DataFrame]]:
    """All trials of all methods, in jobs of CHUNK trials on ``eval.backend``: (rows, step logs, vehicle logs).

    Rows come back in (method, trial) order whatever the backend and finishing order, so every
    backend writes the same tables; with ``store``, finished jobs are kept for a resume.
    """
    ev = cfg.eval
    seeds = ev.trial_seeds()
    jobs = [Job(f"{m}-{i:05d}", run_trials, (cfg, m, policies.get(m), seeds[i:i + CHUNK], i, ev.log_steps),
                size=len(seeds[i:i + CHUNK])) for m in methods for i in range(0, ev.trials, CHUNK)]
    progress = Progress(len(methods) * ev.trials, label)

    def done(job: Job, result) -> None:
        progress.update(job.size, steps=sum(r["steps"] for r in result[0]), note=job.args[1])

    try:
        results = run_jobs(jobs, ev.backend, ev.workers, ev.ray_address, ev.retries, store, done)
    finally:
        release_env()  # the in-process path used this process's SUMO
    rows, steps, veh = [], [], []
    for job in jobs:
        r, s, v = results[job.key]
        rows += r
        if s is not None:
            steps.append(s)
            veh.append(v)
    return rows, steps, veh


def summarize(rows: list[dict], ev: EvalConfig) -> pd.DataFrame:
    """Table I: one row per method with rates (95 % Wilson intervals), speed and MPC solve times."""
    out = []
    df = pd.DataFrame(rows)
    for method, g in df.groupby("method", sort=False):
        n = len(g)
        row = {"method": method, "uses_oracle": USES_ORACLE[method], "uses_prediction": USES_ORACLE[method],
               "trials": n}
        for key in ("success", "collision", "timeout", "off_road", "ego_lost"):
            k = int(g[key].sum())
            lo, hi = wilson(k, n)
            row.update({f"{key}_pct": 100.0 * k / n, f"{key}_ci_low_pct": 100 * lo, f"{key}_ci_high_pct": 100 * hi})
        row["mean_speed_mps"] = float(g["mean_speed_mps"].mean())
        times = np.concatenate([np.asarray(t, dtype=float) for t in g["solve_times"]]) if len(g) else np.zeros(0)
        has = len(times) > 0
        row.update(solve_time_mean_s=float(times.mean()) if has else np.nan,
                   solve_time_median_s=float(np.median(times)) if has else np.nan,
                   solve_time_p95_s=float(np.percentile(times, 95)) if has else np.nan,
                   solves=len(times), fallback_steps=int(g["fallbacks"].sum()),
                   **rates(len(times), int(g["converged"].sum()), int(g["steps"].sum()), int(g["fallbacks"].sum())),
                   split=ev.split, seeds=f"{ev.seed}..{ev.seed + n - 1}" if ev.split == "dev" else
                   f"test block {n} of {len(TEST_BLOCK)}")
        out.append(row)
    return pd.DataFrame(out)


def _write(run: Path, rows, steps, veh, table: pd.DataFrame, extra: dict) -> None:
    with replacing(run / "episodes.csv") as tmp:
        pd.DataFrame(rows).drop(columns="solve_times").to_csv(tmp, index=False)
    with replacing(run / "table.csv") as tmp:
        table.to_csv(tmp, index=False)
    if steps:
        with replacing(run / "steps.parquet") as tmp:
            pd.concat(steps, ignore_index=True).to_parquet(tmp, index=False)
        with replacing(run / "vehicles.parquet") as tmp:
            pd.concat(veh, ignore_index=True).to_parquet(tmp, index=False)
    info = json.loads((run / "run.json").read_text())
    info.update(extra)
    write_text(run / "run.json", json.dumps(info, indent=2, default=str))


def _pct(v: float) -> str:
    return "-" if np.isnan(v) else f"{v:.2f}"


def format_table(table: pd.DataFrame) -> str:
    """Markdown version of Table I."""
    lines = ["| method | oracle | pred. | succ. % [95% CI] | coll. % | time-out % | off-road % (+ lost) | speed m/s | "
             "solve mean / median / p95 s | converged % | fallback % |", "|---" * 11 + "|"]
    for _, r in table.iterrows():
        solve = ("-" if np.isnan(r.solve_time_mean_s) else
                 f"{r.solve_time_mean_s:.4f} / {r.solve_time_median_s:.4f} / {r.solve_time_p95_s:.4f}")
        lines.append(f"| {r.method} | {'yes' if r.uses_oracle else '-'} | {'yes' if r.uses_prediction else '-'} | "
                     f"{r.success_pct:.0f} [{r.success_ci_low_pct:.0f}, {r.success_ci_high_pct:.0f}] | "
                     f"{r.collision_pct:.0f} | {r.timeout_pct:.0f} | {r.off_road_pct:.0f} (+{r.ego_lost_pct:.0f}) | "
                     f"{r.mean_speed_mps:.2f} | "
                     f"{solve} | {_pct(r.converged_pct)} | {_pct(r.fallback_pct)} |")
    return "\n".join(lines)


def compare(cfg: Config, methods: list[str], policies: dict[str, str | None], out: str | Path | None,
            resume: str | Path | None = None) -> Path:
    """The comparison of Table I; writes table.csv, table.md, episodes.csv and the step logs.

    Finished jobs are kept under ``<run>/jobs/`` until the tables are written; ``resume`` (a run
    directory) continues an interrupted comparison with its stored configuration, methods and
    policies, running only the missing jobs.
    """
    if resume:
        run = Path(resume)
        info = json.loads((run / "run.json").read_text())
        where = {path: getattr(cfg.eval, path.split(".")[1]) for path in RESUME_MAY_CHANGE}
        cfg = stored_config(run)
        for path, value in where.items():
            cfg = replace_path(cfg, path, value)
        methods, policies = info["methods"], info["policies"]
        log.info(f"[compare] --resume continues {run} ({', '.join(methods)}) with its stored configuration")
    else:
        for m in methods:
            if m not in METHODS:
                raise ValueError(f"unknown method {m!r}; choose from {METHODS}")
        headline_check(cfg)
        run = new_run_dir("compare", cfg.eval.seed, out)
        policies = _policy_files(methods, policies)
        write_run_info(run, cfg, cfg.eval.seed, {"kind": "compare", "methods": methods, **_policy_record(policies)})
    t0 = time.perf_counter()
    rows, steps, veh = evaluate_methods(cfg, methods, policies, "compare", JobStore(run / "jobs"))
    table = summarize(rows, cfg.eval)
    _write(run, rows, steps, veh, table, {"finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                                          "wall_s": round(time.perf_counter() - t0, 1)})  # this invocation's trials
    write_text(run / "table.md", format_table(table) + "\n")
    shutil.rmtree(run / "jobs")  # everything is in the tables now
    return run


def _study(cfg: Config, kind: str, column: str, variants: list[tuple[object, dict[str, object]]],
           methods: list[str], policies: dict, out, extra: dict) -> tuple[Path, pd.DataFrame, list[dict]]:
    """Evaluate ``methods`` once per variant (a label and config overrides); one table row per pair."""
    headline_check(cfg)
    run = new_run_dir(kind, cfg.eval.seed, out)
    used = _policy_files(methods, policies)
    write_run_info(run, cfg, cfg.eval.seed, {"kind": kind, "methods": methods, **_policy_record(used), **extra})
    all_rows, tables = [], []
    for label, overrides in variants:
        c = replace_path(cfg, "eval.log_steps", False)
        for path, value in overrides.items():
            c = replace_path(c, path, value)
        rows, _, _ = evaluate_methods(c, methods, policies, f"{column} {label}")
        for r in rows:
            r[column] = label
        all_rows += rows
        t = summarize(rows, cfg.eval)
        t.insert(1, column, label)
        tables.append(t)
    return run, pd.concat(tables, ignore_index=True), all_rows


def noise_study(cfg: Config, levels: list[float], methods: list[str], policies: dict, out) -> Path:
    """Table III: success of the learned methods under uniform observation noise."""
    variants = [(p, {"eval.noise_pct": float(p)}) for p in levels]
    run, table, rows = _study(cfg, "noise", "noise_pct", variants, methods, policies, out, {"levels": levels})
    base = table[table.noise_pct == levels[0]].set_index("method")["success_pct"]
    table["loss_pct_points"] = [base[m] - s for m, s in zip(table.method, table.success_pct)]
    _write(run, rows, [], [], table, {})
    return run


def transfer_study(cfg: Config, methods: list[str], policies: dict, out) -> Path:
    """Robustness to another vehicle (TRANSFER_EGO) without retraining, next to the trained vehicle."""
    variants = [("trained", {}), ("transfer", {f"env.ego.{k}": v for k, v in TRANSFER_EGO.items()})]
    run, table, rows = _study(cfg, "transfer", "vehicle", variants, methods, policies, out,
                              {"transfer_ego": TRANSFER_EGO})
    _write(run, rows, [], [], table, {})
    return run
