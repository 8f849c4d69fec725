"""Real SIGKILLs: a killed training run resumes with consistent logs; a kill inside a write keeps the old file."""

import hashlib
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
import torch

from latent_mpc.faults import PAUSE_ENV

CKPT_EVERY, MAX_STEPS = 100, 40
TRAIN = ["--train.total-steps", "500", "--sac.init-random-steps", "60",
         "--sac.update-every", "20", "--sac.updates-per-round", "4", "--sac.batch-size", "32",
         "--train.eval-every", "100000", "--train.checkpoint-every", str(CKPT_EVERY),
         "--episode.max-steps", str(MAX_STEPS), "--train.threads", "1"]


def _cli(*args, env=None, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "latent_mpc", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env={**os.environ, **(env or {})}, **kw)


def _wait_for(pred, proc: subprocess.Popen, timeout_s: float = 180.0) -> None:
    t0 = time.monotonic()
    while not pred():
        assert proc.poll() is None, f"the process ended early:\n{proc.stdout.read()}"
        assert time.monotonic() - t0 < timeout_s, "timed out waiting"
        time.sleep(0.05)


def _steps_logged(run: Path) -> int:
    try:
        return int(pd.read_csv(run / "metrics.csv", on_bad_lines="skip")["step"].max())
    except (FileNotFoundError, pd.errors.EmptyDataError, ValueError, KeyError):
        return 0


TIMING = ["env_steps_per_s", "updates_per_s", "wall_s", "solve_time_mean_s"]


@pytest.mark.slow
@pytest.mark.parametrize("method,workers", [("vanilla-rl", 1), ("ours", 2)])
def test_train_killed_with_sigkill_resumes_exactly(tmp_path, method, workers):
    """SIGKILL at a random moment after the first checkpoint, then --resume: the same episodes,
    rewards, losses and final policy as an uninterrupted run (timing columns aside)."""
    run, ref = tmp_path / "run", tmp_path / "ref"
    args = [*TRAIN, "--method", method, "--train.workers", str(workers)]
    uninterrupted = _cli("train", *args, "--out", str(ref))
    assert uninterrupted.wait(timeout=600) == 0, uninterrupted.stdout.read()
    proc = _cli("train", *args, "--out", str(run))
    _wait_for(lambda: any((run / "checkpoints").glob("step_*")), proc)
    time.sleep(random.Random(workers).uniform(0.0, 2.0))  # a random moment after the first checkpoint
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    killed_at = _steps_logged(run)
    res = _cli("train", "--resume", str(run))
    out, _ = res.communicate(timeout=600)
    assert res.returncode == 0, out
    resumed_from = int(out.split("resumed ")[1].split(" at step ")[1].split(" ")[0])
    assert killed_at - resumed_from <= CKPT_EVERY + MAX_STEPS * workers  # at most one interval (+ an episode)
    m, m_ref = (pd.read_csv(d / "metrics.csv").drop(columns=TIMING) for d in (run, ref))
    assert m.episode.is_unique and len(m) >= 5
    pd.testing.assert_frame_equal(m, m_ref)  # every episode as uninterrupted, none duplicated or missing
    from latent_mpc.learning import checkpoint

    final, final_ref = (json.loads((checkpoint.latest(d / "checkpoints") / "meta.json").read_text())
                        for d in (run, ref))
    assert final["step"] >= 500 and (final["step"], final["episode"], final["updates"]) == (
        final_ref["step"], final_ref["episode"], final_ref["updates"])
    assert "budget changes" not in out  # the stored budget (500) was kept
    a, b = (torch.load(d / "policy.pt", weights_only=False)["actor"] for d in (run, ref))
    assert all(torch.equal(a[k], b[k]) for k in a)


