"""``make tables``: the README's and docs' result tables, generated from committed results.

Each table lives in its page between ``<!-- table:NAME -->`` and ``<!-- /table:NAME -->``; :data:`TABLES`
names the results folder behind each. A table is the folder's ``table.csv`` (rendered as the comparison
command renders it) under a line saying which command made it, at which revision, on which machine, and
which policies (sha256) it read. ``analysis/results/MANIFEST.csv`` lists every row of every table with the
same provenance. Rebuilding refuses a source whose revision is dirty, and a table whose rows come from
different revisions, machines or policies cannot arise: one table is one folder, written by one command.

Run: ``.venv/bin/python -m analysis.tables`` (writes), ``--check`` (exit 1 when a page or the manifest
differs from what the results say; ``tests/test_tables.py`` runs it).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import re
import sys
from pathlib import Path

import pandas as pd

from analysis.runs import sidecar, study_overview, table1, train_runs
from latent_mpc.atomic import sha256_file
from latent_mpc.harness.compare import format_table
from latent_mpc.harness.stats import over_seeds

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "analysis" / "results"
MANIFEST = RESULTS / "MANIFEST.csv"
#: table name -> (results folder under analysis/results, the pages that show it)
TABLES = {
    "headline": ("compare-test-e945d39", ("README.md", "docs/results.md")),
    "dev": ("compare-dev-e945d39", ("README.md", "docs/results.md")),
    "winding": ("compare-winding-test-49de0f1", ("docs/results.md",)),
    "lanedrop": ("compare-lanedrop-test-5cb9837", ("docs/results.md",)),
    "merge": ("compare-merge-test-3e53226", ("docs/results.md",)),
}
#: blocks made from the committed training studies (``analysis.runs.study_overview``), not from one comparison
STUDY_BLOCKS = {"studies": ("docs/history.md",)}
#: the README's methods over training seeds: row label -> the studies whose seeds it pools
SEED_ROWS = {"ours (0.2)": ("ablations/lrdecay-v50", "ablations/lrdecay-v50-rep"),
             "ours (0.3)": ("ablations/recipe-045",),
             "vanilla-rl (0.2)": ("ablations/vanilla-s18-20", "ablations/vanilla-s21-23")}
SEED_PAGES = ("README.md",)
#: methods over training seeds on the test block: row label -> a collected folder (``analysis.condense --collect``)
TEST_SEED_ROWS = {"ours (0.3)": "recipe-046-test", "ours-plus (0.3)": "plus-046-test",
                  "vanilla-rl (0.3)": "vanilla-046-test"}
#: where the policies behind :data:`TEST_SEED_ROWS` are kept (each row's sha256 must be one of these files')
SEED_POLICIES = REPO / "policies" / "seeds"
COLUMNS = ("table", "method", "success_pct", "collision_pct", "timeout_pct", "mean_speed_mps", "converged_pct",
           "trials", "seeds", "file", "command", "git_revision", "machine", "policy_sha256")


class TableError(RuntimeError):
    """A results folder cannot back a table (missing file, dirty revision)."""


def _source(folder: str) -> tuple[pd.DataFrame, dict]:
    root = RESULTS / folder
    for f in ("table.csv", "run.json"):
        if not (root / f).exists():
            raise TableError(f"{root / f}: missing (the table's source)")
    info = json.loads((root / "run.json").read_text())
    _refuse_dirty(str(info.get("git_revision", "")), str(root))
    return pd.read_csv(root / "table.csv"), info


def _refuse_dirty(revision: str, source: str) -> None:
    if revision.endswith("-dirty"):
        raise TableError(f"{source}: made at a dirty revision ({revision}); tables come from commits")


def _command(info: dict) -> str:
    argv = [a for a in info.get("command", []) if not a.endswith("__main__.py")]
    return "python -m latent_mpc " + " ".join(argv) if argv else "?"


def render(name: str) -> str:
    """The block of table ``name``: provenance line and the table."""
    folder = TABLES[name][0]
    table, info = _source(folder)
    sha = ", ".join(f"{m} `{h[:12]}`" for m, h in sorted(info.get("policy_sha256", {}).items()))
    return (f"`{_command(info)}` at `{info['git_revision'][:12]}` on {info.get('machine', '?')}; "
            f"`analysis/results/{folder}`; policies (sha256) {sha or 'none'}.\n\n{format_table(table)}\n")


def render_studies() -> str:
    """The block of every committed training study: its seeds and the means of its policies on Table I."""
    t = study_overview()
    pct = lambda v, f=".1f": "-" if pd.isna(v) else format(v, f)  # noqa: E731
    lines = ["Made by `analysis.runs.study_overview()` from `analysis/results/` (each study's `tables.csv` or run "
             "folders; the development trials 1000-1099).\n",
             "| study | method | seeds | selected: success % | final: success % | selected: collisions % | "
             "selected: speed m/s |", "|---|---|---|---|---|---|---|"]
    lines += [f"| `{r.study}` | {r.method} | {r.seeds} | {pct(r.selected_pct)} | {pct(r.final_pct)} | "
              f"{pct(r.selected_collision_pct)} | {pct(r.selected_speed_mps, '.2f')} |"
              for r in t.itertuples()]
    return "\n".join(lines) + "\n"


def seed_policies() -> pd.DataFrame:
    """One row per policy behind :data:`SEED_ROWS`: each run's final and selected policy with its Table I
    row (the development trials), the evaluation's command and revision, and the policy file's sha256."""
    rows = []
    for label, studies in SEED_ROWS.items():
        for study in studies:
            for name, run in train_runs(study).items():
                final = sidecar(run, "policy")
                for which, kind in (("policy", "final"), ("best_policy", "selected")):
                    side = sidecar(run, which) or final
                    same = side is not None and side.get("step") == (final or {}).get("step")
                    r = table1(run, which)
                    r = table1(run, "policy") if r is None and same else r
                    if r is None:
                        raise TableError(f"{study}/{name}: no Table I row for its {kind} policy")
                    info = {}
                    if "git_revision" not in r:  # a run folder: the evaluation's own record
                        folder = "policy" if same and which == "best_policy" else which
                        info = json.loads((run / f"table1-{folder}" / "run.json").read_text())
                    command = r["command"] if "command" in r else json.dumps(info.get("command", []))
                    rows.append({"row": label, "study": study, "run": name, "policy": kind,
                                 "success_pct": r.success_pct, "collision_pct": r.collision_pct,
                                 "timeout_pct": r.timeout_pct, "mean_speed_mps": r.mean_speed_mps,
                                 "converged_pct": r.get("converged_pct", float("nan")), "trials": int(r.trials),
                                 "seeds": r.seeds, "git_revision": r.get("git_revision", info.get("git_revision", "")),
                                 "machine": info.get("machine", ""),
                                 "command": _command({"command": json.loads(command)}),
                                 "policy_sha256": side.get("sha256", "")})
    return pd.DataFrame(rows)


def test_seed_policies() -> pd.DataFrame:
    """One row per policy behind :data:`TEST_SEED_ROWS` (each folder's ``tables.csv``), as :func:`seed_policies`;
    refused unless every row was evaluated at one clean revision on one kind of machine, of a policy file kept in
    :data:`SEED_POLICIES` (by sha256)."""
    t = pd.concat([pd.read_csv(RESULTS / folder / "tables.csv").assign(row=label, study=folder)
                   for label, folder in TEST_SEED_ROWS.items()], ignore_index=True)
    for col in ("git_revision", "machine"):
        if t[col].nunique() != 1:
            raise TableError(f"seeds on the test block: rows from more than one {col}: {sorted(t[col].unique())}")
    _refuse_dirty(str(t.git_revision.iloc[0]), "seeds on the test block")
    t["policy"] = t.policy.map({"policy": "final", "best_policy": "selected"})
    t["command"] = [_command({"command": json.loads(c)}) for c in t.command]
    kept = {sha256_file(f) for f in SEED_POLICIES.rglob("*.pt")}
    missing = t[~t.policy_sha256.isin(kept)]
    if len(missing):
        what = ", ".join(f"{r.study}/{r.run} {r.policy} ({r.policy_sha256[:12]})" for r in missing.itertuples())
        raise TableError(f"seeds on the test block: no policy in {SEED_POLICIES} has the sha256 of {what}")
    return t


def render_seeds(t: pd.DataFrame, where: str = "the development trials 1000-1099") -> str:
    """A block of methods over training seeds (means of :func:`seed_policies` or :func:`test_seed_policies` ``t``,
    evaluated on ``where``)."""
    lines = ["Made by `make tables` from the committed studies (`analysis/results/`; every policy's "
             f"sha256 and evaluation in `MANIFEST.csv`); {where}, each seed's policies "
             "selected on validation seeds only; mean [95 % bootstrap interval over seeds], IQM (the interquartile "
             "mean), per seed.\n",
             "| method (release) | studies | seeds | selected: success % | final: success % | "
             "selected: collisions % | selected: speed m/s |", "|---|---|---|---|---|---|---|"]
    for label, g in t.groupby("row", sort=False):
        sel, fin = g[g.policy == "selected"], g[g.policy == "final"]
        seeds = " ".join(r.rsplit("-s", 1)[1] for r in sel.run)
        studies = ", ".join(f"`{x.removeprefix('ablations/')}`" for x in g.study.unique())
        lines.append(f"| {label} | {studies} | {seeds} | {_over_seeds(sel.success_pct)} | "
                     f"{_over_seeds(fin.success_pct)} | {sel.collision_pct.mean():.1f} | "
                     f"{sel.mean_speed_mps.mean():.2f} |")
    return "\n".join(lines) + "\n"


def _over_seeds(values: pd.Series) -> str:
    """A method's success over its seeds: the mean in bold, its 95 % percentile-bootstrap interval over seeds, the
    IQM and the seeds' own values."""
    o = over_seeds(values)
    per = " / ".join(f"{x:.0f}" for x in values)
    return f"**{o['mean']:.1f}** [{o['mean_lo']:.1f}, {o['mean_hi']:.1f}], IQM {o['iqm']:.1f} ({per})"


def _manifest_row(table: str, method: str, r, file: str, command: str, revision: str, machine: str,
                  sha: str) -> list:
    """One MANIFEST.csv line: a table row's figures (``r``) with its provenance."""
    return [table, method, f"{r.success_pct:.0f}", f"{r.collision_pct:.0f}", f"{r.timeout_pct:.0f}",
            f"{r.mean_speed_mps:.2f}", "" if pd.isna(r.converged_pct) else f"{r.converged_pct:.2f}", int(r.trials),
            r.seeds, file, command, revision, machine, sha]


def manifest(seeds: pd.DataFrame, test_seeds: pd.DataFrame) -> str:
    """MANIFEST.csv: one line per row of every table and per policy behind the two seeds blocks (``seeds``:
    :func:`seed_policies`, ``test_seeds``: :func:`test_seed_policies`), with its provenance."""
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(COLUMNS)
    for name, (folder, _) in TABLES.items():
        table, info = _source(folder)
        for r in table.itertuples():
            w.writerow(_manifest_row(name, r.method, r, f"analysis/results/{folder}/table.csv", _command(info),
                                     info["git_revision"], info.get("machine", ""),
                                     info.get("policy_sha256", {}).get(r.method, "")))
    for block, t in (("seeds", seeds), ("seeds-test", test_seeds)):
        for r in t.itertuples():
            w.writerow(_manifest_row(f"{block}: {r.row}, {r.run}, {r.policy}", r.run.rsplit("-s", 1)[0], r,
                                     f"analysis/results/{r.study}", r.command, r.git_revision, r.machine,
                                     r.policy_sha256))
    return out.getvalue()


def fill(text: str, name: str, block: str) -> str:
    """``text`` with the block of table ``name`` replaced (ValueError when its markers are missing)."""
    pattern = re.compile(rf"(<!-- table:{name} -->\n).*?(<!-- /table:{name} -->)", re.S)
    if not pattern.search(text):
        raise ValueError(f"no <!-- table:{name} --> ... <!-- /table:{name} --> block")
    return pattern.sub(lambda m: m.group(1) + block + m.group(2), text)


def pages() -> dict[Path, str]:
    """Every page and the manifest as the committed results make them."""
    seeds, test_seeds = seed_policies(), test_seed_policies()
    blocks = [(name, shown_in, render(name)) for name, (_, shown_in) in TABLES.items()]
    blocks += [("seeds", SEED_PAGES, render_seeds(seeds))]
    where = f"the test block, at `{test_seeds.git_revision[0][:12]}` on {test_seeds.machine[0]}"
    blocks += [("seeds-test", SEED_PAGES, render_seeds(test_seeds, where))]
    blocks += [(name, shown_in, render_studies()) for name, shown_in in STUDY_BLOCKS.items()]
    out: dict[Path, str] = {}
    for name, shown_in, block in blocks:
        for page in shown_in:
            path = REPO / page
            out[path] = fill(out.get(path, path.read_text()), name, block)
    out[MANIFEST] = manifest(seeds, test_seeds)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="only compare; exit 1 on any difference")
    args = ap.parse_args(argv)
    stale = {p: text for p, text in pages().items() if not p.exists() or p.read_text() != text}
    for p, text in stale.items():
        if args.check:
            print(f"{p.relative_to(REPO)} differs from its results: run make tables", file=sys.stderr)
        else:
            p.write_text(text)
            print(f"wrote {p.relative_to(REPO)}")
    return 1 if args.check and stale else 0


if __name__ == "__main__":
    sys.exit(main())
