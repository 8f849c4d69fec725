"""Cold-start convergence of ours' MPC on braking references (no previous plan to warm-start from).

A grid of references inside or near the stopping distance: the ego at v0 [m/s] with x_ref 0 / 2 / 5 m
ahead at v_ref 0.5 m/s, z_Qx in {1, 10, 50}, z_Qv in {1, 50} (z_Qy = z_Qpsi = 1), the goal 5 m ahead at
the default goal speed, as ours' environment poses it. Each problem is solved once, right after a
``reset()`` (so only the cold start exists), with the default preset and with IPOPT on the same posed
problem (one controller each, built once); prints converged counts and median iterations and solve times per ego speed. Not a timed test:
the number to read is how many converge (a failed solve is never actuated).
Run: ``.venv/bin/python benchmarks/cold_starts.py``.
"""

from __future__ import annotations

import itertools

import numpy as np

from latent_mpc.config import MPCConfig
from latent_mpc.control import ReferenceMPC

SPEEDS_MPS = (3.0, 5.0, 7.0, 8.5)
GRID = list(itertools.product((0.0, 2.0, 5.0), (1.0, 10.0, 50.0), (1.0, 50.0)))  # (x_ref [m], z_Qx, z_Qv)


def main() -> None:
    for name, cfg in (("fast (fatrop)", MPCConfig()), ("fast, IPOPT backend", MPCConfig(backend="ipopt"))):
        mpc, total = ReferenceMPC(cfg), 0
        goal = np.array([5.0, 0.0, 0.0, cfg.goal_speed_mps])
        for v0 in SPEEDS_MPS:
            sols = []
            for x_ref, q_x, q_v in GRID:
                mpc.reset()
                z = np.array([x_ref, 0.0, 0.0, 0.5, q_x, 1.0, 1.0, q_v])
                sols.append(mpc.solve(np.array([0.0, 0.0, 0.0, v0]), np.zeros(2), goal, z))
            ok = sum(s.success for s in sols)
            total += ok
            print(f"{name:22s} v0 {v0:4.1f} m/s: {ok:2d}/{len(sols)} converged, median "
                  f"{np.median([s.iterations for s in sols]):5.0f} iterations, "
                  f"{np.median([s.solve_time_s for s in sols]) * 1e3:6.1f} ms")
        print(f"{name:22s} all: {total}/{len(SPEEDS_MPS) * len(GRID)} converged")


if __name__ == "__main__":
    main()
