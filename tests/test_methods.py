"""The method interfaces: non-finite actions, MPC failures mid-episode, and the compare commands."""

import numpy as np
import pandas as pd
import pytest

from baselines.vanilla_rl import ControlGuard
from latent_mpc.cli import main
from latent_mpc.config import EnvConfig, EpisodeConfig, MPCConfig, TrainConfig, make_config
from latent_mpc.methods.ours import LatentMPCEnv


def test_nan_z_falls_back_and_the_episode_continues(make_env):
    env = LatentMPCEnv(make_env(EnvConfig(episode=EpisodeConfig(max_steps=30))), MPCConfig())
    obs, info = env.reset(seed=0)
    z = np.array([10.0, 0.0, 0.0, 8.0, 1.0, 1.0, 0.0, 1.0])
    for _ in range(5):
        obs, *_ , info = env.step(z)
    assert info["mpc_log"]["mpc_success"] and not info["mpc_log"]["fallback"]
    q_x = MPCConfig().q_x  # the logged weights are Q_ref = z_Q * Q_x
    assert [info["mpc_log"][f"q_{n}_ref"] for n in ("x", "y", "psi", "v")] == pytest.approx(z[4:] * q_x)
    obs, r, term, trunc, info = env.step(np.full(8, np.nan))
    assert info["mpc_log"]["nonfinite_action"] and info["mpc_log"]["control_source"] == "shifted"
    assert np.all(np.isfinite(obs)) and not term
    obs, r, term, trunc, info = env.step(z)
    assert info["mpc_log"]["control_source"] == "mpc"


def test_non_converged_solves_are_never_actuated(make_env):
    cfg = MPCConfig(max_iter=1)
    env = LatentMPCEnv(make_env(EnvConfig(episode=EpisodeConfig(max_steps=25))), cfg)
    env.reset(seed=1)
    sources = []
    for _ in range(25):
        obs, r, term, trunc, info = env.step(np.array([10.0, 3.0, 0.5, 8.0, 30.0, 30.0, 30.0, 30.0]))
        sources.append(info["mpc_log"]["control_source"])
        assert not info["mpc_log"]["mpc_success"]  # one iteration never converges
        if term or trunc:
            break
    assert sources[0] == "stop" and set(sources) == {"stop"}  # no previous plan to shift
    assert env.tracker.follower.counts["stop"] == len(sources)


def test_vanilla_nan_control_becomes_a_safe_stop(make_env):
    env = ControlGuard(make_env())
    env.reset(seed=0)
    obs, r, term, trunc, info = env.step(np.array([np.nan, 0.0]))
    assert info["mpc_log"]["nonfinite_action"] and info["control"][0] == pytest.approx(-8.0)


@pytest.fixture(scope="module")
def policies(tmp_path_factory):
    from test_learning import tiny

    from latent_mpc.harness.train import train

    base = tmp_path_factory.mktemp("pol")
    ours = train(tiny("ours", **{"train.total_steps": 50, "sac.init_random_steps": 30}), base / "ours")
    van = train(tiny("vanilla-rl", **{"train.total_steps": 50, "sac.init_random_steps": 30}), base / "van")
    return ours / "policy.pt", van / "policy.pt"


SHORT = ["--episode.max-steps", "40", "--trials", "2", "--seed", "5"]


def test_compare_two_trials_all_methods(policies, tmp_path):
    out = tmp_path / "cmp"
    assert main(["compare", *SHORT, "--traffic", "simplified", "--policy-ours", str(policies[0]),
                 "--policy-vanilla", str(policies[1]), "--out", str(out)]) == 0
    table = pd.read_csv(out / "table.csv")
    assert table.method.tolist() == ["ours", "ours-plus", "vanilla-rl", "hard-mpc", "soft-mpc"]  # ours-plus: shipped
    for col in ("method", "trials", "success_pct", "collision_pct", "timeout_pct", "mean_speed_mps",
                "solve_time_mean_s", "solve_time_median_s", "solve_time_p95_s", "success_ci_low_pct",
                "success_ci_high_pct", "converged_pct", "fallback_pct"):
        assert col in table.columns
    assert (table.trials == 2).all()
    assert table.set_index("method").loc["vanilla-rl", "solves"] == 0
    assert table.set_index("method").loc["hard-mpc", "solve_time_median_s"] > 0
    t = table.set_index("method")
    assert t.loc[["ours", "ours-plus", "hard-mpc", "soft-mpc"], "converged_pct"].min() >= 97.0  # the converged MPCs
    assert np.isnan(t.loc["vanilla-rl", "converged_pct"])
    ep = pd.read_csv(out / "episodes.csv")
    assert len(ep) == 10 and set(ep.seed) == {5, 6}
    steps = pd.read_parquet(out / "steps.parquet")
    ours = steps[steps.method == "ours"]
    assert ours.x_ref.notna().sum() > 0 and ours.q_y_ref.notna().sum() > 0 and "plan_X" in steps.columns
    # each trial starts identically for every method
    first = steps[steps.t == 0].groupby("method")[["X", "Y"]].first()
    assert np.allclose(first.to_numpy(), first.to_numpy()[0])
    assert "| ours |" in (out / "table.md").read_text()


