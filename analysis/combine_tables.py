"""Assemble one table from compare (or noise / transfer) runs on the same trials, one method each,
keeping each run's own rows.

A compare run is deterministic per (method, trial seed), so rows of different runs over the same
trials belong in one table; every source run is recorded in ``sources.json`` with its revision.
Run: ``.venv/bin/python analysis/combine_tables.py OUT METHOD=RUN_DIR [METHOD=RUN_DIR ...]``.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import pandas as pd

from latent_mpc.harness.compare import format_table


def combine(out: Path, sources: dict[str, Path]) -> Path:
    """Write OUT/table.csv, episodes.csv, sources.json and, for a Table I (one row per method),
    table.md from the methods' source runs."""
    out.mkdir(parents=True, exist_ok=True)
    tables, episodes, info = [], [], {}
    seeds = set()
    for method, run in sources.items():
        t = pd.read_csv(run / "table.csv")
        tables.append(t[t.method == method])
        e = pd.read_csv(run / "episodes.csv")
        episodes.append(e[e.method == method])
        seeds.add(tuple(sorted(e[e.method == method].seed)))
        meta = json.loads((run / "run.json").read_text())
        info[method] = {"run": str(run), "git_revision": meta.get("git_revision"), "command": meta.get("command"),
                        "policies": meta.get("policies")}
    if len(seeds) != 1:
        raise ValueError("the source runs did not evaluate the same trial seeds")
    table = pd.concat(tables, ignore_index=True)
    table.to_csv(out / "table.csv", index=False)
    pd.concat(episodes, ignore_index=True).to_csv(out / "episodes.csv", index=False)
    if not table.method.duplicated().any():  # noise / transfer tables have a row per level
        (out / "table.md").write_text(format_table(table) + "\n")
    (out / "sources.json").write_text(json.dumps(info, indent=2) + "\n")
    first = next(iter(sources.values()))
    shutil.copy(first / "config.json", out / "config.json")
    return out


if __name__ == "__main__":
    pairs = dict(a.split("=", 1) for a in sys.argv[2:])
    print(combine(Path(sys.argv[1]), {m: Path(r) for m, r in pairs.items()}))
