"""Parallel environments are separate processes (libsumo: one simulation per process)."""

import gymnasium as gym
import numpy as np

from latent_mpc.sim import ENV_ID


def test_two_worker_processes_step_independently_and_deterministically():
    env_id = f"latent_mpc.sim:{ENV_ID}"  # "module:id" makes each spawned worker import (and register) it
    envs = gym.vector.AsyncVectorEnv([lambda: gym.make(env_id), lambda: gym.make(env_id)], context="spawn")
    try:
        obs, _ = envs.reset(seed=[7, 7])
        same = [obs]
        for _ in range(30):
            obs, *_ = envs.step(np.tile([1.0, 0.0], (2, 1)))
            same.append(obs)
        same = np.array(same)
        assert np.array_equal(same[:, 0], same[:, 1])  # same seed in two processes: same episode
        obs, _ = envs.reset(seed=[7, 8])
        assert not np.allclose(obs[0], obs[1])
    finally:
        envs.close()
