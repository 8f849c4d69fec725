"""One loop that runs an episode for every controller and method (no per-method copies).

A controller is ``(obs, info) -> action`` with ``reset()``. Extra per-step columns (MPC solve time,
x_ref, plan) come from ``info['mpc_log']`` (set by a method's env wrapper) and from the controller's
optional ``step_log() -> dict``; the logger stores them next to the step.
"""

from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np

from latent_mpc.harness.logs import EpisodeLogger, episode_summary


def rates(solves: int, converged: int, steps: int, fallbacks: int) -> dict[str, float]:
    """converged_pct: solves that converged; fallback_pct: steps that actuated a fallback (NaN without solves)."""
    return {"converged_pct": 100.0 * converged / solves if solves else np.nan,
            "fallback_pct": 100.0 * fallbacks / steps if steps and solves else np.nan}


def run_episode(env, controller: Callable, seed: int, episode: int = 0,
                logger: EpisodeLogger | None = None) -> dict[str, Any]:
    """Reset with ``seed``, drive until the episode ends, return its summary row."""
    obs, info = env.reset(seed=seed)
    controller.reset()
    step_log = getattr(controller, "step_log", None)
    if logger is not None:
        logger.record(episode, obs, info)
    ret, steps, t0 = 0.0, 0, time.perf_counter()
    solve_times: list[float] = []
    fallbacks = converged = 0
    while True:
        action = controller(obs, info)
        obs, reward, terminated, truncated, info = env.step(action)
        ret += reward
        steps += 1
        extra = dict(info.get("mpc_log", {}))
        if step_log is not None:
            extra.update(step_log())
        if np.isfinite(extra.get("solve_time_s", np.nan)):
            solve_times.append(extra["solve_time_s"])
            converged += int(bool(extra.get("mpc_success", False)))
        fallbacks += int(extra.get("fallback", False))
        if logger is not None:
            logger.record(episode, obs, info, action, reward, extra)
        if terminated or truncated:
            break
    row = episode_summary(episode, seed, info, steps, ret)
    row["wall_s"] = time.perf_counter() - t0
    row["solve_time_mean_s"] = float(np.mean(solve_times)) if solve_times else np.nan
    row["solves"] = len(solve_times)
    row["fallbacks"] = fallbacks
    row["converged"] = converged
    row.update(rates(len(solve_times), converged, steps, fallbacks))
    row["solve_times"] = solve_times  # a list: the caller aggregates it and drops it from CSVs
    return row
