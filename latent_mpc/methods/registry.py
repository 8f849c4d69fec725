"""The five methods behind one interface: an environment to act in and a controller to act with.

``method_env(method, env, mpc_cfg)`` wraps the driving environment in what the method acts on, and
``controller(method, env, cfg, agent)`` gives a fresh ``(obs, info) -> action`` with ``reset()``.
Ours lives in ``latent_mpc.methods.ours``, the baselines in the top-level ``baselines`` package; none
of them imports the harness.

| method     | acts on      | controller                  | oracle | prediction |
|------------|--------------|-----------------------------|--------|------------|
| ours       | z (Table II) | SAC policy -> ReferenceMPC  | no     | no         |
| vanilla-rl | (a, delta)   | SAC policy                  | no     | no         |
| hard-mpc   | (a, delta)   | Hard-MPC on oracle states   | yes    | const. vel.|
| soft-mpc   | (a, delta)   | Soft-MPC on oracle states   | yes    | const. vel.|
| ours-plus  | z (Table II) | SAC policy -> GuardedMPC    | no     | const. vel. of what its lidar sees |
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from baselines.oracle_mpc import hard_mpc, soft_mpc
from baselines.vanilla_rl import ControlGuard
from latent_mpc.config import METHODS, TRAINABLE, Z_METHODS, Config, MPCConfig
from latent_mpc.learning.sac import DeterministicPolicy, SACAgent
from latent_mpc.methods.ours import LatentMPCEnv
from latent_mpc.sim import RingRoadEnv

USES_ORACLE = {"ours": False, "vanilla-rl": False, "hard-mpc": True, "soft-mpc": True, "ours-plus": False}


def method_env(method: str, env: RingRoadEnv, mpc_cfg: MPCConfig, log_plan: bool = True) -> gym.Env:
    """The environment a method acts in (ours, ours-plus: z through the MPC, its plan logged when
    ``log_plan``; others: the control)."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose from {METHODS}")
    if method in Z_METHODS:
        return LatentMPCEnv(env, mpc_cfg, log_plan, guarded=method == "ours-plus")
    return ControlGuard(env)


class PolicyController:
    """A trained SAC policy as a controller (deterministic: the location of the tanh-Gaussian, computed in
    float64: ``learning.sac.DeterministicPolicy``), deciding every ``sac.decision_every`` steps and
    holding its action in between, as in training."""

    def __init__(self, agent: SACAgent):
        self.policy = DeterministicPolicy(agent)
        self.every = agent.every
        self._left, self._action = 0, None

    def reset(self) -> None:
        """A new episode decides at its first step."""
        self._left = 0

    def __call__(self, obs: np.ndarray, info: dict) -> np.ndarray:
        if self._left == 0:
            self._action, self._left = self.policy.act(obs), self.every
        self._left -= 1
        return self._action


def controller(method: str, env: gym.Env, cfg: Config, agent: SACAgent | None = None):
    """A fresh controller for one method (never shared between methods)."""
    if method in TRAINABLE:
        if agent is None:
            raise ValueError(f"method {method} needs a trained policy")
        return PolicyController(agent)
    road = env.unwrapped.road
    return hard_mpc(cfg.mpc, road) if method == "hard-mpc" else soft_mpc(cfg.mpc, road)


class ObservationNoise(gym.ObservationWrapper):
    """Uniform noise of ``pct`` % of each feature's range (Table III), seeded per episode.

    Ranges: x~ in [0, goal distance], y in the road width, psi in [-pi/2, pi/2], v in [0, v_max],
    every lidar beam in [0, range]; the noise is U(-pct/100 * range, +pct/100 * range).
    """

    def __init__(self, env: gym.Env, pct: float):
        super().__init__(env)
        low, high = env.unwrapped.feature_ranges()
        self.amplitude = (high - low) * pct / 100.0
        self.rng = np.random.default_rng(0)

    def reset(self, **kwargs):
        seed = kwargs.get("seed")
        self.rng = np.random.default_rng(None if seed is None else seed + 7_777_777)
        return super().reset(**kwargs)

    def observation(self, obs):
        return (obs + self.rng.uniform(-self.amplitude, self.amplitude)).astype(np.float32)
