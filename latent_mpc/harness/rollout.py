"""``python -m latent_mpc rollout``: drive the env with a built-in controller and log everything."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from latent_mpc.atomic import replacing
from latent_mpc.config import Config
from latent_mpc.harness.episodes import run_episode
from latent_mpc.harness.logs import EpisodeLogger
from latent_mpc.harness.progress import Progress
from latent_mpc.harness.rundir import new_run_dir, write_run_info
from latent_mpc.sim import RingRoadEnv
from latent_mpc.sim.controllers import KeepLane, RandomController

CONTROLLERS = ("keep-lane", "random")


def make_controller(name: str, env: RingRoadEnv, seed: int):
    """A built-in controller by name."""
    if name == "keep-lane":
        return KeepLane(env.road, env.cfg.ego, env.cfg.lidar)
    if name == "random":
        return RandomController(env.action_space, seed)
    raise ValueError(f"unknown controller {name!r}; choose one of {CONTROLLERS}")


def rollout(cfg: Config, controller: str, episodes: int, seed: int, out: str | Path | None = None) -> Path:
    """Run ``episodes`` episodes with seeds seed, seed+1, ...; write logs and episodes.csv to a run dir."""
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; choose one of {CONTROLLERS}")
    run = new_run_dir(f"rollout-{controller}", seed, out)
    write_run_info(run, cfg, seed, {"controller": controller, "episodes": episodes})
    env = RingRoadEnv(cfg.env)
    try:
        ctl = make_controller(controller, env, seed)
        logger = EpisodeLogger(cfg.env.ego.length_m, cfg.env.ego.width_m)
        rows = []
        progress = Progress(episodes, "episodes")
        for i in range(episodes):
            rows.append(run_episode(env, ctl, seed + i, i, logger))
            progress.update(1, steps=rows[-1]["steps"], note=rows[-1]["reason"])
        logger.write(run)
        with replacing(run / "episodes.csv") as tmp:
            pd.DataFrame(rows).drop(columns="solve_times").to_csv(tmp, index=False)
    finally:
        env.close()
    return run
