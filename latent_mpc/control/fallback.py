"""What reaches the actuator: a converged plan or a fallback, never a non-converged iterate.

A converged solve is actuated ('mpc'). After a solve that did not converge the shifted previous
converged plan is used for as long as it lasts ('shifted'), then the vehicle's safe stop
(``EgoConfig.safe_stop``: full brake, straight wheels; 'stop'). Every kind is counted.
"""

from __future__ import annotations

import numpy as np

from latent_mpc.config import EgoConfig
from latent_mpc.control.mpc import MPCSolution


class PlanFollower:
    """Turns a sequence of MPC solutions into controls, with the fallback above."""

    def __init__(self, ego: EgoConfig):
        self.ego = ego
        self.plan: np.ndarray | None = None
        self.index = 0
        self.counts = {"shifted": 0, "stop": 0}

    def reset(self) -> None:
        """Start of an episode: no previous plan, counts back to zero."""
        self.plan, self.index = None, 0
        self.counts = {"shifted": 0, "stop": 0}

    def control(self, sol: MPCSolution | None) -> tuple[np.ndarray, str]:
        """(control (a, delta), source) where source is 'mpc', 'shifted' or 'stop'."""
        if sol is not None and sol.success:
            self.plan, self.index = sol.u, 0
            return sol.u[0].copy(), "mpc"
        if self.plan is not None and self.index + 1 < len(self.plan):
            self.index += 1
            self.counts["shifted"] += 1
            return self.plan[self.index].copy(), "shifted"
        self.counts["stop"] += 1
        return np.array(self.ego.safe_stop), "stop"
