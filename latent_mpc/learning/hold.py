"""The decision hold as a vector-environment wrapper: SMDP transitions of actions held for k steps.

A policy decides every ``every`` env steps and its action is held in between (the MPC still replans
each step with it). Each sub-environment decides on its own clock: after a reset, or once its last
decision has been held ``every`` steps. The wrapper emits, in ``info["transitions"]``, one learner
transition per decision that ended on this step (its hold ran out or its episode ended): the
observation it was taken on, the action, the discounted sum of the rewards over the held steps
(sum_j gamma^j r_j) and the observation after them; the learner bootstraps it with gamma^k.
Imports numpy and gymnasium only.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np


class DecisionHold(gym.vector.VectorWrapper):
    """Hold each sub-environment's action for ``every`` steps; see the module docstring.

    ``needs_decision`` is the mask of sub-environments whose next action is read from the actions given
    to :meth:`step_async` (the others keep theirs). A reset (of all or of ``options['reset_mask']``)
    makes those sub-environments decide afresh.
    """

    def __init__(self, env: gym.vector.VectorEnv, every: int, gamma: float):
        super().__init__(env)
        n, act_dim = env.num_envs, env.single_action_space.shape[0]
        self.every, self.gamma = every, gamma
        self.held = np.zeros((n, act_dim), dtype=np.float32)  # each sub-environment's action in force
        self.left = np.zeros(n, dtype=int)  # env steps it is still held for (0: decide now)
        self.obs: np.ndarray | None = None  # the latest observation of each sub-environment
        self._start = self._ret = self._disc = None  # each decision's observation, return so far, gamma^j

    @property
    def needs_decision(self) -> np.ndarray:
        return self.left == 0

    def reset(self, *, seed=None, options=None):
        mask = (options or {}).get("reset_mask")  # read first: the vector env takes it out of the options
        mask = np.ones(self.num_envs, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
        obs, info = self.env.reset(seed=seed, options=options)
        if self.obs is None:
            self.obs = obs
            self._start, self._ret, self._disc = np.zeros_like(obs), np.zeros(self.num_envs), np.ones(self.num_envs)
        self.obs = np.where(mask[:, None], obs, self.obs)
        self.left[mask] = 0
        return self.obs, info

    def step_async(self, actions: np.ndarray) -> None:
        """Start one env step; the sub-environments in :attr:`needs_decision` take their row of ``actions``."""
        need = self.needs_decision
        if need.any():
            self.held[need] = np.asarray(actions, dtype=np.float32)[need]
            self._start[need], self._ret[need], self._disc[need] = self.obs[need], 0.0, 1.0
            self.left[need] = self.every
        self.env.step_async(self.held)

    def step_wait(self):
        obs, r, term, trunc, info = self.env.step_wait()
        done = term | trunc
        self._ret += self._disc * r
        self._disc *= self.gamma
        self.left -= 1
        fin = (self.left == 0) | done  # a decision's transition ends: after its held steps, or with its episode
        info["transitions"] = {"mask": fin, "observation": self._start[fin].copy(), "action": self.held[fin].copy(),
                               "return": self._ret[fin].copy(), "next_observation": obs[fin]}
        self.left[done] = 0
        self.obs = obs
        return obs, r, term, trunc, info

    def step(self, actions):
        self.step_async(actions)
        return self.step_wait()
