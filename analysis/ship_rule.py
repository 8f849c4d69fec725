"""The ship rule of the adopted recipe (docs/training.md): of a study's selected and final policies, those whose
lateral reference varies (y_ref std >= 1 m) and leads more than half of the lane changes (no other crossing
within 2 s) over their own validation episodes are eligible; the eligible one with the highest validation in
its run's evals.csv is shipped. Reads no Table I number.

Each policy's validation episodes with per-step logs must be in ``REFS/<run>-<best_policy|policy>/`` (``python
-m latent_mpc compare --methods ours --policy-ours RUN/WHICH.pt --trials 50 --seed 100000 --traffic simplified
--workers 2 --out REFS/<run>-<which>``). Run: ``.venv/bin/python analysis/ship_rule.py STUDY REFS [--ship]``;
writes ``REFS/candidates.csv``; ``--ship`` runs ``latent_mpc ship`` on the winner.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pandas as pd

from analysis import runs

MIN_Y_REF_STD_M = 1.0  # [m] the learning issue's "uses its references"
MIN_LED_PCT = 50.0  # [%] of isolated lane changes with y_ref already on the new lane's side 1 s before


def candidates(study: Path, refs: Path) -> pd.DataFrame:
    """One row per distinct policy file (a selected policy saved at the final step counts once)."""
    rows = []
    for run in sorted(p for p in study.iterdir() if (p / "evals.csv").exists()):
        ev = pd.read_csv(run / "evals.csv").set_index("step")
        for which in ("best_policy", "policy"):
            r = refs / f"{run.name}-{which}"
            step = json.loads((run / f"{which}.json").read_text())["step"]
            rows.append(dict(run=run.name, which=which, step=step, validation_pct=100 * ev.success_rate[step],
                             rerun_pct=runs.table(r).iloc[0].success_pct, **runs.reference_use(r, "ours").figures))
    df = pd.DataFrame(rows).drop_duplicates(["run", "step"]).reset_index(drop=True)
    return df.assign(eligible=eligible(df))


def eligible(df: pd.DataFrame) -> pd.Series:
    """Whether each policy uses its lateral reference (enough spread, and leading the lane changes)."""
    return (df.y_ref_std_m >= MIN_Y_REF_STD_M) & (df.led_pct > MIN_LED_PCT)


def winner(df: pd.DataFrame) -> pd.Series:
    """The eligible policy with the highest validation; an exact tie is refused (decide it on tie-break episodes)."""
    el = df[eligible(df)]
    top = el[el.validation_pct == el.validation_pct.max()]
    if len(top) != 1:
        raise SystemExit(f"{len(top)} eligible policies share the best validation: decide on tie-break episodes")
    return top.iloc[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("study", type=Path)
    ap.add_argument("refs", type=Path)
    ap.add_argument("--ship", action="store_true", help="ship the winner (python -m latent_mpc ship)")
    a = ap.parse_args()
    df = candidates(a.study, a.refs)
    df.to_csv(a.refs / "candidates.csv", index=False)
    print(df.round(2).to_string(index=False))
    w = winner(df)
    print(f"ship: {w.run} {w.which} (step {w.step}, validation {w.validation_pct:.0f} %)")
    if a.ship:
        cmd = [sys.executable, "-m", "latent_mpc", "ship", str(a.study / w.run), "--which", w.which]
        subprocess.run(cmd, check=True)


if __name__ == "__main__":
    main()
