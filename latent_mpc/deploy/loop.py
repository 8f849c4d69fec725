"""A fixed-rate control loop around an exported controller, as a ROS 2 node's timer callback would run it
(no ROS dependency): every ``step_s`` (0.1 s, 10 Hz) read the sensors, act, send the command.

``python -m latent_mpc.deploy.loop DIR [--cycles N]`` runs it against a stand-in sensor (an empty road
ahead, the car at 5 m/s; for ours-plus also a stand-in localization on its map) and a stand-in actuator (it
prints), reporting deadline overruns. On a vehicle, ``read_observation``, ``read_pose`` and ``send_command`` are
the node's subscriptions and publisher.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from latent_mpc.deploy import Controller
from latent_mpc.sim.geometry import to_global


def standin_observation(manifest: dict, t_s: float) -> np.ndarray:
    """An empty road: the goal 100 m ahead (closing at 5 m/s), on the centre line, every beam at full range."""
    obs = np.array(manifest["observation"]["high"], dtype=np.float32)  # beams at range, rates at their bound
    obs[:4] = (100.0 - 5.0 * t_s, 0.0, 0.0, 5.0)
    if manifest["observation"]["lidar"]["rate"]:
        obs[4 + manifest["observation"]["lidar"]["beams"]:] = 0.0
    return obs


def standin_pose(c: Controller, t_s: float) -> np.ndarray:
    """The car on its map's centerline, 5 m/s along it from its start: (X [m], Y [m], yaw [rad])."""
    X, Y, yaw = to_global(c.road.line, np.array([5.0 * t_s]), np.zeros(1), np.zeros(1))
    return np.array([X[0], Y[0], yaw[0]])


def run(export: str | Path, cycles: int = 50, read_observation=None, send_command=None, read_pose=None,
        verbose: bool = False) -> dict:
    """``cycles`` control cycles at the export's step length; the loop's timing and the controller's statuses.
    ``read_pose``: the ego's pose on the map at time t, for an export that perceives (ours-plus)."""
    c = Controller.load(export)
    period = c.step_s
    read_observation = read_observation or (lambda t: standin_observation(c.manifest, t))
    read_pose = read_pose or (lambda t: standin_pose(c, t))
    send_command = send_command or (lambda a, delta: None)
    c.reset()
    t0 = time.perf_counter()
    overruns, latency = 0, []
    for k in range(cycles):
        deadline = t0 + (k + 1) * period
        t = k * period
        a, delta = c.act(read_observation(t), pose=read_pose(t) if c.road is not None else None)
        send_command(a, delta)
        latency.append(c.status.act_time_s)
        if verbose:
            print(f"t={k * period:5.1f}s a={a:+.2f} m/s^2 delta={delta:+.3f} rad {c.status.source:7s} "
                  f"act {1e3 * c.status.act_time_s:.2f} ms")
        slack = deadline - time.perf_counter()
        if slack < 0:
            overruns += 1  # the command went out late: a real node would log it and go on
        else:
            time.sleep(slack)
    return {"cycles": cycles, "overruns": overruns, "wall_s": time.perf_counter() - t0,
            "act_p50_ms": 1e3 * float(np.median(latency)), "act_max_ms": 1e3 * float(np.max(latency))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("export", help="an export directory (python -m latent_mpc export)")
    ap.add_argument("--cycles", type=int, default=50)
    args = ap.parse_args()
    print(run(args.export, args.cycles, verbose=True))


if __name__ == "__main__":
    main()
