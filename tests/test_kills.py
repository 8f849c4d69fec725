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

from latent_mpc.atomic import PAUSE_ENV

CKPT_EVERY, MAX_STEPS = 100, 40
TRAIN = ["--method", "vanilla-rl", "--train.total-steps", "500", "--sac.init-random-steps", "60",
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


@pytest.mark.slow
@pytest.mark.parametrize("workers", [1, 2])
def test_train_killed_with_sigkill_resumes_from_its_checkpoint(tmp_path, workers):
    run = tmp_path / "run"
    proc = _cli("train", *TRAIN, "--train.workers", str(workers), "--out", str(run))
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
    m = pd.read_csv(run / "metrics.csv")
    assert m.episode.tolist() == list(range(len(m)))  # no duplicated, no missing episode
    assert m.step.is_monotonic_increasing
    from latent_mpc.learning import checkpoint

    final = json.loads((checkpoint.latest(run / "checkpoints") / "meta.json").read_text())
    assert final["step"] >= 500 and final["episode"] == len(m)  # the budget was reached; every episode logged
    assert "budget changes" not in out  # the stored budget (500) was kept
    assert (run / "policy.pt").exists()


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
