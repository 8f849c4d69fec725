"""The shipped-policy rule, one for both learners (docs/training.md; written 2026-12-21, before any candidate was
evaluated on the test block; it replaces ours' references-gated rule of 0.2 and Vanilla-RL's best-of-seeds-0-2,
in git at 394ee38): of a learner's selected policies over its recipe's seeds, the one with the highest validation
success in its run's ``evals.csv``; exact ties go to the higher success on its run's tie-break episodes (a run
that had none ranks after one that had), then to the lower seed. It reads no test-block number.

Run: ``.venv/bin/python analysis/ship_rule.py STUDY [STUDY ...] [--ship]`` (studies of run folders, as ``make
study`` leaves them): prints the ranking; ``--ship`` runs ``latent_mpc ship`` on the winner's selected policy.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import pandas as pd


def ranking(studies: list[Path]) -> pd.DataFrame:
    """One row per run of ``studies`` (its selected policy), best first by the rule; refused when the runs are
    of more than one method."""
    rows = []
    for study in studies:
        for run in sorted(p for p in Path(study).iterdir() if (p / "evals.csv").exists()):
            side = json.loads((run / "best_policy.json").read_text())
            ev = pd.read_csv(run / "evals.csv").set_index("step")
            tb = pd.read_csv(run / "tiebreaks.csv") if (run / "tiebreaks.csv").exists() else pd.DataFrame()
            tb = tb[tb.selected.astype(bool)] if len(tb) else tb
            rows.append({"study": str(study), "run": run.name, "method": side["method"], "seed": int(side["seed"]),
                         "step": int(side["step"]), "validation_pct": 100 * float(ev.success_rate[side["step"]]),
                         "tiebreak_pct": 100 * float(tb.success_rate.iloc[-1]) if len(tb) else float("nan")})
    df = pd.DataFrame(rows)
    if df.method.nunique() != 1:
        raise SystemExit(f"the rule ranks one learner's runs; these are of {sorted(df.method.unique())}")
    return df.sort_values(["validation_pct", "tiebreak_pct", "seed"], ascending=[False, False, True],
                          na_position="last").reset_index(drop=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("studies", type=Path, nargs="+")
    ap.add_argument("--ship", action="store_true", help="ship the winner (python -m latent_mpc ship)")
    a = ap.parse_args()
    df = ranking(a.studies)
    print(df.round(2).to_string(index=False))
    w = df.iloc[0]
    print(f"ship: {w.run} best_policy (step {w.step}, validation {w.validation_pct:.0f} %)")
    if a.ship:
        cmd = [sys.executable, "-m", "latent_mpc", "ship", str(Path(w.study) / w.run), "--which", "best_policy"]
        subprocess.run(cmd, check=True)


if __name__ == "__main__":
    main()
