"""The one place that reads run directories for the notebooks (no parsing code in notebooks).

``pick(kind)`` chooses the run a notebook shows: the directory in ``$LATENT_MPC_<KIND>_RUN`` if set,
else the real results committed under ``analysis/results/`` (``RESULTS``; what a reader and
``make notebooks`` see), else, or with ``LATENT_MPC_EXAMPLES=1`` (CI), the small example in
``analysis/example_runs/<kind>``. ``train_runs()`` lists every training run of the multi-seed study.
"""

from __future__ import annotations

import functools
import json
import math
import os
from dataclasses import dataclass
from itertools import combinations
from pathlib import Path

import numpy as np
import pandas as pd

from latent_mpc.harness.selection import is_finalist, tiebreak_winner

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "analysis" / "example_runs"
RESULTS_DIR = REPO / "analysis" / "results"
KINDS = ("train", "compare", "steps", "noise", "transfer", "references", "plus")
#: The committed real results each kind shows by default. ``train`` is a folder of runs
#: ``<method>-s<seed>`` (ours' recipe study: its adopted ablation ``lrdecay-v50``, seeds 18-20); ``pick('train')`` is
#: the run the shipped ours policy comes from; ``compare`` the release's Table I on the test block. ``steps`` is a small comparison with per-step logs (Table I's first
#: trials), small enough to commit; ``references`` the shipped ours on all of Table I's trials with the
#: per-step columns its references need; ``plus`` the shipped ours-plus on one development trial, with what its
#: perception found.
RESULTS = {"train": "ablations/lrdecay-v50", "compare": "compare-test-e945d39", "steps": "compare-steps",
           "noise": "noise-lrdecay-v50", "transfer": "transfer-lrdecay-v50", "references": "table1-ours-steps",
           "plus": "ours-plus-steps"}
SHIPPED_TRAIN_RUN = "ours-s18"
#: The adopted recipe again, on fresh seeds 21-23 (pre-registered replication; ships nothing).
REPLICATION_STUDY = "ablations/lrdecay-v50-rep"
#: The recipe before the adopted one (a constant learning rate, 20-episode validations) on the same seeds 18-20.
PAIR_STUDY = "ablations/lrdecay-v50-pair"
#: The constant-rate recipe's twelve seeds: 0-8, and 9-11 run with a wider end-of-run tie-break.
CONSTANT_RATE_STUDIES = ("ablations/coll300-lr1e4", "ablations/final10")
#: Vanilla-RL's recipe (the paper's collision cost and learning rate, no temperature floor) on ours' seeds 18-20,
#: the same budget and kind of machine; its seeds 0-2 are ``ablations/vanilla-amd``.
VANILLA_STUDY = "ablations/vanilla-s18-20"
#: The same on the replication's seeds 21-23.
VANILLA_REPLICATION_STUDY = "ablations/vanilla-s21-23"
_MARKER = {"train": "metrics.csv", "compare": "table.csv", "steps": "steps.parquet", "noise": "table.csv",
           "transfer": "table.csv", "references": "steps.parquet",
           "plus": "steps.parquet"}


def _examples() -> bool:
    return os.environ.get("LATENT_MPC_EXAMPLES") == "1"


def pick(kind: str) -> Path:
    """Run directory of ``kind`` (train | compare | steps | noise | transfer | references) for a notebook to show."""
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}")
    env = os.environ.get(f"LATENT_MPC_{kind.upper()}_RUN")
    if env:
        return Path(env)
    real = RESULTS_DIR / RESULTS[kind] / (SHIPPED_TRAIN_RUN if kind == "train" else "")
    if not _examples() and (real / _MARKER[kind]).exists():
        return real
    return EXAMPLES / ("compare" if kind in ("steps", "references") else kind)


def _study_of(run: Path) -> Path | None:
    """The condensed study holding ``run`` (``analysis.condense``: its rows are in the study's runs/evals/
    tables/tiebreaks.csv; its folder is gone, or holds a checkpoint kept on purpose), or None for a run folder."""
    run = Path(run)
    return run.parent if (run.parent / "runs.csv").exists() else None


