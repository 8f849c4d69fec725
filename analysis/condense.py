"""Condense a committed training study (a folder of ``<method>-s<seed>`` run folders) into four study-level
tables that ``analysis.runs`` reads in place of the run folders:

- ``runs.csv``: one row per run: its command, revision, machine, start, resolved configuration (JSON) and
  the sidecars of its final and selected policies (JSON: step, sha256, provenance);
- ``evals.csv``: every run's validations, a ``run`` column first;
- ``tables.csv``: every Table I evaluation of a run's final (``policy``) and selected (``best_policy``)
  policy, with the evaluation's command, revision and the sha256 of the policy it read;
- ``tiebreaks.csv``: every run's end-of-run tie-break rounds (absent when no run had one).

Per-episode training logs (``metrics.csv``) and per-trial outcomes (``episodes.csv``) leave the tree: git keeps
them at the commit docs/reproducibility.md names. Run: ``python -m analysis.condense analysis/results/ablations/S``.

:func:`shrink_steps` makes a committed per-step log small (``python -m analysis.condense --steps FILE [COLUMN
...]``, the columns to drop): float32, positions, speeds and references to 1 mm (1 mm/s, 1 mrad), lidar beams
to 1 cm, each MPC plan every 5th point; y and y_ref keep float32's precision (a lane boundary lies at an exact
offset, and rounding onto it would count crossings that did not happen). :func:`pack_episodes` keeps a committed
comparison's per-trial rows as parquet (``--episodes FOLDER ...``).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

TABLES = {"table1-policy": "policy", "table1-best_policy": "best_policy"}


def _json(path: Path) -> dict:
    return json.loads(path.read_text()) if path.exists() else {}


def condense(study: Path) -> list[Path]:
    """Write the four tables of ``study`` and return the run folders they replace (to be removed)."""
    runs = sorted(p for p in study.iterdir() if p.is_dir() and (p / "evals.csv").exists())
    if not runs:
        raise ValueError(f"{study}: no training run folders (with evals.csv)")
    rows, evals, tables, ties = [], [], [], []
    for run in runs:
        info = _json(run / "run.json")
        rows.append({"run": run.name, "method": info.get("method", run.name.rsplit("-s", 1)[0]),
                     "seed": info.get("seed"), "git_revision": info.get("git_revision"),
                     "started_utc": info.get("started_utc"), "platform": info.get("platform"),
                     "machine": json.dumps(info.get("machine"), sort_keys=True) if "machine" in info else "",
                     "command": json.dumps(info.get("command")), "config": json.dumps(_json(run / "config.json"), sort_keys=True),
                     **{w: json.dumps(_json(run / f"{w}.json"), sort_keys=True) if (run / f"{w}.json").exists()
                        else "" for w in TABLES.values()}})
        evals.append(pd.read_csv(run / "evals.csv").assign(run=run.name))
        if (run / "tiebreaks.csv").exists():
            ties.append(pd.read_csv(run / "tiebreaks.csv").assign(run=run.name))
        for sub, which in TABLES.items():
            if (run / sub / "table.csv").exists():
                t_info = _json(run / sub / "run.json")
                tables.append(pd.read_csv(run / sub / "table.csv").assign(
                    run=run.name, policy=which, git_revision=t_info.get("git_revision"),
                    command=json.dumps(t_info.get("command")), policies=json.dumps(t_info.get("policies", {}), sort_keys=True),
                    policy_sha256=json.dumps(t_info.get("policy_sha256", {}), sort_keys=True)))
    pd.DataFrame(rows).to_csv(study / "runs.csv", index=False)
    _first(pd.concat(evals, ignore_index=True), "run").to_csv(study / "evals.csv", index=False)
    if tables:
        _first(pd.concat(tables, ignore_index=True), "run", "policy").to_csv(study / "tables.csv", index=False)
    if ties:
        _first(pd.concat(ties, ignore_index=True), "run").to_csv(study / "tiebreaks.csv", index=False)
    return runs


def collect(runs: dict[tuple[str, str], Path], out: Path) -> Path:
    """Several one-method comparison runs, keyed by (run, policy), as one folder: ``tables.csv`` (each run's
    table row with its command, revision, machine and the policy's sha256) and ``episodes.parquet`` (every
    trial, with run and policy columns). ``python -m analysis.condense --collect OUT RUN:POLICY=DIR ...``."""
    rows, episodes = [], []
    for (run, policy), folder in runs.items():
        info = _json(folder / "run.json")
        t = pd.read_csv(folder / "table.csv")
        if len(t) != 1:
            raise ValueError(f"{folder}: one method per collected comparison, found {len(t)}")
        row = t.iloc[0].to_dict()
        rows.append({"run": run, "policy": policy, **row, "git_revision": info.get("git_revision", ""),
                     "machine": info.get("machine", ""), "command": json.dumps(info.get("command", [])),
                     "policy_sha256": info.get("policy_sha256", {}).get(row["method"], "")})
        ep = pd.read_csv(folder / "episodes.csv")
        ep.insert(0, "policy", policy)
        ep.insert(0, "run", run)
        episodes.append(ep)
    out.mkdir(parents=True, exist_ok=True)
    _first(pd.DataFrame(rows), "run", "policy").to_csv(out / "tables.csv", index=False)
    pd.concat(episodes, ignore_index=True).to_parquet(out / "episodes.parquet", compression="zstd", index=False)
    return out


def pack_episodes(folder: Path) -> Path:
    """A committed comparison's per-trial rows as ``episodes.parquet`` (zstd) in place of its episodes.csv, the same
    values (checked) in less than half the bytes. ``python -m analysis.condense --episodes FOLDER ...``."""
    rows = pd.read_csv(folder / "episodes.csv")
    out = folder / "episodes.parquet"
    rows.to_parquet(out, compression="zstd", index=False)
    pd.testing.assert_frame_equal(pd.read_parquet(out), rows)
    (folder / "episodes.csv").unlink()
    return out


#: per-step columns kept at float32's precision (see the module docstring) or not rounded at all (rewards, weights)
_UNROUNDED = ("y", "y_ref", "solve_time_s", "reward")
_UNROUNDED_PREFIXES = ("q_", "r_")


def shrink_steps(path: Path, drop: tuple[str, ...] = ()) -> Path:
    """Rewrite a per-step log (steps.parquet, vehicles.parquet) without the ``drop`` columns, smaller (zstd 19)."""
    d = pd.read_parquet(path)
    d = d[[c for c in d.columns if c not in drop]].copy()
    for c in d.columns:
        if d[c].dtype == np.float64:
            d[c] = d[c].astype(np.float32)
            if c.startswith("lidar"):
                d[c] = d[c].round(2)
            elif c not in _UNROUNDED and not c.startswith(_UNROUNDED_PREFIXES):
                d[c] = d[c].round(3)
        elif c.startswith("plan_"):
            d[c] = [None if v is None else np.round(np.asarray(v, dtype=np.float32)[::5], 3) for v in d[c]]
    d.to_parquet(path, compression="zstd", compression_level=19, index=False)
    return path


def _first(df: pd.DataFrame, *cols: str) -> pd.DataFrame:
    return df[[*cols, *(c for c in df.columns if c not in cols)]]


if __name__ == "__main__":
    if sys.argv[1:2] == ["--steps"]:
        print(shrink_steps(Path(sys.argv[2]), tuple(sys.argv[3:])))
    elif sys.argv[1:2] == ["--episodes"]:
        for folder in sys.argv[2:]:
            print(pack_episodes(Path(folder)))
    elif sys.argv[1:2] == ["--collect"]:
        pairs = [a.split("=", 1) for a in sys.argv[3:]]
        print(collect({tuple(key.split(":", 1)): Path(folder) for key, folder in pairs}, Path(sys.argv[2])))
    else:
        for arg in sys.argv[1:]:
            for run in condense(Path(arg)):
                print(run)
