"""A seeded environment episode is bit-identical to the stored one: every observation, reward and
info entry of 300 keep-lane steps in full traffic, hashed byte for byte (a speed-up of the
environment must not change a single bit).

The bits depend on the machine's floating point as well as on the code, most likely through numpy,
which dispatches its float64 sin, cos, ... kernels by CPU (SVML's on AVX-512, libm's elsewhere) and so
differs in the last place, which 300 closed-loop steps amplify. So the golden file holds one entry per
kind of machine, each made from the same code,
and a run must reproduce one of them exactly. For an intended change of the simulation, regenerate
(this machine's entry replaces them all): ``LATENT_MPC_REGENERATE_GOLDEN=1 .venv/bin/python -m pytest
tests/test_golden_env.py``. On a machine whose floating point no entry covers, with the code unchanged
(check it against a machine an entry covers), add its entry with ``LATENT_MPC_ADD_GOLDEN=1``."""

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from latent_mpc.config import EnvConfig
from latent_mpc.harness.rundir import machine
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
    entries = json.loads(GOLDEN.read_text())["machines"]
    if os.environ.get("LATENT_MPC_REGENERATE_GOLDEN") or os.environ.get("LATENT_MPC_ADD_GOLDEN"):
        kept = entries if os.environ.get("LATENT_MPC_ADD_GOLDEN") else []
        entries = [e for e in kept if e["episodes"] != got] + [{"machine": machine(), "episodes": got}]
        GOLDEN.write_text(json.dumps({"machines": entries}, indent=1) + "\n")
    assert any(e["episodes"] == got for e in entries), (
        f"the seeded episodes' hashes {got} match none of the {len(entries)} stored entries (made on: "
        f"{'; '.join(repr(e['machine']) for e in entries)}); this machine: {machine()!r}. A change of the "
        "simulation's bits fails here; if the code is unchanged and this machine's floating point is one no entry "
        "covers, add its entry (see this module's docstring)")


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
