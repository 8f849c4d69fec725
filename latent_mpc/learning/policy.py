"""Policy files: a trained actor with its normaliser and the interface it was trained for, checked on load.

``policy.pt`` (torch) has a sidecar ``policy.json`` with its sha256; a file that does not match its
sidecar, is of another format or method, or does not fit the environment is a :class:`PolicyError`
that names the file and what is wrong.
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

from latent_mpc.atomic import replacing, sha256_file, write_text
from latent_mpc.config import Z_METHODS, Config, ConfigError, DecisionRanges, replace_path
from latent_mpc.learning.sac import SACAgent

POLICY_FORMAT = "latent-mpc-policy/1"
#: ours' MPC settings a policy file records beside its z box (its references were learned against them)
POLICY_MPC_FIELDS = ("goal_speed_mps", "goal_lookahead_m", "speed_cap_mps", "perceived_obstacles")
#: what a policy file that does not record a field was trained under where that field's default has changed
#: since: no plan cap (goal_speed_mps and goal_lookahead_m have their defaults of the time)
UNRECORDED_MPC_FIELDS = {"speed_cap_mps": 0.0}


class PolicyError(RuntimeError):
    """A policy file that cannot be used; the message names the file and what is wrong."""


def save_policy(path: Path, agent: SACAgent, method: str, cfg: Config, meta: dict, online: bool = False) -> Path:
    """policy.pt (the agent's policy, i.e. its averaged actor where it keeps one, or its online actor when
    ``online``; + normaliser + what it was trained for) and a sidecar JSON with its sha256."""
    blob = {"format": POLICY_FORMAT, "method": method, "obs_dim": agent.obs_dim,
            "action_low": agent.low.tolist(), "action_high": agent.high.tolist(),
            "hidden": agent.cfg.hidden, "layers": agent.cfg.layers, "action_space": agent.cfg.action_space,
            "decision_every": agent.every, "lidar_rate": cfg.env.lidar.rate,
            **({key: getattr(cfg.mpc, key) for key in POLICY_MPC_FIELDS} if method in Z_METHODS else {}),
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


def ship_policy(run: str | Path, which: str, dest: Path) -> Path:
    """Copy ``run/<which>.pt`` to ``dest/<method>.pt`` with a JSON of how it was made."""
    run = Path(run)
    src = run / f"{which}.pt"
    blob = torch.load(src, weights_only=False)
    info = json.loads((run / "run.json").read_text())
    evals = (run / "evals.csv").read_text() if (run / "evals.csv").exists() else ""
    side = {"sha256": sha256_file(src), "method": blob["method"], "source_run": str(run),
            "source_file": src.name, "command": info.get("command"), "seed": info.get("seed"),
            "git_revision": info.get("git_revision"), "packages": info.get("packages"),
            "training": json.loads(src.with_suffix(".json").read_text()),
            "evals_csv": evals, "config": json.loads((run / "config.json").read_text())}
    return copy_policy(src, dest / f"{blob['method']}.pt", side)


def _read_policy(path: Path, method: str) -> dict:
    """The checked blob of a policy file (exists, sha256 matches its sidecar, right format and method)."""
    if not path.exists():
        raise PolicyError(f"policy file {path} does not exist (train one with 'make train METHOD={method}')")
    side = path.with_suffix(".json")
    if side.exists():
        want = json.loads(side.read_text()).get("sha256")
        if want and sha256_file(path) != want:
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
    (``mpc.goal_speed_mps``, ``mpc.goal_lookahead_m``), its plans' speed bound (``mpc.speed_cap_mps``)
    and how many perceived objects ours-plus keeps clear of (``mpc.perceived_obstacles``); a file from
    before a field was recorded was trained with that field's default of the time
    (:data:`UNRECORDED_MPC_FIELDS`, or today's where it has not changed).
    """
    blob = _read_policy(Path(path), method)
    out: dict[str, Any] = {"env.lidar.rate": bool(blob.get("lidar_rate", False))}
    if method in Z_METHODS:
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
    # files from before the unit box acted on the box itself
    try:
        sac = dataclasses.replace(cfg.sac, hidden=blob["hidden"], layers=blob["layers"],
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
