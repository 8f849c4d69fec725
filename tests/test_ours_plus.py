"""ours-plus (issue 48): ours' policy interface, its MPC also keeping clear of what its own lidar sees."""

import gymnasium as gym
import numpy as np

from latent_mpc.config import make_config
from latent_mpc.harness.train import train
from latent_mpc.methods.registry import USES_ORACLE, method_env
from latent_mpc.sim import RingRoadEnv


class ScrambledOracle(gym.Wrapper):
    """The environment with every oracle entry replaced by noise (what a method that read it would see)."""

    def __init__(self, env):
        super().__init__(env)
        self.rng = np.random.default_rng(0)

    def _scramble(self, info):
        info["oracle"] = self.rng.normal(size=np.shape(info["oracle"])) * 100.0
        return info

    def reset(self, **kw):
        obs, info = self.env.reset(**kw)
        return obs, self._scramble(info)

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        return obs, r, term, trunc, self._scramble(info)


def _episode(env, seed, steps=60):
    """The controls the method actuates for a fixed sequence of decisions z (and what its MPC saw)."""
    rng = np.random.default_rng(1)
    low, high = env.action_space.low, env.action_space.high
    env.reset(seed=seed)
    controls, perceived, converged = [], [], []
    for _ in range(steps):
        z = rng.uniform(low, high)
        z[:4] = [15.0, 0.0, 0.0, 8.0]  # drive on at 8 m/s along the road centre: into the traffic ahead
        _, _, term, trunc, info = env.step(z)
        controls.append(env.tracker.u_prev.copy())
        perceived.append(info["mpc_log"].get("perceived", 0))
        converged.append(info["mpc_log"]["mpc_success"])
        if term or trunc:
            break
    return np.array(controls), np.array(perceived), np.array(converged)


def test_ours_plus_reads_no_oracle_its_actions_are_bit_identical_with_the_oracle_scrambled():
    assert USES_ORACLE["ours-plus"] is False
    cfg = make_config({"env.traffic.mode": "simplified", "train.method": "ours-plus"}, train=True)
    base = RingRoadEnv(cfg.env, oracle=True)
    try:
        env = method_env("ours-plus", base, cfg.mpc)
        assert env.tracker.mpc.M == cfg.mpc.perceived_obstacles == 3 != cfg.mpc.safety.max_obstacles
        plain = _episode(env, seed=11)
        scrambled = _episode(method_env("ours-plus", ScrambledOracle(base), cfg.mpc), seed=11)
    finally:
        base.close()
    assert np.array_equal(plain[0], scrambled[0]) and len(plain[0]) > 20
    assert plain[1].max() >= 1  # it did see traffic through its lidar
    assert plain[2].mean() >= 0.95  # and its MPC converged


def test_under_observation_noise_ours_plus_perceives_the_noisy_scan_and_ours_mpc_reads_no_observation():
    """The comparison puts the noise under the method (``harness.compare.run_trials``): for fixed decisions,
    ours' controls are the same with and without it (its MPC reads the ego state, not the observation),
    ours-plus' differ (its obstacles come from the noisy scan)."""
    from latent_mpc.methods.registry import ObservationNoise

    cfg = make_config({"env.traffic.mode": "simplified", "train.method": "ours-plus"}, train=True)
    base = RingRoadEnv(cfg.env, oracle=True)
    try:
        runs = {(m, pct): _episode(method_env(m, ObservationNoise(base, pct) if pct else base, cfg.mpc), seed=11)[0]
                for m in ("ours", "ours-plus") for pct in (0, 10)}
    finally:
        base.close()
    assert np.array_equal(runs["ours", 0], runs["ours", 10])
    n = min(len(runs["ours-plus", 0]), len(runs["ours-plus", 10]))
    assert not np.array_equal(runs["ours-plus", 0][:n], runs["ours-plus", 10][:n])


def test_ours_plus_trains_and_its_policy_drives_in_compare(tmp_path):
    from latent_mpc.harness.compare import compare

    tiny = {"train.total_steps": 160, "sac.init_random_steps": 100, "sac.update_every": 20,
            "sac.updates_per_round": 4, "sac.batch_size": 16, "train.eval_every": 160, "train.eval_episodes": 1,
            "train.checkpoint_every": 80, "env.episode.max_steps": 40, "train.threads": 1, "train.workers": 1}
    run = train(make_config({**tiny, "train.method": "ours-plus"}, train=True), tmp_path / "plus")
    import torch

    assert torch.load(run / "policy.pt", weights_only=False)["method"] == "ours-plus"
    from latent_mpc.learning.policy import policy_interface

    recorded = policy_interface("ours-plus", run / "policy.pt")  # what its trials are run under
    assert (recorded["mpc.speed_cap_mps"], recorded["mpc.perceived_obstacles"]) == (0.0, 3)
    cfg = make_config({"eval.trials": 2, "eval.workers": 1, "env.traffic.mode": "simplified",
                       "env.episode.max_steps": 40})
    out = compare(cfg, ["ours-plus"], {"ours-plus": str(run / "policy.pt")}, tmp_path / "cmp")
    import pandas as pd

    t = pd.read_csv(out / "table.csv")
    assert list(t.method) == ["ours-plus"] and t.converged_pct.iloc[0] >= 95.0
    from latent_mpc.deploy import Controller
    from latent_mpc.deploy.export import export

    c = Controller.load(export(run / "policy.pt", tmp_path / "exp", "ours-plus"))  # deployable, with its map
    assert c.manifest["method"] == "ours-plus" and c.road is not None and c.manifest["perception"]["map"] == "map.json"
    steps = pd.read_parquet(out / "steps.parquet").dropna(subset=["perceived"])  # what its constraints saw
    assert len(steps) > 20 and (steps.seen_X.map(len) == steps.perceived).all()
    from latent_mpc.harness.render import EpisodeLog, render_png

    row = steps[steps.perceived > 0].iloc[0]  # a frame with perceived objects renders them (dashed boxes)
    png = render_png(EpisodeLog(out, int(row.episode), "ours-plus"), float(row.t), tmp_path / "seen.png")
    assert png.stat().st_size > 10_000
