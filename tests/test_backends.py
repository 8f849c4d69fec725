"""Backends and resumable tables: Ray (a local cluster of 2 worker processes) writes the same tables as
the local pool, survives a killed worker, a SIGKILLed compare resumes to the uninterrupted table, and a
2-seed x 2-setting sweep trains and evaluates end to end."""

import json
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import psutil
import pytest

from latent_mpc.atomic import sha256_file
from latent_mpc.cli import main
from latent_mpc import faults as F

SMALL = ["--episode.max-steps", "30", "--trials", "12", "--seed", "40", "--workers", "2",
         "--methods", "vanilla-rl,hard-mpc"]
TIMING = ["wall_s", "solve_time_mean_s"]
SOLVE_TIMING = ["solve_time_mean_s", "solve_time_median_s", "solve_time_p95_s"]


def _tables(run):
    ep = pd.read_csv(run / "episodes.csv").drop(columns=TIMING)
    tab = pd.read_csv(run / "table.csv").drop(columns=SOLVE_TIMING)
    return ep, tab


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("local") / "cmp"
    assert main(["compare", *SMALL, "--eval.log-steps", "false", "--out", str(out)]) == 0
    return out


@pytest.mark.slow
def test_ray_gives_the_local_tables_even_when_a_worker_is_killed(local_run, tmp_path, monkeypatch):
    pytest.importorskip("ray")
    monkeypatch.setenv(F.KILL_SEED_ENV, "51")  # trial 11 of 12: the worker running it exits
    monkeypatch.setenv(F.MARKER_ENV, str(tmp_path / "killed"))
    out = tmp_path / "cmp"
    assert main(["compare", *SMALL, "--eval.log-steps", "false", "--backend", "ray", "--out", str(out)]) == 0
    assert (tmp_path / "killed").exists()  # a Ray worker process really died mid-run
    for a, b in zip(_tables(out), _tables(local_run)):
        pd.testing.assert_frame_equal(a, b)
    assert len(pd.read_csv(out / "episodes.csv")) == 24 and not (out / "jobs").exists()


@pytest.mark.slow
def test_a_sigkilled_compare_resumes_to_the_uninterrupted_table(local_run, tmp_path):
    out = tmp_path / "cmp"
    cmd = [sys.executable, "-m", "latent_mpc", "compare", *SMALL, "--eval.log-steps", "false", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=os.environ.copy())
    t0 = time.monotonic()
    while not list((out / "jobs").glob("*.pkl")):
        assert proc.poll() is None and time.monotonic() - t0 < 300, "the compare ended before it could be killed"
        time.sleep(0.05)
    workers = psutil.Process(proc.pid).children(recursive=True)
    assert workers, "the compare runs its trials in worker processes"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    gone, alive = psutil.wait_procs(workers, timeout=15)  # a pool worker outlives no killed parent
    assert not alive, f"orphaned workers: {[p.pid for p in alive]}"
    kept = len(list((out / "jobs").glob("*.pkl")))
    assert 1 <= kept < 6 and not (out / "table.csv").exists()
    assert main(["compare", "--resume", str(out), "--workers", "2"]) == 0
    for a, b in zip(_tables(out), _tables(local_run)):
        pd.testing.assert_frame_equal(a, b)


@pytest.mark.slow
def test_a_sigtermed_compare_stops_at_once_and_takes_its_workers(tmp_path):
    """SIGTERM after the first finished trial: the compare exits 143 within seconds, its queued trials cancelled
    and its running ones killed (leaving the pool's block used to wait for all ~11 remaining MPC trials, ~40 s)."""
    out = tmp_path / "cmp"
    cmd = [sys.executable, "-m", "latent_mpc", "compare", "--methods", "hard-mpc", "--episode.max-steps", "200",
           "--trials", "12", "--seed", "40", "--workers", "2", "--eval.log-steps", "false", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=os.environ.copy())
    t0 = time.monotonic()
    while not list((out / "jobs").glob("*.pkl")):
        assert proc.poll() is None and time.monotonic() - t0 < 300, "the compare ended before it could be stopped"
        time.sleep(0.05)
    first_s = time.monotonic() - t0  # one trial per worker, start-up included
    workers = psutil.Process(proc.pid).children(recursive=True)
    proc.send_signal(signal.SIGTERM)
    t1 = time.monotonic()
    assert proc.wait(timeout=120) == 128 + signal.SIGTERM
    stopped_s = time.monotonic() - t1
    assert stopped_s < min(10.0, first_s), f"{stopped_s:.1f} s to stop (a trial took {first_s:.1f} s)"
    gone, alive = psutil.wait_procs(workers, timeout=10)
    assert not alive, f"workers outlived the compare: {[p.pid for p in alive]}"
    assert len(list((out / "jobs").glob("*.pkl"))) < 12 and not (out / "table.csv").exists()


def test_resume_refuses_other_settings(local_run, capsys):
    assert main(["compare", "--resume", str(local_run), "--trials", "3"]) == 2
    assert "--resume continues" in capsys.readouterr().err


@pytest.mark.slow
def test_a_two_seed_two_setting_sweep_trains_and_evaluates(tmp_path):
    pytest.importorskip("ray")
    tiny = ["--train.total-steps", "90", "--sac.init-random-steps", "60", "--sac.update-every", "30",
            "--sac.updates-per-round", "3", "--sac.batch-size", "32", "--train.eval-every", "90",
            "--train.eval-episodes", "1", "--train.checkpoint-every", "1000", "--episode.max-steps", "30",
            "--train.threads", "1"]
    out = tmp_path / "sweep"
    args = ["sweep", "--methods", "vanilla-rl", "--seeds", "0,1", "--set", "sac.lr=1e-4,3e-4", "--trials", "2",
            "--workers", "2", "--backend", "ray", "--out", str(out), *tiny]
    assert main(args) == 0
    table = pd.read_csv(out / "sweep.csv")
    assert len(table) == 4 and set(table["sac.lr"]) == {1e-4, 3e-4} and set(table.seed) == {0, 1}
    assert table.final_test_success_pct.between(0, 100).all() and table.selected_test_success_pct.notna().all()
    assert all((out / r / "policy.pt").exists() and (out / r / "evals.csv").exists() for r in table.run)
    for r in table.run:  # each evaluation is a comparison run that names the policy it read by its sha256
        info = json.loads((out / r / "table1-policy" / "run.json").read_text())
        assert info["policy_sha256"]["vanilla-rl"] == sha256_file(out / r / "policy.pt")
    agg = pd.read_csv(out / "aggregate.csv")
    assert len(agg) == 4 and (agg.seeds == 2).all()  # 2 settings x (final, selected), each over 2 seeds
    mtimes = {r: (out / r / "policy.pt").stat().st_mtime for r in table.run}
    assert main(args) == 0  # started again: finished runs are kept, not retrained
    assert mtimes == {r: (out / r / "policy.pt").stat().st_mtime for r in table.run}


def test_the_pool_still_lists_its_worker_processes():
    """dispatch.pool_processes reads CPython's private record of a pool's workers (no public API): if a
    Python release changes it, this fails, not a SIGTERMed comparison that silently leaves its workers."""
    import concurrent.futures as cf
    import multiprocessing as mp

    from latent_mpc.harness.dispatch import pool_processes

    with cf.ProcessPoolExecutor(2, mp_context=mp.get_context("spawn")) as pool:
        pids = set(pool.map(_pid, range(4)))
        procs = pool_processes(pool)
        assert procs and {p.pid for p in procs} >= pids and all(p.is_alive() for p in procs)


def _pid(_):
    return os.getpid()
