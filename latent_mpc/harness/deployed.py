"""The harness driving with an exported controller (``latent_mpc.deploy``): ``compare --policy-ours DIR``.

An export directory stands where a policy file would: its trials run in the environment that takes
(a, delta), the exported controller computing them from the observation and the state (and for ours-plus the
ego's pose on the map), the MPC inside it, with the step's MPC columns logged as the platform's own ours logs
them. :func:`lockstep` runs the platform's method and its export side by side on the same observations.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from latent_mpc.atomic import sha256_file
from latent_mpc.config import Config, replace_path
from latent_mpc.deploy import Controller
from latent_mpc.deploy.runtime import MANIFEST, read_manifest
from latent_mpc.methods.common import mpc_log
from latent_mpc.sim.network import Road


def is_export(path: str | Path | None) -> bool:
    """Whether ``path`` is an export directory (it holds a manifest)."""
    return path is not None and (Path(path) / MANIFEST).exists()


def export_config(cfg: Config, path: str | Path) -> Config:
    """``cfg`` with the observation the export was trained on (its lidar)."""
    lidar = read_manifest(path)["observation"]["lidar"]
    return replace_path(replace_path(cfg, "env.lidar.rate", bool(lidar["rate"])), "env.lidar.beams", lidar["beams"])


def export_record(path: str | Path) -> tuple[str, dict]:
    """For a run's record: the sha256 of the export's manifest (which holds every file's) and its interface."""
    man = read_manifest(path)
    return sha256_file(Path(path) / MANIFEST), {"export": str(path), "method": man["method"],
                                                 "source": man["source"], "env.lidar.rate": man["observation"]
                                                 ["lidar"]["rate"]}


def inputs(obs: np.ndarray, info: dict) -> tuple:
    """What an exported controller's ``act`` reads from a platform step: the observation, the frenet state, the
    goal [m] and the ego's pose (X, Y, yaw) on the map."""
    return obs, info["ego_frenet"], info["x_goal_m"], np.asarray(info["ego_global"][:3], dtype=float)


class DeployedController:
    """``(obs, info) -> (a, delta)`` with ``reset()`` and ``step_log()``, from an export directory."""

    def __init__(self, path: str | Path, road: Road):
        self.controller, self.road = Controller.load(path), road

    def reset(self) -> None:
        self.controller.reset()

    def __call__(self, obs: np.ndarray, info: dict) -> np.ndarray:
        return np.array(self.controller.act(*inputs(obs, info)))

    def step_log(self) -> dict:
        """The MPC columns of the step just taken, as the platform's ours logs them."""
        st = self.controller.status
        return mpc_log(self.road, self.controller.solution, st.source) if st.source != "policy" else {}


def lockstep(cfg: Config, policy: str | Path, export: str | Path, seeds: list[int], max_steps: int | None = None):
    """The platform's ours or ours-plus (``policy``, the method the export names) drives; on each of its
    observations the export (``export``) acts too. Yields, per step, (seed, step, the platform's z and commanded
    (a, delta), the export's z and (a, delta), the export's act() time [s], its inputs (:func:`inputs`))."""
    from latent_mpc.learning.policy import load_policy, policy_config
    from latent_mpc.methods.registry import PolicyController, method_env
    from latent_mpc.sim import RingRoadEnv

    dep = Controller.load(export)
    method = dep.manifest["method"]
    cfg = policy_config(cfg, method, policy)
    env = method_env(method, RingRoadEnv(cfg.env), cfg.mpc)
    try:
        ctl = PolicyController(load_policy(policy, method, env.observation_space.shape[0], cfg, env.action_space))
        for seed in seeds:
            obs, info = env.reset(seed=seed)
            ctl.reset()
            dep.reset()
            for k in range(max_steps or cfg.env.episode.max_steps):
                z = ctl(obs, info)
                step_inputs = inputs(obs, info)
                u_dep = dep.act(*step_inputs)
                obs, _, term, trunc, info = env.step(z)
                u = env.tracker.u_prev  # the command ours gave (info["control"] is what the actuator made of it)
                yield seed, k, z, u, dep.status.decision, np.array(u_dep), dep.status.act_time_s, step_inputs
                if term or trunc:
                    break
    finally:
        env.close()