def test_the_test_block_is_its_recorded_draw_and_its_tables_need_a_committed_tree(policies, tmp_path, monkeypatch,
                                                                                  capsys):
    """--split test: trials use the release's test block (the draw its constant records, outside the
    development and validation seeds); from a dirty tree the table is refused unless --eval.allow-dirty."""
    from latent_mpc import config
    from latent_mpc.config import ConfigError, EvalConfig
    from latent_mpc.harness import compare

    draw = np.random.default_rng(20261221).integers(10**6, 10**9, size=100)  # config.TEST_BLOCK_DRAW
    assert "default_rng(20261221).integers(10**6, 10**9, size=100)" in config.TEST_BLOCK_DRAW
    assert list(config.TEST_BLOCK) == draw.tolist() and len(set(config.TEST_BLOCK)) == 100
    assert min(config.TEST_BLOCK) >= 10**6 > TrainConfig().eval_seed + 10**5  # beyond validation seeds
    with pytest.raises(ConfigError, match="test block has 100"):
        EvalConfig(split="test", trials=101)
    args = ["compare", "--episode.max-steps", "20", "--trials", "2", "--split", "test", "--methods", "vanilla-rl",
            "--policy-vanilla", str(policies[1])]
    monkeypatch.setattr(compare, "git_revision", lambda: "0123abc-dirty")
    assert main([*args, "--out", str(tmp_path / "refused")]) != 0
    assert "uncommitted changes" in capsys.readouterr().err and not (tmp_path / "refused").exists()
    assert main([*args, "--eval.allow-dirty", "true", "--out", str(tmp_path / "cmp")]) == 0
    ep = pd.read_csv(tmp_path / "cmp" / "episodes.csv")
    assert ep.seed.tolist() == list(config.TEST_BLOCK[:2])
    assert pd.read_csv(tmp_path / "cmp" / "table.csv").seeds.tolist() == ["test block 2 of 100"]
    from latent_mpc.harness.train import validation_config

    tested = make_config({"eval.split": "test"}, train=True)  # a study evaluating on the test block
    assert validation_config(tested, 100_000, 3).eval.trial_seeds() == [100_000, 100_001, 100_002]  # never in training


def test_a_dying_worker_loses_no_finished_trial(policies, tmp_path, monkeypatch, caplog):
    """Three 5-trial jobs on 2 workers; the worker dies in the last job, after others finished."""
    import re

    from latent_mpc import faults as F

    monkeypatch.setenv(F.KILL_SEED_ENV, "16")  # trial 11 of 12: the third job
    monkeypatch.setenv(F.MARKER_ENV, str(tmp_path / "killed"))
    out = tmp_path / "cmp"
    assert main(["compare", "--episode.max-steps", "20", "--trials", "12", "--seed", "5", "--workers", "2",
                 "--methods", "vanilla-rl", "--policy-vanilla", str(policies[1]), "--out", str(out)]) == 0
    assert (tmp_path / "killed").exists()
    kept = re.search(r"\((\d+) finished job\(s\) kept\)", caplog.text)
    assert kept and int(kept.group(1)) >= 1  # finished jobs survived the broken pool
    ep = pd.read_csv(out / "episodes.csv")
    assert sorted(ep.seed) == list(range(5, 17))


def test_noise_and_transfer_commands(policies, tmp_path):
    assert main(["noise", *SHORT, "--levels", "0,10", "--policy-ours", str(policies[0]),
                 "--out", str(tmp_path / "noise")]) == 0
    t = pd.read_csv(tmp_path / "noise" / "table.csv")
    assert set(t.method) == {"ours", "ours-plus"} and "loss_pct_points" in t  # ours-plus: its shipped policy
    assert t[t.method == "ours"].noise_pct.tolist() == [0, 10]
    assert main(["transfer", *SHORT, "--policy-ours", str(policies[0]), "--policy-vanilla", str(policies[1]),
                 "--out", str(tmp_path / "tr")]) == 0
    t = pd.read_csv(tmp_path / "tr" / "table.csv")
    assert set(t.vehicle) == {"trained", "transfer"}


def test_goal_state_is_ours_carrot_under_its_cap_and_the_real_goal_for_hard_soft():
    """Ours' MPC tracks a goal at most goal_lookahead_m ahead at the goal speed clipped to its plan cap;
    Hard/Soft-MPC track the episode's goal at the paper's goal speed."""
    from latent_mpc.methods.common import goal_state

    info = {"x_goal_m": 275.0, "ego_frenet": np.array([100.0, 0.5, 0.0, 7.0])}
    cfg = MPCConfig()  # goal 10 m/s, ours' cap 8.5 m/s, lookahead 5 m
    assert goal_state(info, cfg).tolist() == [275.0, 0.0, 0.0, 10.0]
    assert goal_state(info, cfg, reference=True).tolist() == [105.0, 0.0, 0.0, 8.5]
    uncapped = MPCConfig(speed_cap_mps=0.0, goal_lookahead_m=0.0)
    assert goal_state(info, uncapped, reference=True).tolist() == [275.0, 0.0, 0.0, 10.0]
