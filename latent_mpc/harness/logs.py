"""Per-step and per-vehicle episode logs: exactly what the environment saw, as Parquet.

``steps.parquet``: one row per ego step (row 0 is the reset observation, with NaN action).
``vehicles.parquet``: one row per vehicle (ego included, id ``ego``) per step, centre poses.
Methods may add columns per step through ``extra`` (MPC solve time, x_ref, the predicted plan).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from latent_mpc.atomic import replacing
from latent_mpc.sim import ORACLE_COLUMNS, REWARD_TERMS

_O = {name: i for i, name in enumerate(ORACLE_COLUMNS)}


class EpisodeLogger:
    """Collects rows during episodes and writes the two Parquet files."""

    def __init__(self, ego_length_m: float, ego_width_m: float):
        self.ego_size = (ego_length_m, ego_width_m)
        self.steps: list[dict[str, Any]] = []
        self.vehicles: list[dict[str, Any]] = []

    def record(self, episode: int, obs: np.ndarray, info: dict, action: np.ndarray | None = None,
               reward: float = 0.0, extra: dict[str, Any] | None = None) -> None:
        """Log one step: the observation and info the env returned after ``action``."""
        X, Y, yaw, v = info["ego_global"]
        x, y, psi, _ = info["ego_frenet"]
        terms = info.get("reward_terms", {})
        u = info["control"] if action is not None else (np.nan, np.nan)
        row = {"episode": episode, "t": info["t_s"], "X": X, "Y": Y, "yaw": yaw, "v": v,
               "a": float(u[0]), "delta": float(u[1]), "x": x, "y": y, "psi": psi, "x_goal": info["x_goal_m"],
               "reward": reward, **{f"r_{k}": terms.get(k, 0.0) for k in REWARD_TERMS},
               "reason": info["reason"], "action_clipped": info["action_clipped"],
               "collision": info["collision"], "off_road": info["off_road"]}
        row.update({f"lidar_{i}": float(d) for i, d in enumerate(obs[4:4 + len(info["lidar"])])})  # as observed
        if extra:
            row.update(extra)
        self.steps.append(row)
        t = info["t_s"]
        self.vehicles.append({"episode": episode, "t": t, "id": "ego", "type": "ego", "X": X, "Y": Y, "yaw": yaw,
                              "speed": v, "length": self.ego_size[0], "width": self.ego_size[1],
                              "lane": np.nan})
        o = info["oracle"]
        for vid, vtype, r in zip(info["oracle_ids"], info["oracle_types"], o):
            self.vehicles.append({"episode": episode, "t": t, "id": vid, "type": vtype, "X": r[_O["X"]],
                                  "Y": r[_O["Y"]], "yaw": r[_O["yaw"]], "speed": r[_O["speed"]],
                                  "length": r[_O["length"]], "width": r[_O["width"]], "lane": r[_O["lane"]]})

    def write(self, out_dir: Path, prefix: str = "") -> tuple[Path, Path]:
        """Write ``<prefix>steps.parquet`` and ``<prefix>vehicles.parquet``."""
        out_dir.mkdir(parents=True, exist_ok=True)
        steps, veh = out_dir / f"{prefix}steps.parquet", out_dir / f"{prefix}vehicles.parquet"
        with replacing(steps) as tmp:
            pd.DataFrame(self.steps).to_parquet(tmp, index=False)
        with replacing(veh) as tmp:
            pd.DataFrame(self.vehicles).to_parquet(tmp, index=False)
        return steps, veh


def episode_summary(episode: int, seed: int, info: dict, steps: int, ret: float) -> dict[str, Any]:
    """One row of episodes.csv from the final info of an episode."""
    return {"episode": episode, "seed": seed, "reason": info["reason"], "success": info["reason"] == "success",
            "collision": info["reason"] == "collision", "timeout": info["reason"] == "timeout",
            "off_road": info["reason"] == "off_road", "ego_lost": info["reason"] == "ego_lost",
            "steps": steps, "return": ret, "mean_speed_mps": info["mean_speed_mps"], "t_end_s": info["t_s"]}
