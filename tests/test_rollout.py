"""The rollout command writes the two logs, and they hold what the environment saw."""

import json

import numpy as np
import pandas as pd

from latent_mpc.cli import main
from latent_mpc.config import EnvConfig, EpisodeConfig
from latent_mpc.sim.controllers import KeepLane


def test_rollout_writes_logs_with_schema(tmp_path, make_env):
    out = tmp_path / "run"
    assert main(["rollout", "--controller", "keep-lane", "--episodes", "2", "--seed", "4", "--traffic", "full",
                 "--episode.max-steps", "60", "--out", str(out)]) == 0
    steps = pd.read_parquet(out / "steps.parquet")
    veh = pd.read_parquet(out / "vehicles.parquet")
    for col in ("episode", "t", "X", "Y", "yaw", "v", "a", "delta", "x", "y", "psi", "r_forward", "r_coll",
                "reason", "lidar_0", "lidar_72"):
        assert col in steps.columns
    for col in ("episode", "t", "id", "type", "X", "Y", "yaw", "speed", "length", "width", "lane"):
        assert col in veh.columns
    assert set(steps.episode) == {0, 1}
    assert len(veh) == len(steps) * 10  # ego + 9 participants every step
    ego = veh[veh.id == "ego"].reset_index(drop=True)
    assert np.allclose(ego[["X", "Y", "yaw"]].to_numpy(), steps[["X", "Y", "yaw"]].to_numpy())
    run = json.loads((out / "run.json").read_text())
    assert run["seed"] == 4 and "git_revision" in run and "libsumo" in run["packages"]
    assert "numpy" in run["machine"] and "SIMD" in run["machine"]  # results are reproducible per kind of machine
    assert json.loads((out / "config.json").read_text())["env"]["traffic"]["mode"] == "full"

    # the logged lidar is exactly what the env returns for the same seed
    env = make_env(EnvConfig(episode=EpisodeConfig(max_steps=60)))
    ctl = KeepLane(env.road, env.cfg.ego, env.cfg.lidar)
    obs, info = env.reset(seed=4)
    rows = steps[steps.episode == 0]
    lidar_cols = [f"lidar_{i}" for i in range(73)]
    assert np.allclose(rows[lidar_cols].to_numpy()[0], obs[4:])
    obs, *_ = env.step(ctl(obs, info))
    assert np.allclose(rows[lidar_cols].to_numpy()[1], obs[4:])


def test_progress_of_a_resumed_job_rates_only_the_new_work():
    import io
    import re
    import time

    from latent_mpc.harness.progress import Progress

    out = io.StringIO()
    p = Progress(1000, "steps", every_s=0.0, stream=out, done=900)
    time.sleep(0.3)
    p.update(10)
    count, rate, eta = re.search(r"(\d+)/1000\s+([\d.]+)/s .* ETA (\d+)s", out.getvalue()).groups()
    assert int(count) == 910
    assert float(rate) <= 10 / 0.3  # 10 items in >= 0.3 s, not 910
    assert int(eta) >= 2  # 90 left at >= 0.3 s per 10 (~2.7 s; counting the resumed 900 would say 0)