@functools.lru_cache(maxsize=None)
def _study_rows(study: Path, table: str) -> pd.DataFrame:
    path = study / table
    return pd.read_csv(path) if path.exists() else pd.DataFrame(columns=["run"])


def _rows(run: Path, table: str) -> pd.DataFrame:
    """A condensed run's rows of its study's ``table``, without the run column."""
    rows = _study_rows(_study_of(run), table)
    return rows[rows.run == Path(run).name].drop(columns="run").reset_index(drop=True)


def _csv(run: Path, name: str) -> pd.DataFrame | None:
    """A run's ``name`` table (evals.csv, tiebreaks.csv) from its folder or its condensed study; None if absent."""
    if _study_of(run) is not None:
        rows = _rows(run, name)
        return rows.dropna(axis=1, how="all") if len(rows) else None
    path = Path(run) / name
    return pd.read_csv(path) if path.exists() else None


def sidecar(run: Path, which: str) -> dict | None:
    """The sidecar of a run's ``policy`` or ``best_policy`` (step, sha256, provenance), or None."""
    if _study_of(run) is not None:
        text = _rows(run, "runs.csv")[which].iloc[0]
        return json.loads(text) if isinstance(text, str) and text else None
    path = Path(run) / f"{which}.json"
    return json.loads(path.read_text()) if path.exists() else None


def table1(run: Path, which: str) -> pd.Series | None:
    """The Table I row of a run's final (``policy``) or selected (``best_policy``) policy, or None."""
    if _study_of(run) is not None:
        t = _rows(run, "tables.csv")
        t = t[t.policy == which]
        return t.iloc[0] if len(t) else None
    path = Path(run) / f"table1-{which}" / "table.csv"
    return pd.read_csv(path).iloc[0] if path.exists() else None


def train_runs(study: str = RESULTS["train"]) -> dict[str, Path]:
    """Every run of a multi-seed study by name (``ours-s0``, ``vanilla-rl-s1``, ...): the committed
    results under ``analysis/results/<study>`` (default: the recipe study; ablation studies live in
    ``ablations/<name>``; none if it is not there), or the examples (``ours``, ``vanilla-rl``) with
    ``LATENT_MPC_EXAMPLES=1``."""
    if _examples():
        return {"ours": EXAMPLES / "train", "vanilla-rl": EXAMPLES / "train-vanilla"}
    root = RESULTS_DIR / study
    if (root / "runs.csv").exists():  # condensed (analysis.condense)
        return {name: root / name for name in pd.read_csv(root / "runs.csv").run}
    return {p.name: p for p in sorted(root.iterdir()) if (p / "metrics.csv").exists()} if root.exists() else {}


def config(run: Path) -> dict:
    """The resolved configuration of a run."""
    if _study_of(run) is not None:
        return json.loads(_rows(run, "runs.csv").config.iloc[0])
    return json.loads((Path(run) / "config.json").read_text())