@pytest.mark.slow
def test_a_tie_break_killed_between_its_writes_decides_the_same_on_resume(tmp_path):
    """A 10 m goal makes every validation succeed, so the run ends in a tie-break. SIGKILL inside its
    last write (best_policy's sidecar, after best_policy.pt), then --resume: the tie-break runs again and
    leaves the same best_policy (file and sidecar) and tiebreaks.csv as an uninterrupted run."""
    run, ref = tmp_path / "run", tmp_path / "ref"
    args = [*TRAIN, "--method", "ours", "--train.total-steps", "200", "--train.eval-every", "50",
            "--train.eval-episodes", "1", "--episode.goal-distance-m", "10", "--train.tiebreak-episodes", "2"]
    uninterrupted = _cli("train", *args, "--out", str(ref))
    assert uninterrupted.wait(timeout=600) == 0, uninterrupted.stdout.read()
    proc = _cli("train", *args, "--out", str(run), env={PAUSE_ENV: "best_policy.json@2"})  # the tie-break's
    _wait_for(lambda: (run / "best_policy.json.paused").exists(), proc, timeout_s=600)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (run / "policy.pt").exists() and len(pd.read_csv(run / "tiebreaks.csv")) == 0
    res = _cli("train", "--resume", str(run))
    out, _ = res.communicate(timeout=600)
    assert res.returncode == 0, out
    ties, ties_ref = (pd.read_csv(d / "tiebreaks.csv") for d in (run, ref))
    assert len(ties_ref) == 4 and ties_ref.selected.sum() == 1
    pd.testing.assert_frame_equal(ties, ties_ref)
    side, side_ref = (json.loads((d / "best_policy.json").read_text()) for d in (run, ref))
    for d in (side, side_ref):
        del d["eval"]["wall_s"]  # timing
    assert side == side_ref and hashlib.sha256((run / "best_policy.pt").read_bytes()).hexdigest() == side["sha256"]
    assert not (run / "tied").exists()


def _policy_writer(path: Path, version: int) -> str:
    return (f"import torch; from latent_mpc.atomic import replacing, write_text\n"
            f"import hashlib, json, pathlib\n"
            f"p = pathlib.Path({str(path)!r})\n"
            f"with replacing(p) as tmp:\n"
            f"    torch.save({{'version': {version}, 'data': torch.arange(2_000_000)}}, tmp)\n")


def test_a_kill_inside_a_file_write_keeps_the_previous_version(tmp_path):
    path = tmp_path / "policy.pt"
    subprocess.run([sys.executable, "-c", _policy_writer(path, 1)], check=True)
    before = hashlib.sha256(path.read_bytes()).hexdigest()
    proc = subprocess.Popen([sys.executable, "-c", _policy_writer(path, 2)], env={**os.environ,
                                                                               PAUSE_ENV: "policy.pt"})
    _wait_for(lambda: (tmp_path / "policy.pt.paused").exists(), proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert hashlib.sha256(path.read_bytes()).hexdigest() == before
    assert torch.load(path)["version"] == 1
    subprocess.run([sys.executable, "-c", _policy_writer(path, 3)], check=True)  # the next write goes through
    assert torch.load(path)["version"] == 3


@pytest.mark.slow
def test_a_kill_inside_a_checkpoint_write_keeps_the_previous_checkpoint(tmp_path):
    run = tmp_path / "run"
    proc = _cli("train", *TRAIN, "--out", str(run), env={PAUSE_ENV: "checkpoint@2"})
    _wait_for(lambda: (run / "checkpoints" / "checkpoint.paused").exists(), proc)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = sorted((run / "checkpoints").glob("step_*"))
    assert len(done) == 1 and list((run / "checkpoints").glob(".tmp_step_*"))  # the second one never landed
    from latent_mpc.learning import checkpoint

    assert checkpoint.latest(run / "checkpoints") == done[0]  # the previous checkpoint is intact
    meta = json.loads((done[0] / "meta.json").read_text())
    res = _cli("train", "--resume", str(run))
    out, _ = res.communicate(timeout=600)
    assert res.returncode == 0 and f"at step {meta['step']} " in out, out


def _children(pid: int) -> set[int]:
    """Live processes whose parent is ``pid`` (from /proc)."""
    out = set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                stat = (d / "stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.add(int(d.name))
    return out


def test_sigterm_stops_training_and_its_workers(tmp_path):
    """SIGTERM (a scheduler's stop) ends train with 143 and takes its collection workers with it."""
    run = tmp_path / "run"
    proc = _cli("train", *TRAIN, "--method", "vanilla-rl", "--train.workers", "2", "--out", str(run))
    _wait_for(lambda: _steps_logged(run) > 0, proc)
    workers = _children(proc.pid)
    assert len(workers) >= 2
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=60) == 128 + signal.SIGTERM
    deadline = time.monotonic() + 20
    while any(_running(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.2)
    alive = [w for w in workers if _running(w)]
    assert not alive, f"workers outlived the run: {alive}"


def _running(pid: int) -> bool:
    """A process that exists and is not a zombie (an exited child nobody has reaped yet)."""
    try:
        return (Path(f"/proc/{pid}") / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False
