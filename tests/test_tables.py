"""make tables: the README's and docs' result tables agree with the committed results they name."""

import json

import pandas as pd
import pytest

from analysis import tables


def test_every_generated_table_and_the_manifest_agree_with_their_results():
    assert tables.main(["--check"]) == 0, "a table block or MANIFEST.csv is stale: run make tables"
    assert tables.pages() == tables.pages()  # idempotent: the same results give the same pages


def test_the_manifest_names_each_row_with_its_revision_machine_and_policy_hashes():
    rows = pd.read_csv(tables.MANIFEST)
    for name, (folder, _) in tables.TABLES.items():
        info = json.loads((tables.RESULTS / folder / "run.json").read_text())
        got = rows[rows.table == name]
        assert len(got) == len(pd.read_csv(tables.RESULTS / folder / "table.csv"))
        assert set(got.git_revision) == {info["git_revision"]} and set(got.machine) == {info["machine"]}
        learned = got[got.method.isin(["ours", "vanilla-rl"])]
        assert (learned.policy_sha256.str.len() == 64).all()
    seeds = rows[rows.table.str.startswith("seeds: ")]  # the README's methods over training seeds
    assert len(seeds) == 2 * sum(len(tables.train_runs(s)) for st in tables.SEED_ROWS.values() for s in st)
    assert (seeds.policy_sha256.str.len() == 64).all() and (seeds.git_revision.str.len() >= 40).all()
    test = rows[rows.table.str.startswith("seeds-test: ")]  # the same on the test block, one revision and machine
    assert len(test) == sum(len(pd.read_csv(tables.RESULTS / f / "tables.csv")) for f in tables.TEST_SEED_ROWS.values())
    assert (test.policy_sha256.str.len() == 64).all() and test.git_revision.nunique() == test.machine.nunique() == 1


def test_seeds_on_the_test_block_from_two_kinds_of_machine_or_of_unkept_policies_are_refused(tmp_path, monkeypatch):
    kept = tmp_path / "policies"
    kept.mkdir()
    (kept / "ours-s1-policy.pt").write_bytes(b"a policy")
    sha = tables.sha256_file(kept / "ours-s1-policy.pt")
    for folder, machine in (("a", "AMD EPYC; numpy SIMD X86_V3"), ("b", "AMD EPYC; numpy SIMD X86_V3, AVX512_SKX")):
        (tmp_path / folder).mkdir()
        pd.DataFrame([{"run": "ours-s1", "policy": "policy", "git_revision": "ab" * 20, "machine": machine,
                       "command": "[]", "policy_sha256": sha}]).to_csv(tmp_path / folder / "tables.csv", index=False)
    monkeypatch.setattr(tables, "RESULTS", tmp_path)
    monkeypatch.setattr(tables, "SEED_POLICIES", kept)
    monkeypatch.setattr(tables, "TEST_SEED_ROWS", {"x": "a", "y": "b"})
    with pytest.raises(tables.TableError, match="more than one machine"):
        tables.test_seed_policies()
    monkeypatch.setattr(tables, "TEST_SEED_ROWS", {"x": "a"})
    assert len(tables.test_seed_policies()) == 1
    (kept / "ours-s1-policy.pt").write_bytes(b"another policy")  # the file evaluated is no longer kept
    with pytest.raises(tables.TableError, match="no policy in .* has the sha256 of a/ours-s1 final"):
        tables.test_seed_policies()


def test_a_block_needs_its_markers_and_a_dirty_source_is_refused(tmp_path, monkeypatch):
    assert tables.fill("a\n<!-- table:x -->\nold\n<!-- /table:x -->\nb", "x", "new\n") == \
        "a\n<!-- table:x -->\nnew\n<!-- /table:x -->\nb"
    with pytest.raises(ValueError, match="table:y"):
        tables.fill("no markers", "y", "new\n")
    (tmp_path / "dirty").mkdir()
    (tmp_path / "dirty" / "table.csv").write_text("method\nours\n")
    (tmp_path / "dirty" / "run.json").write_text(json.dumps({"git_revision": "0123abc-dirty"}))
    monkeypatch.setattr(tables, "RESULTS", tmp_path)
    with pytest.raises(tables.TableError, match="dirty"):
        tables._source("dirty")


def test_the_cli_page_is_generated_from_the_current_help():
    from analysis import cli_doc

    assert cli_doc.main(["--check"]) == 0, "docs/cli.md is stale: run make docs"


def test_the_results_tree_is_a_release_within_its_limits():
    """analysis/results keeps what the current release cites: at most 400 files and 5 MB (issue 50); superseded
    folders live in git history (docs/reproducibility.md names the commits)."""
    files = [p for p in tables.RESULTS.rglob("*") if p.is_file()]
    assert len(files) <= 400, f"{len(files)} files under analysis/results"
    assert sum(p.stat().st_size for p in files) <= 5_000_000


def test_the_history_page_lists_every_committed_study_with_its_means():
    from analysis.runs import committed_studies, study_overview

    studies = committed_studies()
    overview = study_overview(studies)
    assert {"ablations/lrdecay-v50", "ablations/recipe-045", "train-floor"} <= set(studies)
    row = overview[(overview.study == "lrdecay-v50") & (overview.method == "ours")].iloc[0]
    assert (row.seeds, round(row.selected_pct, 1), round(row.final_pct, 1)) == ("18 19 20", 91.3, 83.7)  # Training
    page = (tables.REPO / "docs" / "history.md").read_text()
    assert all(f"| `{s.removeprefix('ablations/')}` |" in page for s in studies)
