"""The four methods behind one interface: an environment to act in and a controller to act with.

| method     | acts on      | controller                  | oracle | prediction |
|------------|--------------|-----------------------------|--------|------------|
| ours       | z (Table II) | SAC policy -> ReferenceMPC  | no     | no         |
| vanilla-rl | (a, delta)   | SAC policy                  | no     | no         |
| hard-mpc   | (a, delta)   | Hard-MPC on oracle states   | yes    | const. vel.|
| soft-mpc   | (a, delta)   | Soft-MPC on oracle states   | yes    | const. vel.|
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from baselines.oracle_mpc import hard_mpc, soft_mpc
from latent_mpc.atomic import replacing, write_text
from baselines.vanilla_rl import ControlGuard
from latent_mpc.config import (METHODS, Config, ConfigError, DecisionRanges, MPCConfig, replace_path,
                               training_config)
from latent_mpc.harness.latent_env import LatentMPCEnv
from latent_mpc.learning.sac import SACAgent
from latent_mpc.sim import RingRoadEnv

USES_ORACLE = {"ours": False, "vanilla-rl": False, "hard-mpc": True, "soft-mpc": True}
POLICY_FORMAT = "latent-mpc-policy/1"
#: ours' MPC settings a policy file records beside its z box (its references were learned against them)
POLICY_MPC_FIELDS = ("goal_speed_mps", "goal_lookahead_m", "speed_cap_mps")
#: what a policy file that does not record a field was trained under where that field's default has changed
#: since: no plan cap (goal_speed_mps and goal_lookahead_m have their defaults of the time)
UNRECORDED_MPC_FIELDS = {"speed_cap_mps": 0.0}


class PolicyError(RuntimeError):
    """A policy file that cannot be used; the message names the file and what is wrong."""


def method_env(method: str, env: RingRoadEnv, mpc_cfg: MPCConfig) -> gym.Env:
    """The environment a method acts in (ours: z through the MPC; others: the control)."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose from {METHODS}")
    return LatentMPCEnv(env, mpc_cfg) if method == "ours" else ControlGuard(env)


class PolicyController:
    """A trained SAC policy as a controller (deterministic: the mode of the tanh-Gaussian), deciding
    every ``sac.decision_every`` steps and holding its action in between, as in training."""

    def __init__(self, agent: SACAgent):
        self.agent = agent
        self.every = agent.every
        self._left, self._action = 0, None

    def reset(self) -> None:
        """A new episode decides at its first step."""
        self._left = 0

    def __call__(self, obs: np.ndarray, info: dict) -> np.ndarray:
        if self._left == 0:
            self._action, self._left = self.agent.act(obs, deterministic=True), self.every
        self._left -= 1
        return self._action


def controller(method: str, env: gym.Env, cfg: Config, agent: SACAgent | None = None):
    """A fresh controller for one method (never shared between methods)."""
    if method in ("ours", "vanilla-rl"):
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


# ------------------------------------------------------------------------------- policy files


def save_policy(path: Path, agent: SACAgent, method: str, cfg: Config, meta: dict, online: bool = False) -> Path:
    """policy.pt (the agent's policy, i.e. its averaged actor where it keeps one, or its online actor when
    ``online``; + normaliser + what it was trained for) and a sidecar JSON with its sha256."""
    blob = {"format": POLICY_FORMAT, "method": method, "obs_dim": agent.obs_dim,
            "action_low": agent.low.tolist(), "action_high": agent.high.tolist(),
            "hidden": agent.cfg.hidden, "layers": agent.cfg.layers, "action_space": agent.cfg.action_space,
            "decision_every": agent.every, "lidar_rate": cfg.env.lidar.rate,
            **({key: getattr(cfg.mpc, key) for key in POLICY_MPC_FIELDS} if method == "ours" else {}),
            "actor": (agent.actor if online else agent.policy).state_dict(), "norm": agent.norm.state_dict()}
    path.parent.mkdir(parents=True, exist_ok=True)
    with replacing(path) as tmp:
        torch.save(blob, tmp)
        digest = hashlib.sha256(tmp.read_bytes()).hexdigest()
    write_text(path.with_suffix(".json"), json.dumps({"sha256": digest, "method": method, **meta}, indent=2,
                                                     default=str))
    return path