def train_metrics(run: Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(per-episode metrics, periodic evaluations) of a training run, with rolling rates added; a condensed
    run's per-episode metrics left the tree (empty; git keeps them)."""
    path = Path(run) / "metrics.csv"
    m = pd.read_csv(path) if path.exists() else pd.DataFrame()
    for k in ("success", "collision", "timeout", "off_road"):
        if k in m:
            m[f"{k}_rate_rolling"] = m[k].astype(float).rolling(20, min_periods=1).mean()
    ev = _csv(run, "evals.csv")
    return m, pd.DataFrame() if ev is None else ev


def plot_validation(ax, study: dict[str, Path], fmt: str = "o-", suffix: str | None = "", **style) -> None:
    """Each run's validation success [%] against env steps on ``ax``, labelled with its name and ``suffix``
    (``None``: unlabelled, e.g. grey reference curves); runs without evaluations are skipped."""
    for name, path in study.items():
        ev = train_metrics(path)[1]
        if len(ev):
            ax.plot(ev.step, 100 * ev.success_rate, fmt, label=None if suffix is None else f"{name}{suffix}", **style)


def policy_steps(run: Path, ev: pd.DataFrame | None = None) -> tuple[int, int]:
    """(final, selected) env steps of a run's ``policy.pt`` and ``best_policy.pt``: from their sidecars
    (the sweep evaluates the selected policy only where they differ), else from evals.csv (``ev``
    when given), the last and the first best validation, for runs without sidecars (the CI examples)."""
    ev = train_metrics(run)[1] if ev is None else ev
    fallback = {"policy": int(ev.step.iloc[-1]), "best_policy": int(ev.step[ev.success_rate.idxmax()])}
    side = {w: sidecar(run, w) for w in fallback}
    return tuple(int(side[w]["step"]) if side[w] else fallback[w] for w in ("policy", "best_policy"))


def finalist_pick(run: Path, margin: float = 0.0) -> int:
    """The env step whose policy a run's selection would have made with ``train.finalist_margin`` =
    ``margin`` (at most the run's own: its tiebreaks.csv holds every finalist of a smaller margin too): the
    validations within ``margin`` of the peak, decided on the tie-break episodes where there are several, the
    highest success there winning and the earliest of equals, as ``train`` does. With the run's own margin it
    is best_policy's step; with 0 the rule without finalists, on the same data."""
    ev = train_metrics(run)[1]
    own = config(run)["train"].get("finalist_margin", 0.0)
    if margin > own + 1e-9:
        raise ValueError(f"{run}: margin {margin} is wider than the run's own finalist margin {own}")
    peak = ev.success_rate.max()
    steps = [int(st) for st, r in zip(ev.step, ev.success_rate) if is_finalist(r, peak, margin)]
    if len(steps) <= 1:  # one finalist, or none (every validation at 0 %: best_policy is the first)
        return steps[0] if steps else int(ev.step.iloc[0])
    ties = _csv(run, "tiebreaks.csv")
    ties = ties[ties["round"] == ties["round"].max()].set_index("step").loc[steps]  # the run's last tie-break
    return steps[tiebreak_winner(list(ties.success_rate))]  # steps are in order


def committed_studies() -> list[str]:
    """Every multi-seed study committed under ``analysis/results`` (``ablations/*`` and ``train-*``), by name."""
    found = [f"ablations/{p.name}" for p in sorted((RESULTS_DIR / "ablations").iterdir()) if p.is_dir()]
    found += [p.name for p in sorted(RESULTS_DIR.glob("train-*")) if p.is_dir()]
    return [s for s in found if train_runs(s)]


def study_overview(studies: list[str] | None = None) -> pd.DataFrame:
    """One row per study and method (:func:`study_summary` over its seeds): the seeds, and the means of its
    selected and final policies' Table I success, of the selected policies' collisions and speed (NaN where
    a study evaluated no such policy)."""
    rows = []
    for study in studies or committed_studies():
        df = study_summary(study)
        df = df[df.run.str.contains(r"-s\d+$")]
        for method, g in df.groupby("method", sort=False):
            mean = lambda c: g[c].mean() if c in g else np.nan  # noqa: E731
            rows.append({"study": study.removeprefix("ablations/"), "method": method,
                         "seeds": " ".join(sorted((r.rsplit("-s", 1)[1] for r in g.run), key=int)),
                         "selected_pct": mean("table1_selected_success_pct"),
                         "final_pct": mean("table1_final_success_pct"),
                         "selected_collision_pct": mean("table1_selected_collision_pct"),
                         "selected_speed_mps": mean("table1_selected_mean_speed_mps")})
    return pd.DataFrame(rows)


def study_summary(study: str = RESULTS["train"]) -> pd.DataFrame:
    """One row per run of a study (``train_runs(study)``) and a mean row per method: the validation
    curve, its peak, the selected and final validation (and their sizes in episodes; the selected one is the
    peak unless ``train.finalist_margin`` let a finalist near it win), and the run's Table I evaluation of its
    final (``table1-policy``) and selected (``table1-best_policy``, or the final one where both were saved at the
    same step) policy. Missing evaluations are NaN, so a study still running or the CI examples summarise too."""
    rows = []
    for name, path in train_runs(study).items():
        _, ev = train_metrics(path)
        curve = " / ".join(f"{100 * s:.0f}" for s in ev.success_rate) if len(ev) else ""
        row = {"run": name, "method": name.rsplit("-s", 1)[0], "validation_pct": curve}
        if len(ev):
            final_step, best_step = policy_steps(path, ev)
            at = ev.set_index("step")
            size = at.episodes if "episodes" in at else pd.Series(np.nan, index=at.index)
            row.update(best_step=best_step, best_pct=100 * at.success_rate.get(best_step, np.nan),
                       peak_pct=100 * ev.success_rate.max(),
                       best_episodes=size.get(best_step, np.nan), final_step=final_step,
                       final_pct=100 * ev.success_rate.iloc[-1], final_episodes=size.iloc[-1])
        for which, side in (("final", "policy"), ("selected", "best_policy")):
            r = table1(path, side)
            if which == "selected" and r is None and len(ev) and row["best_step"] == row["final_step"]:
                r = table1(path, "policy")
            if r is not None:
                row.update({f"table1_{which}_{k}": r[k] for k in ("success_pct", "collision_pct", "timeout_pct",
                                                                 "mean_speed_mps", "converged_pct")})
        rows.append(row)
    df = pd.DataFrame(rows)
    if not len(df):
        return df
    counts = ["best_step", "final_step", "best_episodes", "final_episodes"]  # not averaged over seeds
    means = df.drop(columns=counts, errors="ignore").groupby("method").mean(numeric_only=True)
    means = means.reset_index().assign(run=lambda m: m.method + " mean")
    return pd.concat([df, means], ignore_index=True)


def validation_vs_table1(method: str = "ours", episodes: int | None = 20) -> pd.DataFrame:
    """Every committed ``method`` policy with both a validation of ``episodes`` episodes (None: any number)
    and a Table I evaluation, one row each: the recipe studies (``train-*``) and every ``ablations/<study>``,
    final and selected policies of their ``study_summary`` (a selected policy saved at the final step counts
    once), policy files seen in two studies (by their sidecars' sha256, e.g. ``eval2500`` re-using
    ``recipe-amd``'s) once. What a validation of that size predicts of Table I, the question checkpoint
    selection rests on."""
    studies = sorted(p.name for p in RESULTS_DIR.glob("train-*")) + sorted(
        f"ablations/{p.name}" for p in (RESULTS_DIR / "ablations").glob("*"))
    keys = [f"table1_{w}_{k}" for w in ("final", "selected") for k in ("success_pct", "collision_pct")]
    rows, seen = [], set()
    for study in studies:
        paths = train_runs(study)
        summary = study_summary(study).reindex(columns=["run", "method", "best_step", "best_pct", "best_episodes",
                                                         "final_step", "final_pct", "final_episodes", *keys])
        for r in summary[(summary.method == method) & summary.run.isin(paths)].itertuples():
            for which, side, step, pct, size in (("final", "policy", r.final_step, r.final_pct, r.final_episodes),
                                                 ("selected", "best_policy", r.best_step, r.best_pct, r.best_episodes)):
                success, collision = (getattr(r, f"table1_{which}_{k}") for k in ("success_pct", "collision_pct"))
                if (which == "selected" and step == r.final_step) or pd.isna(success) or pd.isna(pct):
                    continue
                if episodes is not None and size != episodes:
                    continue
                sha = (sidecar(paths[r.run], side) or {}).get("sha256")
                key = sha or f"{paths[r.run]}/{side}"
                if key in seen:
                    continue
                seen.add(key)
                rows.append({"study": study, "run": r.run, "which": which, "step": int(step), "validation_pct": pct,
                             "validation_episodes": int(size), "table1_success_pct": success,
                             "table1_collision_pct": collision})
    return pd.DataFrame(rows, columns=["study", "run", "which", "step", "validation_pct", "validation_episodes",
                                       "table1_success_pct", "table1_collision_pct"])


def stable_curve_odds(p: float, episodes: int, evaluations: int, tol_pts: float = 10.0) -> float:
    """Probability that a policy of constant success rate ``p`` shows its last of ``evaluations``
    validations (``episodes`` each, independent binomials) within ``tol_pts`` points of the best one:
    sum over x of P(last = x) * P(one validation <= x + tol)^(evaluations - 1). The chance that a curve with
    no trend at all passes the learning issue's "last within 10 points of best" test."""
    k = np.arange(episodes + 1)
    pmf = np.array([math.comb(episodes, int(i)) for i in k]) * p ** k * (1 - p) ** (episodes - k)
    cdf = np.cumsum(pmf)
    within = np.minimum(k + int(np.floor(tol_pts / 100 * episodes + 1e-9)), episodes)
    return float(np.sum(pmf * cdf[within] ** (evaluations - 1)))


#: The learning issue's bar on k training seeds' Table I evaluations (simplified traffic, 100 trials each).
BAR = {"seed_success_min_pct": 85.0, "success_min_pct": 90.0, "collision_max_pct": 10.0, "timeout_max_pct": 2.0,
       "speed_min_mps": 7.5, "curve_drop_max_pts": 10.0}


def bar_subsets(study: str | tuple[str, ...] = RESULTS["train"], which: str = "selected", k: int = 3) -> pd.DataFrame:
    """Every k-seed subset of a study's ours runs checked against the learning issue's bar (``BAR``) with
    their ``which`` (selected | final) policies: each seed >= 85 % success, the means >= 90 % success, <= 10 %
    collisions, <= 2 % time-outs, >= 7.5 m/s, and each curve's last validation within 10 points of its best
    (``study_summary``'s peak and final validation). One row per subset, a column per part and ``passes``; how
    often a study's seed draws meet the bar (several studies of one setting, e.g. a recipe's seeds run in two
    studies, pool their runs; two runs of one name are refused, one run listed twice counts once), so a
    pass or a miss on the study's own three seeds reads against its seed-to-seed spread."""
    parts = ["seeds_ok", "mean_ok", "collision_ok", "timeout_ok", "speed_ok", "curves_ok"]
    columns = ["seeds", "success_pct", "min_success_pct", "collision_pct", "timeout_pct", "speed_mps",
               "max_curve_drop_pts", *parts, "passes"]
    studies, paths = ((study,) if isinstance(study, str) else tuple(study)), {}
    for s in studies:
        for name, path in train_runs(s).items():
            if paths.setdefault(name, path) != path:
                raise ValueError(f"runs named alike in {study}: {name} is {paths[name]} and {path}")
    # one run seen through two studies (the CI examples stand in for every study) counts once
    summary = pd.concat([study_summary(s) for s in studies]).drop_duplicates("run")
    if not len(summary):
        return pd.DataFrame(columns=columns)
    runs = summary[(summary.method == "ours") & ~summary.run.str.endswith(" mean")].set_index("run")
    col = {p: f"table1_{which}_{p}" for p in ("success_pct", "collision_pct", "timeout_pct", "mean_speed_mps")}
    rows = []
    by_seed = lambda name: (len(name), name)  # noqa: E731  ours-s2 before ours-s10
    for names in combinations(sorted(runs.index, key=by_seed), k):
        t = runs.loc[list(names)]
        row = {"seeds": " ".join(n.rsplit("-s", 1)[1] for n in names),
               "success_pct": t[col["success_pct"]].mean(), "min_success_pct": t[col["success_pct"]].min(),
               "collision_pct": t[col["collision_pct"]].mean(), "timeout_pct": t[col["timeout_pct"]].mean(),
               "speed_mps": t[col["mean_speed_mps"]].mean(), "max_curve_drop_pts": (t.peak_pct - t.final_pct).max()}
        row.update(seeds_ok=row["min_success_pct"] >= BAR["seed_success_min_pct"],
                   mean_ok=row["success_pct"] >= BAR["success_min_pct"],
                   collision_ok=row["collision_pct"] <= BAR["collision_max_pct"],
                   timeout_ok=row["timeout_pct"] <= BAR["timeout_max_pct"],
                   speed_ok=row["speed_mps"] >= BAR["speed_min_mps"],
                   curves_ok=row["max_curve_drop_pts"] <= BAR["curve_drop_max_pts"] + 1e-9)
        row["passes"] = all(row[c] for c in parts)
        rows.append(row)
    return pd.DataFrame(rows, columns=columns)


def table(run: Path) -> pd.DataFrame:
    """table.csv of a compare / noise / transfer run."""
    return pd.read_csv(Path(run) / "table.csv")


def episodes(run: Path) -> pd.DataFrame:
    """One row per trial: a run's episodes.csv, or the episodes.parquet a committed results folder keeps instead
    (``analysis.condense --episodes``)."""
    packed = Path(run) / "episodes.parquet"
    return pd.read_parquet(packed) if packed.exists() else pd.read_csv(Path(run) / "episodes.csv")


def outcome_changes(before: Path, after: Path) -> pd.DataFrame:
    """Per method, how the trials two comparison runs share (same method and seed) ended in each: same
    outcome, success only before, success only after (``reason`` decides), and each run's success %."""
    a, b = episodes(before), episodes(after)
    both = a.merge(b, on=["method", "seed"], suffixes=("_before", "_after"))
    rows = []
    for method, g in both.groupby("method", sort=False):
        rows.append({"method": method, "trials": len(g),
                     "same_outcome": int((g.reason_before == g.reason_after).sum()),
                     "success_only_before": int((g.success_before & ~g.success_after).sum()),
                     "success_only_after": int((~g.success_before & g.success_after).sum()),
                     "success_before_pct": 100 * g.success_before.mean(),
                     "success_after_pct": 100 * g.success_after.mean()})
    return pd.DataFrame(rows)


def steps(run: Path, columns: list[str] | None = None) -> pd.DataFrame:
    """Per-step log (steps.parquet) of a rollout or compare run."""
    return pd.read_parquet(Path(run) / "steps.parquet", columns=columns)


def solve_times(run: Path) -> pd.DataFrame:
    """Long table (method, solve_time_s, mpc_success) of every MPC solve in a compare run."""
    s = steps(run, ["method", "solve_time_s", "mpc_success"])
    return s[np.isfinite(s.solve_time_s)].reset_index(drop=True)


def references_vs_traffic(run: Path, method: str = "ours") -> pd.DataFrame:
    """Per step of ``method``: the learned x_ref relative to the ego and the nearest car ahead (Fig. 5).

    Columns: dx_ref, y_ref, y_ego, gap_ahead (nearest lidar reading within +-5 deg), situation
    ('free' when gap_ahead > 30 m, 'following' otherwise), and the eight z components.
    """
    s = steps(run)
    s = s[(s.method == method) & np.isfinite(s.x_ref)].copy()
    lid = config(run)["env"]["lidar"]
    n, fov = lid["beams"], lid["fov_deg"]  # a committed log may keep only the centre beams
    centre = [f"lidar_{i}" for i in range(n) if abs(-fov / 2 + fov * i / max(n - 1, 1)) <= 5]
    centre = [c for c in centre if c in s.columns]
    s["gap_ahead"] = s[centre].min(axis=1)
    s["dx_ref"] = s.x_ref - s.x
    s["y_ego"] = s.y
    s["situation"] = np.where(s.gap_ahead > 30.0, "free", "following")
    return s[["episode", "t", "dx_ref", "y_ref", "y_ego", "psi_ref", "v_ref", "gap_ahead", "situation", "v"]]


def perceived(run: Path, method: str = "ours-plus") -> pd.DataFrame:
    """Per step of ``method``: how many objects its perception found in the lidar scan (``seen``; its MPC keeps clear
    of the ``mpc.perceived_obstacles`` nearest) and the distance from the ego to the nearest one's centre
    (``nearest_seen_m``, NaN without any) [m]."""
    s = steps(run, ["method", "episode", "t", "X", "Y", "seen_X", "seen_Y"])
    s = s[s.method == method]
    boxes = lambda v: np.asarray(v if isinstance(v, (list, np.ndarray)) else [], dtype=float)  # noqa: E731 (reset: NaN)
    dist = [np.hypot(boxes(sx) - x, boxes(sy) - y) for x, y, sx, sy in zip(s.X, s.Y, s.seen_X, s.seen_Y)]
    return pd.DataFrame({"episode": s.episode.to_numpy(), "t": s.t.to_numpy(), "seen": [len(d) for d in dist],
                         "nearest_seen_m": [d.min() if len(d) else np.nan for d in dist]})


def lane_change_episode(ref: pd.DataFrame) -> int:
    """The episode (of a :func:`references_vs_traffic` table) whose ego moved farthest sideways: an
    overtake, where the learned y_ref should lead the ego into the free lane."""
    if not len(ref):
        return 0
    span = ref.groupby("episode").y_ego.agg(lambda y: y.max() - y.min())
    return int(span.idxmax())


def reference_leads(ref: pd.DataFrame, lane_width_m: float, lanes: int, step_s: float,
                    before_s: float = 1.0, isolated_s: float = 0.0) -> pd.DataFrame:
    """One row per lane change of the ego (its centre crossing a lane boundary) in a
    :func:`references_vs_traffic` table: how far the learned y_ref led the ego toward the new lane
    ``before_s`` earlier (``lead_m`` > 0: y_ref was already on the new lane's side of the ego). With
    ``isolated_s`` > 0 only crossings with no other crossing of the episode within that time [s] are
    kept: an ego weaving along a boundary crosses it back and forth, which is not a lane change."""
    bounds = (np.arange(1, lanes) - lanes / 2) * lane_width_m  # lane boundaries, lateral offsets [m]
    k = int(round(before_s / step_s))
    rows = []
    for ep, e in ref.groupby("episode"):
        y, yr = e.y_ego.to_numpy(), e.y_ref.to_numpy()
        for b in bounds:
            for i in np.flatnonzero(np.sign(y[1:] - b) != np.sign(y[:-1] - b)) + 1:
                if i >= k:
                    side = np.sign(y[i] - y[i - 1])
                    rows.append({"episode": ep, "t": e.t.iloc[i], "boundary_m": b,
                                 "lead_m": side * (yr[i - k] - y[i - k])})
    out = pd.DataFrame(rows, columns=["episode", "t", "boundary_m", "lead_m"]).sort_values(["episode", "t"])
    return isolated(out.reset_index(drop=True), isolated_s)


def isolated(crossings: pd.DataFrame, isolated_s: float) -> pd.DataFrame:
    """The rows of a :func:`reference_leads` table with no other crossing of their episode within
    ``isolated_s`` [s] (all of them for ``isolated_s`` <= 0)."""
    if isolated_s <= 0 or not len(crossings):
        return crossings
    gap = crossings.groupby("episode").t
    return crossings[~((gap.diff() < isolated_s) | (-gap.diff(-1) < isolated_s))].reset_index(drop=True)


@dataclass(frozen=True)
class ReferenceUse:
    """Whether a run's learned lateral reference is used (the learning issue's test and the ship rule's)."""

    ref: pd.DataFrame  # :func:`references_vs_traffic`
    crossings: pd.DataFrame  # every lane-boundary crossing of the ego (:func:`reference_leads`)
    lane_changes: pd.DataFrame  # the crossings with no other within ``isolated_s``

    @property
    def figures(self) -> dict[str, float]:
        """y_ref's std and mean [m] over every step; the lane changes, the share led [%] and the median lead [m]."""
        lead = self.lane_changes.lead_m
        return {"y_ref_std_m": self.ref.y_ref.std(), "y_ref_mean_m": self.ref.y_ref.mean(),
                "lane_changes": len(lead), "led_pct": 100 * (lead > 0).mean(), "lead_median_m": lead.median()}


def reference_use(run: Path, method: str = "ours", isolated_s: float = 2.0) -> ReferenceUse:
    """:class:`ReferenceUse` of a run with per-step logs, its lanes and step read from its own config."""
    ref = references_vs_traffic(run, method)
    env = config(run)["env"]
    lane = (env["road"]["lane_width_m"], env["road"]["lanes"], env["step_s"])
    crossings = reference_leads(ref, *lane)
    return ReferenceUse(ref, crossings, isolated(crossings, isolated_s))


def scenario_tables(folders: list[str]) -> pd.DataFrame:
    """The comparison tables among ``folders`` (under analysis/results) run on the test block, one row per
    scenario and method: success with its interval, collisions, speed and how often the MPC converged; the
    scenario read from each run's config."""
    rows = []
    for folder in folders:
        run = RESULTS_DIR / folder
        cfg = config(run)
        if cfg.get("eval", {}).get("split") != "test":
            continue
        t = table(run)
        t.insert(0, "scenario", cfg["env"].get("scenario", "ring"))
        rows.append(t[["scenario", "method", "success_pct", "success_ci_low_pct", "success_ci_high_pct",
                       "collision_pct", "mean_speed_mps", "converged_pct"]])
    return pd.concat(rows, ignore_index=True)
