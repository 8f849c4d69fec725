"""The analysis notebooks: committed executed on the real results (a reader sees the figures without
running anything), and each executes headless on the small example runs and draws its figures."""

import json
import shutil
from pathlib import Path

import nbformat
import numpy as np
import pytest
from nbclient import NotebookClient

NB_DIR = Path(__file__).resolve().parents[1] / "analysis"
NOTEBOOKS = sorted(NB_DIR.glob("0*.ipynb"))


def _figures(nb) -> int:
    return sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.outputs)


def _errors(nb) -> list:
    return [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]


def test_there_are_five_notebooks():
    assert [p.name[:2] for p in NOTEBOOKS] == ["01", "02", "03", "04", "05"]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_committed_notebook_is_executed_with_its_figures(path):
    nb = nbformat.read(path, as_version=4)
    code = [c for c in nb.cells if c.cell_type == "code"]
    assert all(c.execution_count is not None for c in code), "commit notebooks executed (make notebooks)"
    assert not _errors(nb) and _figures(nb) >= 1
    blank = [i for i, c in enumerate(nb.cells) if c.cell_type == "code" and "plt.subplots" in c.source
             and not any("image/png" in o.get("data", {}) for o in c.outputs)]
    assert not blank, f"cells {blank} draw a figure that is not shown (a backend switched after %matplotlib inline?)"
    assert "example_runs" not in str(nb), "the committed notebook shows the tiny examples, not the real results"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_executes_and_plots_on_the_examples(path, monkeypatch, tmp_path):
    monkeypatch.setenv("LATENT_MPC_EXAMPLES", "1")
    nb = nbformat.read(path, as_version=4)
    for c in nb.cells:
        if c.cell_type == "code":
            c.outputs, c.execution_count = [], None
    NotebookClient(nb, timeout=300, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    assert not _errors(nb)
    assert _figures(nb) >= 1, "a notebook shows at least one figure"


def test_study_summary_reads_each_run_and_averages_per_method(tmp_path, monkeypatch):
    """A study of two ours runs: curves, the selected policy's Table I (its own, or the final one's
    where both are the same step: by the policies' sidecars, else by evals.csv) and one mean row per method."""
    from analysis import runs

    monkeypatch.delenv("LATENT_MPC_EXAMPLES", raising=False)
    monkeypatch.setattr(runs, "RESULTS_DIR", tmp_path)
    head = "step,success_rate\n"
    table = "method,success_pct,collision_pct,timeout_pct,mean_speed_mps,converged_pct\nours,{},{},0,8.5,100\n"
    for name, curve, final, selected in (("ours-s0", "5000,0.6\n10000,0.2\n", 50, 70),
                                         ("ours-s1", "5000,0.1\n10000,0.4\n", 30, None)):
        run = tmp_path / "st" / name
        (run / "table1-policy").mkdir(parents=True)
        (run / "metrics.csv").write_text("step,success,collision,timeout,off_road\n1,False,False,False,False\n")
        (run / "evals.csv").write_text(head + curve)
        (run / "table1-policy" / "table.csv").write_text(table.format(final, 100 - final))
        if selected is not None:  # ours-s0 selected its 5k checkpoint (sidecars say so)
            (run / "table1-best_policy").mkdir()
            (run / "table1-best_policy" / "table.csv").write_text(table.format(selected, 100 - selected))
            for side, step in (("policy", 10000), ("best_policy", 5000)):
                (run / f"{side}.json").write_text(json.dumps({"step": step}))
        # ours-s1 has no sidecars and no selected table: its best validation (40 % at 10k) is its final one
    df = runs.study_summary("st").set_index("run")
    assert df.loc["ours-s0", "validation_pct"] == "60 / 20"
    assert (df.loc["ours-s0", "best_step"], df.loc["ours-s0", "best_pct"]) == (5000, 60)
    assert df.loc["ours-s1", "table1_selected_success_pct"] == 30  # best = final step: the final table
    assert df.loc["ours-s0", "table1_selected_success_pct"] == 70
    assert df.loc["ours mean", "table1_final_success_pct"] == 40
    assert df.loc["ours mean", "table1_selected_success_pct"] == 50


def test_validation_vs_table1_counts_each_policy_file_once(tmp_path, monkeypatch):
    """Final and selected policies of the recipe studies and the ablations, each with the validation at its
    own step; a selected policy saved at the final step, and a file another study re-uses (same sha256), once;
    validations of another size than asked for left out."""
    from analysis import runs

    monkeypatch.delenv("LATENT_MPC_EXAMPLES", raising=False)
    monkeypatch.setattr(runs, "RESULTS_DIR", tmp_path)
    table = "method,success_pct,collision_pct,timeout_pct,mean_speed_mps,converged_pct\nours,{},{},0,8.0,100\n"

    def run(study, name, curve, sides, episodes=20):  # sides: {"policy" | "best_policy": (step, sha256, Table I success)}
        d = tmp_path / study / name
        d.mkdir(parents=True)
        (d / "metrics.csv").write_text("step,success,collision,timeout,off_road\n1,False,False,False,False\n")
        (d / "evals.csv").write_text("step,episodes,success_rate\n" + curve.replace(",", f",{episodes},"))
        for side, (step, sha, success) in sides.items():
            (d / f"{side}.json").write_text(json.dumps({"step": step, "sha256": sha}))
            (d / f"table1-{side}").mkdir()
            (d / f"table1-{side}" / "table.csv").write_text(table.format(success, 100 - success))

    run("train-x", "ours-s0", "5000,0.9\n10000,0.5\n", {"policy": (10000, "a", 60), "best_policy": (5000, "b", 80)})
    run("train-x", "ours-s1", "5000,0.3\n10000,0.7\n", {"policy": (10000, "c", 75), "best_policy": (10000, "c", 75)})
    run("ablations/again", "ours-s0", "5000,0.9\n10000,0.5\n", {"policy": (10000, "a", 60)})  # re-used file
    run("ablations/vanilla", "vanilla-rl-s0", "5000,0.4\n", {"policy": (5000, "d", 40)})
    run("ablations/v50", "ours-s0", "5000,0.86\n", {"policy": (5000, "e", 84)}, episodes=50)
    df = runs.validation_vs_table1()
    got = sorted(zip(df.study, df.run, df.which, df.validation_pct, df.table1_success_pct))
    assert got == [("train-x", "ours-s0", "final", 50, 60), ("train-x", "ours-s0", "selected", 90, 80),
                   ("train-x", "ours-s1", "final", 70, 75)]
    assert set(df.validation_episodes) == {20}
    v50 = runs.validation_vs_table1(episodes=50)
    assert list(zip(v50.study, v50.validation_pct, v50.validation_episodes)) == [("ablations/v50", 86, 50)]
    assert len(runs.validation_vs_table1(episodes=None)) == 4
    assert list(runs.validation_vs_table1("vanilla-rl").table1_collision_pct) == [60]


def test_finalist_pick_repeats_the_committed_runs_own_selection(monkeypatch):
    """On every committed run trained with finalists (``final10``) and the recipe's runs with the
    end-of-run tie-break (seeds 6-8), the pick at the run's own margin is the step of its best_policy,
    a margin-0 pick is a peak validation, and a margin wider than the run's is refused."""
    from analysis import runs

    monkeypatch.delenv("LATENT_MPC_EXAMPLES", raising=False)
    checked = 0
    for study, names in (("ablations/final10", None), ("ablations/coll300-lr1e4", ["ours-s6", "ours-s7", "ours-s8"])):
        for name, run in runs.train_runs(study).items():
            if names is not None and name not in names:
                continue
            margin = runs.config(run)["train"].get("finalist_margin", 0.0)
            best = runs.sidecar(run, "best_policy")["step"]
            assert runs.finalist_pick(run, margin) == best, name
            ev = runs.train_metrics(run)[1].set_index("step")
            assert ev.success_rate[runs.finalist_pick(run, 0.0)] == ev.success_rate.max(), name
            with pytest.raises(ValueError, match="wider"):
                runs.finalist_pick(run, margin + 0.05)
            checked += 1
    assert checked >= 4


def test_bar_subsets_checks_every_part_of_the_bar_on_every_seed_triple(tmp_path, monkeypatch):
    """Four ours runs, two of them each failing one part of the bar (a curve, measured from its peak, not from the
    finalist it selected; the time-outs and speed): every
    3-seed subset is checked part by part, none passes the bar as written, and with the curve part loosened
    the one triple whose only miss was its curve passes."""
    from analysis import runs

    monkeypatch.delenv("LATENT_MPC_EXAMPLES", raising=False)
    monkeypatch.setattr(runs, "RESULTS_DIR", tmp_path)
    table = "method,success_pct,collision_pct,timeout_pct,mean_speed_mps,converged_pct\nours,{},{},{},{},100\n"
    # seed: (curve, final Table I success, collisions, time-outs, speed)
    seeds = {0: ("0.5\n0.9\n0.85\n", 95, 5, 0, 7.6), 1: ("0.9\n0.85\n0.95\n", 92, 8, 0, 7.7),
             2: ("0.95\n0.9\n0.8\n", 94, 6, 0, 7.9),    # its curve ends 15 points under its best
             3: ("0.7\n0.8\n0.9\n", 88, 6, 9, 7.2)}     # slow and times out: fails the means it joins
    for s, (curve, success, coll, timeout, speed) in seeds.items():
        run = tmp_path / "st" / f"ours-s{s}"
        (run / "table1-policy").mkdir(parents=True)
        (run / "metrics.csv").write_text("step,success,collision,timeout,off_road\n1,False,False,False,False\n")
        steps = (5000, 10000, 15000)
        (run / "evals.csv").write_text("step,success_rate\n" + "".join(
            f"{st},{v}\n" for st, v in zip(steps, curve.split())))
        (run / "table1-policy" / "table.csv").write_text(table.format(success, coll, timeout, speed))
    for side, step in (("policy", 15000), ("best_policy", 10000)):  # seed 2 selected a finalist under its peak
        (tmp_path / "st" / "ours-s2" / f"{side}.json").write_text(json.dumps({"step": step}))
    df = runs.bar_subsets("st", "final").set_index("seeds")
    assert list(df.index) == ["0 1 2", "0 1 3", "0 2 3", "1 2 3"]
    assert list(df.passes) == [False, False, False, False]
    assert not df.loc["0 1 2", "curves_ok"] and df.loc["0 1 2", "max_curve_drop_pts"] == pytest.approx(15)
    assert df.loc["0 1 2"].drop(["curves_ok", "passes"])[lambda r: r.index.str.endswith("_ok")].all()
    assert not df.loc["0 1 3", "timeout_ok"] and df.loc["0 1 3", "speed_mps"] == pytest.approx(7.5)
    assert df.loc["0 1 3", "speed_ok"] and df.loc["0 1 3", "curves_ok"]
    monkeypatch.setattr(runs, "BAR", {**runs.BAR, "curve_drop_max_pts": 15.0})  # a looser curve part
    assert list(runs.bar_subsets("st", "final").passes) == [True, False, False, False]
    assert runs.bar_subsets("none").empty and "passes" in runs.bar_subsets("none")
    shutil.copytree(tmp_path / "st" / "ours-s3", tmp_path / "more" / "ours-s4")  # a second study of the setting
    assert len(runs.bar_subsets(("st", "more"), "final")) == 10  # 5 seeds choose 3
    assert len(runs.bar_subsets(("st", "st"), "final")) == 4  # the same runs twice count once
    shutil.copytree(tmp_path / "st" / "ours-s3", tmp_path / "more" / "ours-s3")
    with pytest.raises(ValueError, match="ours-s3"):
        runs.bar_subsets(("st", "more"), "final")


def test_stable_curve_odds_is_exact_against_sampling():
    from analysis import runs

    rng = np.random.default_rng(0)
    x = rng.binomial(20, 0.85, size=(400_000, 7))
    sampled = (x[:, -1] >= x.max(axis=1) - 2).mean()  # 10 points of 20 episodes = 2 successes
    assert abs(runs.stable_curve_odds(0.85, 20, 7) - sampled) < 0.004
    assert runs.stable_curve_odds(0.85, 20, 1) == pytest.approx(1.0)
    assert runs.stable_curve_odds(1.0, 20, 7) == pytest.approx(1.0)
    assert runs.stable_curve_odds(0.85, 100, 7) > runs.stable_curve_odds(0.85, 20, 7)


def test_reference_leads_measures_the_lead_and_drops_weaving_with_isolated_s():
    """A clean change to the left lane with y_ref 3.5 m ahead of the move, then the ego weaving across the
    right boundary (three crossings 0.5 s apart, y_ref on the ego): the lead is found on the clean change,
    and ``isolated_s`` keeps only it."""
    import pandas as pd

    from analysis import runs

    t = np.arange(0, 20, 0.1)
    y = np.where(t < 5, 0.0, np.minimum((t - 5) * 1.0, 3.5))  # 0 -> 3.5 m from t = 5 s: crosses +1.75 at 6.75 s
    y_ref = np.where(t < 4, 0.0, 3.5)  # moved 1 s before the ego starts
    weave = (t > 12) & (t < 13.6)
    y = np.where(weave, -1.75 + 0.2 * np.sign(np.sin(2 * np.pi * (t - 12) / 1.0 + 0.1)), np.where(t >= 12, -1.0, y))
    y_ref = np.where(t >= 12, y, y_ref)
    ref = pd.DataFrame({"episode": 0, "t": t, "y_ego": y, "y_ref": y_ref})
    all_ = runs.reference_leads(ref, 3.5, 3, 0.1)
    clean = runs.reference_leads(ref, 3.5, 3, 0.1, isolated_s=2.0)
    assert len(all_) >= 4 and len(clean) == 1
    assert clean.t.iloc[0] == pytest.approx(6.8, abs=0.11) and clean.lead_m.iloc[0] > 1.0


def test_the_ship_rule_ranks_by_validation_then_tie_breaks_then_the_lower_seed(tmp_path):
    """One rule for both learners: the best validation wins; at an exact tie the run whose tie-break episodes went
    better, a run without any after one with them, then the lower seed; another learner's run is refused."""
    import json

    import pandas as pd

    from analysis import ship_rule

    def run(name, seed, evals, step, tiebreak=None, method="vanilla-rl"):
        d = tmp_path / "study" / name
        d.mkdir(parents=True)
        pd.DataFrame({"step": [5000, 10000], "success_rate": evals}).to_csv(d / "evals.csv", index=False)
        (d / "best_policy.json").write_text(json.dumps({"method": method, "seed": seed, "step": step}))
        if tiebreak is not None:
            pd.DataFrame({"round": [1, 1], "step": [5000, 10000], "success_rate": tiebreak,
                          "selected": [tiebreak[0] >= tiebreak[1], tiebreak[0] < tiebreak[1]]}).to_csv(
                d / "tiebreaks.csv", index=False)

    run("vanilla-rl-s21", 21, [0.9, 0.9], 5000, tiebreak=[0.81, 0.78])
    run("vanilla-rl-s19", 19, [0.9, 0.7], 5000)
    run("vanilla-rl-s18", 18, [0.5, 0.9], 10000)
    run("vanilla-rl-s23", 23, [0.95, 0.2], 5000)
    run("vanilla-rl-s20", 20, [0.9, 0.9], 10000, tiebreak=[0.80, 0.84])
    order = ship_rule.ranking([tmp_path / "study"])
    assert list(order.seed) == [23, 20, 21, 18, 19]
    assert order.validation_pct.iloc[0] == 95.0 and order.tiebreak_pct.iloc[1] == 84.0
    run("ours-s1", 1, [1.0, 0.2], 5000, method="ours")
    with pytest.raises(SystemExit, match="one learner"):
        ship_rule.ranking([tmp_path / "study"])


def test_a_condensed_study_reads_as_its_run_folders(tmp_path, monkeypatch):
    """analysis.condense: the recipe study (still in folders) condensed into its four tables gives the
    notebooks the same summaries, curves, configurations, selections and bar checks as its run folders."""
    import shutil

    import pandas as pd

    from analysis import runs
    from analysis.condense import condense

    monkeypatch.delenv("LATENT_MPC_EXAMPLES", raising=False)
    study = runs.RESULTS["train"]
    folders = runs.train_runs(study)
    copy = tmp_path / "results"
    shutil.copytree(runs.RESULTS_DIR / study, copy / "s")
    for run in condense(copy / "s"):
        shutil.rmtree(run)
    assert sorted(p.name for p in (copy / "s").iterdir()) == ["evals.csv", "runs.csv", "tables.csv", "tiebreaks.csv"]
    monkeypatch.setattr(runs, "RESULTS_DIR", copy)
    condensed = runs.train_runs("s")
    assert list(condensed) == list(folders) and not any(p.exists() for p in condensed.values())  # folders gone
    after = runs.study_summary("s")
    monkeypatch.setattr(runs, "RESULTS_DIR", runs.REPO / "analysis" / "results")
    pd.testing.assert_frame_equal(runs.study_summary(study), after)
    for name in folders:
        assert runs.config(condensed[name]) == runs.config(folders[name])
        assert runs.policy_steps(condensed[name]) == runs.policy_steps(folders[name])
        assert runs.sidecar(condensed[name], "policy") == runs.sidecar(folders[name], "policy")
        pd.testing.assert_frame_equal(runs.train_metrics(condensed[name])[1], runs.train_metrics(folders[name])[1])
