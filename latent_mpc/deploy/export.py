"""``python -m latent_mpc export``: a trained policy as a controller that runs without torch or SUMO.

Writes ``actor.onnx`` (the deterministic policy with its observation scaling and action mapping inside,
in float64: ``learning.sac.DeterministicPolicy``, what the platform acts with in evaluation), for ours and
ours-plus ``mpc/`` (the reference MPC's CasADi functions, serialized: the fatrop solver, its roll-outs, cost and
trajectory maps and the bounds; ours-plus' GuardedMPC with its clearance slots), for ours-plus ``map.json``
(the road its perception places the lidar's returns on: ``sim.geometry.LaneMap``), and ``manifest.json``
(layout, ranges, hold, step length, vehicle, MPC settings, the sha256 of every file, the source policy and
revision). The ONNX graph is checked against the
platform's policy on random observations before the export is written. This module runs on the platform (torch, SUMO);
``latent_mpc.deploy.runtime`` reads what it writes.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path

import numpy as np
import torch

from latent_mpc import __version__
from latent_mpc.atomic import sha256_file, write_text
from latent_mpc.config import Config, to_dict
from latent_mpc.deploy.runtime import EXPORT_FORMAT, MANIFEST, MAP, MPCS, ExportError
from latent_mpc.harness.rundir import git_revision, machine, package_versions
from latent_mpc.learning.policy import load_policy, policy_config
from latent_mpc.learning.sac import DeterministicPolicy
from latent_mpc.methods.common import STATE_NAMES

OPSET = 17
Z_NAMES = [f"{n}_ref" for n in STATE_NAMES] + [f"q_{n}" for n in STATE_NAMES]
Z_UNITS = ["m (ahead of the ego)", "m", "rad", "m/s", "-", "-", "-", "-"]


def _observation_layout(cfg: Config) -> tuple[dict, dict]:
    """Names, units and physical ranges of the observation's entries (the environment's own ranges), and the
    scenario's road as a map (``LaneMap.to_dict``)."""
    from latent_mpc.sim import RingRoadEnv

    env = RingRoadEnv(cfg.env)
    try:
        low, high = env.feature_ranges()
        road = env.road.lane_map.to_dict()
    finally:
        env.close()
    n = cfg.env.lidar.beams
    names = ["x_tilde_m (distance to the goal along the centerline)", "y_m (lateral offset)", "psi_rad (heading "
             "to the centerline)", "v_mps (speed)"] + [f"lidar_{i}_m" for i in range(n)]
    names += [f"lidar_rate_{i}_mps" for i in range(n)] if cfg.env.lidar.rate else []
    return {"size": len(low), "names": names, "low": low.tolist(), "high": high.tolist(),
            "lidar": dataclasses.asdict(cfg.env.lidar)}, road


def export(policy: str | Path, out: str | Path, method: str, cfg: Config | None = None, check: int = 256) -> Path:
    """Export the ``method`` policy file ``policy`` into ``out`` (created; must not hold an export)."""
    policy, out = Path(policy), Path(out)
    if (out / MANIFEST).exists():
        raise FileExistsError(f"{out} already holds an export ({MANIFEST}); choose another --out")
    cfg = policy_config(cfg or Config(), method, policy)
    layout, road = _observation_layout(cfg)
    planned = method in MPCS
    agent = load_policy(policy, method, layout["size"], cfg)
    actor = DeterministicPolicy(agent).eval()
    out.mkdir(parents=True, exist_ok=True)
    dummy = torch.zeros(1, layout["size"], dtype=torch.float64)
    torch.onnx.export(actor, (dummy,), str(out / "actor.onnx"), input_names=["observation"], output_names=["action"],
                      dynamic_axes={"observation": {0: "batch"}, "action": {0: "batch"}}, opset_version=OPSET,
                      dynamo=False)
    _check_actor(out / "actor.onnx", actor, layout, check)
    if planned:
        MPCS[method](cfg.mpc).save(out / "mpc")
    if method == "ours-plus":
        write_text(out / MAP, json.dumps(road))
    side = policy.with_suffix(".json")
    source = json.loads(side.read_text()) if side.exists() else {}
    files = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    import casadi
    import onnx

    manifest = {
        "format": EXPORT_FORMAT, "method": method, "files": {f: sha256_file(out / f) for f in files},
        "observation": layout,
        "action": {"names": Z_NAMES if planned else ["a_mps2", "delta_rad"],
                   "units": Z_UNITS if planned else ["m/s^2", "rad"],
                   "low": agent.low.tolist(), "high": agent.high.tolist()},
        "decision_every": agent.every, "step_s": cfg.env.step_s, "vehicle": to_dict(cfg.env.ego),
        "mpc": to_dict(cfg.mpc) if planned else None,
        "perception": {"map": MAP} if method == "ours-plus" else None,
        "source": {"policy": str(policy), "policy_sha256": sha256_file(policy),
                   "run": source.get("source_run"), "git_revision": source.get("git_revision"),
                   "training": {k: source.get(k) for k in ("command", "seed")}},
        "exported": {"latent_mpc": __version__, "git_revision": git_revision(), "machine": machine(),
                     "packages": package_versions(), "onnx_opset": OPSET},
        "runtime": {"casadi": casadi.__version__, "onnx": onnx.__version__},
    }
    write_text(out / MANIFEST, json.dumps(manifest, indent=2, default=str))
    return out


def _check_actor(path: Path, actor: DeterministicPolicy, layout: dict, n: int) -> None:
    """The ONNX actor against the platform's deterministic policy on ``n`` random observations inside (and a
    little past) the observation's ranges: the export is refused (and removed) beyond 1e-9 of the action
    box's width (both compute in float64)."""
    import onnxruntime as ort

    low, high = np.array(layout["low"]), np.array(layout["high"])
    obs = np.random.default_rng(0).uniform(low - 0.1 * (high - low), high + 0.1 * (high - low),
                                           size=(n, len(low))).astype(np.float32).astype(np.float64)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = sess.run(None, {"observation": obs})[0]
    want = actor.act(obs)
    gap = float(np.max(np.abs(got - want) / (actor.high - actor.low).numpy()))
    if not gap <= 1e-9:
        shutil.rmtree(path.parent)
        raise ExportError(f"the ONNX actor differs from the platform's policy by {gap:.2e} of the action range; "
                          "nothing exported")
