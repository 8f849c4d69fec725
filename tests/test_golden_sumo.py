"""Seeded closed-loop goldens through SUMO: each method drives a short episode; every step must match.

Regenerate only for an intended change of the simulation, an MPC or a shipped policy:
``LATENT_MPC_REGENERATE_GOLDEN=1 .venv/bin/python -m pytest tests/test_golden_sumo.py``.
"""

import json
import os
from pathlib import Path

import numpy as np
import pytest

from latent_mpc.config import METHODS, TRAINABLE, Config, replace_path
from latent_mpc.harness.compare import default_policy, release_env, run_trials

GOLDEN = Path(__file__).with_name("golden_sumo.json")
COLUMNS = ["X", "Y", "yaw", "v", "a", "delta", "reward"]
#: every method that drives without a policy or has a shipped one
SHIPPED = [m for m in METHODS if m not in TRAINABLE or default_policy(m).exists()]


@pytest.fixture(scope="module")
def episodes():
    cfg = replace_path(Config(), "env.episode.max_steps", 20)
    cfg = replace_path(cfg, "env.traffic.mode", "simplified")
    out = {}
    try:
        for m in SHIPPED:
            _, steps, _ = run_trials(cfg, m, None, [777], 0, log_steps=True)
            out[m] = steps[COLUMNS].iloc[1:].to_numpy().round(9).tolist()
    finally:
        release_env()
    return out


@pytest.mark.parametrize("method", SHIPPED)
def test_seeded_episode_matches_its_golden(episodes, method):
    if os.environ.get("LATENT_MPC_REGENERATE_GOLDEN"):
        stored = json.loads(GOLDEN.read_text()) if GOLDEN.exists() else {}
        stored[method] = episodes[method]
        GOLDEN.write_text(json.dumps(stored, indent=1))
    golden = json.loads(GOLDEN.read_text())[method]
    got = np.array(episodes[method])
    assert got.shape == np.array(golden).shape
    assert np.allclose(got, np.array(golden), atol=1e-6, rtol=0), f"{method} left its golden trajectory"
