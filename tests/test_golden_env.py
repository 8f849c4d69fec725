"""A seeded environment episode is bit-identical to the stored one: every observation, reward and
info entry of 300 keep-lane steps in full traffic, hashed byte for byte (a speed-up of the
environment must not change a single bit; regenerate only for an intended change of the simulation:
``LATENT_MPC_REGENERATE_GOLDEN=1 .venv/bin/python -m pytest tests/test_golden_env.py``)."""

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from latent_mpc.config import EnvConfig
from latent_mpc.sim import RingRoadEnv
from latent_mpc.sim.controllers import KeepLane

GOLDEN = Path(__file__).with_name("golden_env.json")
INFO_KEYS = ("reason", "collision", "off_road", "timeout", "ego_lost", "speed_mps", "mean_speed_mps", "ego_global",
             "ego_frenet", "x_goal_m", "oracle", "oracle_ids", "oracle_types", "collided_with", "offroad_excess_m",
             "control", "action_clipped", "lidar", "step", "reward_terms")


def _feed(h, value) -> None:
    if isinstance(value, dict):
        for k in sorted(value):
            h.update(k.encode())
            _feed(h, value[k])
    elif isinstance(value, (list, tuple)):
        for v in value:
            _feed(h, v)
    elif isinstance(value, str):
        h.update(value.encode())
    else:
        h.update(np.ascontiguousarray(np.asarray(value, dtype=float)).tobytes())


def _episode_hashes(seed: int, steps: int, oracle: bool = True, keys: tuple[str, ...] = INFO_KEYS) -> list[str]:
    env = RingRoadEnv(EnvConfig(), oracle=oracle)
    try:
        ctl = KeepLane(env.road, env.cfg.ego, env.cfg.lidar)
        obs, info = env.reset(seed=seed)
        out, h = [], hashlib.sha256()
        for k in range(steps):
            obs, reward, term, trunc, info = env.step(ctl(obs, info))
            for v in (obs, reward, term, trunc, {key: info[key] for key in keys}):
                _feed(h, v)
            if (k + 1) % 50 == 0 or term or trunc:
                out.append(h.hexdigest()[:16])
            if term or trunc:
                obs, info = env.reset(seed=seed + k + 1)
                ctl.reset()
        return out
    finally:
        env.close()


def test_seeded_episode_is_bit_identical_to_the_stored_one():
    got = {str(seed): _episode_hashes(seed, 300) for seed in (5, 6)}
    if os.environ.get("LATENT_MPC_REGENERATE_GOLDEN"):
        GOLDEN.write_text(json.dumps(got, indent=1) + "\n")
    assert got == json.loads(GOLDEN.read_text())


def test_an_env_without_the_oracle_differs_only_by_the_oracle():
    env = RingRoadEnv(EnvConfig(), oracle=False)
    try:
        _, info = env.reset(seed=5)
        assert not any(k.startswith("oracle") for k in info)
    finally:
        env.close()
    rest = tuple(k for k in INFO_KEYS if not k.startswith("oracle"))
    without = _episode_hashes(5, 150, oracle=False, keys=rest)
    assert without == _episode_hashes(5, 150, oracle=True, keys=rest)
    assert without != _episode_hashes(5, 150, oracle=True)