def copy_policy(src: Path, dst: Path, side: dict) -> Path:
    """Atomically copy the policy file ``src`` to ``dst``, then write ``side`` as its sidecar JSON (so a
    sidecar only ever describes a complete file)."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    with replacing(dst) as tmp:
        shutil.copy(src, tmp)
    write_text(dst.with_suffix(".json"), json.dumps(side, indent=2, default=str))
    return dst


def ship_policy(run: str | Path, which: str = "policy") -> Path:
    """Copy ``run/<which>.pt`` to ``policies/<method>.pt`` with a JSON of how it was made."""
    from latent_mpc.harness.rundir import REPO

    run = Path(run)
    src = run / f"{which}.pt"
    blob = torch.load(src, weights_only=False)
    info = json.loads((run / "run.json").read_text())
    evals = (run / "evals.csv").read_text() if (run / "evals.csv").exists() else ""
    side = {"sha256": hashlib.sha256(src.read_bytes()).hexdigest(), "method": blob["method"], "source_run": str(run),
            "source_file": src.name, "command": info.get("command"), "seed": info.get("seed"),
            "git_revision": info.get("git_revision"), "packages": info.get("packages"),
            "training": json.loads(src.with_suffix(".json").read_text()),
            "evals_csv": evals, "config": json.loads((run / "config.json").read_text())}
    return copy_policy(src, REPO / "policies" / f"{blob['method']}.pt", side)


def _read_policy(path: Path, method: str) -> dict:
    """The checked blob of a policy file (exists, sha256 matches its sidecar, right format and method)."""
    if not path.exists():
        raise PolicyError(f"policy file {path} does not exist (train one with 'make train METHOD={method}')")
    side = path.with_suffix(".json")
    if side.exists():
        want = json.loads(side.read_text()).get("sha256")
        if want and hashlib.sha256(path.read_bytes()).hexdigest() != want:
            raise PolicyError(f"policy file {path} does not match the sha256 in {side} (corrupted?)")
    try:
        blob = torch.load(path, weights_only=False)
    except Exception as exc:  # torch raises many types for unreadable files
        raise PolicyError(f"policy file {path} is not readable: {exc}") from exc
    if not isinstance(blob, dict) or blob.get("format") != POLICY_FORMAT:
        raise PolicyError(f"{path} is not a {POLICY_FORMAT} file")
    if blob["method"] != method:
        raise PolicyError(f"{path} was trained for method '{blob['method']}', not '{method}'")
    return blob


def policy_interface(method: str, path: str | Path) -> dict[str, Any]:
    """The config fields (dotted path -> value) the policy at ``path`` was trained under and must be
    evaluated under: its observation (``env.lidar.rate``) and, for ours, the z box its tanh squashes
    onto (``mpc.ranges``), the goal state its MPC tracks beside the learned reference
    (``mpc.goal_speed_mps``, ``mpc.goal_lookahead_m``) and its plans' speed bound
    (``mpc.speed_cap_mps``); a file from before a field was recorded was trained with that field's
    default of the time (:data:`UNRECORDED_MPC_FIELDS`, or today's where it has not changed).
    """
    blob = _read_policy(Path(path), method)
    out: dict[str, Any] = {"env.lidar.rate": bool(blob.get("lidar_rate", False))}
    if method == "ours":
        lo, hi = blob["action_low"], blob["action_high"]
        pairs = [(lo[i], hi[i]) for i in range(8)]
        if any(p != pairs[4] for p in pairs[5:]):
            raise PolicyError(f"{path}: the four Q_ref ranges differ ({pairs[4:]}); DecisionRanges has one q_ref "
                              "range")
        out["mpc.ranges"] = DecisionRanges(x_ref_m=pairs[0], y_ref_m=pairs[1], psi_ref_rad=pairs[2],
                                           v_ref_mps=pairs[3], q_ref=pairs[4])
        recorded = {**UNRECORDED_MPC_FIELDS, **{key: blob[key] for key in POLICY_MPC_FIELDS if key in blob}}
        out.update({f"mpc.{key}": value for key, value in recorded.items()})
    return out


def policy_config(cfg: Config, method: str, path: str | Path) -> Config:
    """``cfg`` with :func:`policy_interface` applied. The MPC fields belong to ours' MPC only, so
    Hard/Soft-MPC keep a config of their own; they are set together in one replace."""
    mpc = {}
    for key, value in policy_interface(method, path).items():
        if key.startswith("mpc."):
            mpc[key.removeprefix("mpc.")] = value
        else:
            cfg = replace_path(cfg, key, value)
    return replace_path(cfg, "mpc", dataclasses.replace(cfg.mpc, **mpc)) if mpc else cfg


def load_policy(path: str | Path, method: str, obs_dim: int, cfg: Config,
                action_space: gym.spaces.Box | None = None) -> SACAgent:
    """Load and check a policy file for ``method``, observation size and (given) action box; PolicyError otherwise."""
    path = Path(path)
    blob = _read_policy(path, method)
    missing = {"obs_dim", "action_low", "action_high", "hidden", "layers", "actor", "norm"} - set(blob)
    if missing:
        raise PolicyError(f"{path} lacks {', '.join(sorted(missing))} (not a complete {POLICY_FORMAT} file)")
    if blob["obs_dim"] != obs_dim:
        raise PolicyError(f"{path} expects observations of size {blob['obs_dim']}, the environment gives {obs_dim} "
                          "(different lidar.beams or lidar.rate?)")
    if action_space is not None and not (np.allclose(blob["action_low"], action_space.low)
                                         and np.allclose(blob["action_high"], action_space.high)):
        raise PolicyError(f"{path} acts in the box {blob['action_low']}..{blob['action_high']}, the environment's is "
                          f"{action_space.low.tolist()}..{action_space.high.tolist()} (other mpc.ranges?)")
    import dataclasses

    # files from before the unit box acted on the box itself
    try:
        sac = dataclasses.replace(training_config(replace_path(cfg, "train.method", method)).sac,
                                  hidden=blob["hidden"], layers=blob["layers"],
                                  action_space=blob.get("action_space", "box"),
                                  decision_every=blob.get("decision_every", 1),
                                  actor_ema=0.0,  # the file holds the one actor that acts
                                  alpha_min=0.0)  # and acting tunes no temperature
    except ConfigError as exc:
        raise PolicyError(f"{path} describes an impossible learner: {exc}") from exc
    agent = SACAgent(obs_dim, np.array(blob["action_low"]), np.array(blob["action_high"]), sac, seed=0)
    try:
        agent.actor.load_state_dict(blob["actor"])
        agent.norm.load_state_dict(blob["norm"])
    except (RuntimeError, KeyError, TypeError, ValueError) as exc:  # shapes or names that do not fit
        raise PolicyError(f"{path} holds weights that do not fit its own sizes: {exc}") from exc
    return agent
