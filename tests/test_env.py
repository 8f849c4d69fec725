"""Environment contract on the real SUMO: check_env, seeding, terminations, collisions, bad input."""

import gymnasium as gym
import libsumo
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from latent_mpc.config import EnvConfig, EpisodeConfig, RewardConfig, RoadConfig, TrafficConfig
from latent_mpc.sim import ENV_ID, ORACLE_COLUMNS, REWARD_TERMS, SumoError
from latent_mpc.sim.controllers import KeepLane


def drive(env, seed, steps, policy):
    obs, info = env.reset(seed=seed)
    out = [obs]
    for _ in range(steps):
        obs, r, term, trunc, info = env.step(policy(obs, info))
        out.append(obs)
        if term or trunc:
            break
    return np.array(out), info


def test_check_env_and_registration(make_env):
    env = make_env()
    check_env(env, skip_render_check=True)
    spec = gym.spec(ENV_ID)
    assert spec.entry_point == "latent_mpc.sim.env:RingRoadEnv"
    assert env.observation_space.shape == (4 + 73,)
    assert env.action_space.low.tolist() == pytest.approx([-9.0, -0.75])


def test_same_seed_same_episode_different_seed_differs(make_env):
    env = make_env()
    ctl = KeepLane(env.road, env.cfg.ego, env.cfg.lidar)
    a, _ = drive(env, 11, 80, ctl)
    ctl.reset()
    b, _ = drive(env, 11, 80, ctl)
    ctl.reset()
    c, _ = drive(env, 12, 80, ctl)
    assert np.array_equal(a, b)
    assert a.shape != c.shape or not np.allclose(a, c)


def test_observation_and_info_contents(make_env):
    env = make_env()
    obs, info = env.reset(seed=3)
    assert obs[0] == pytest.approx(275.0, abs=1e-6)  # x~ at the start = goal distance
    assert obs[3] == pytest.approx(0.0)
    assert np.all((obs[4:] > 0) & (obs[4:] <= 50.0))
    assert info["oracle"].shape == (9, len(ORACLE_COLUMNS))
    assert sorted(set(info["oracle_types"])) == ["bicycle", "motorcycle", "passenger", "van"]
    x_ego = info["ego_frenet"][0]
    ahead = info["oracle"][:, 0] - x_ego
    assert np.all((ahead > 10.0) & (ahead < 140.0))  # spawned 15-135 m ahead (they moved one step)
    obs, r, term, trunc, info = env.step(np.array([2.0, 0.0]))
    assert set(info["reward_terms"]) == set(REWARD_TERMS)
    assert r == pytest.approx(sum(info["reward_terms"].values()))
    assert info["reward_terms"]["forward"] == 0.0  # explicit Euler: the first step from rest moves nothing
    obs, r, term, trunc, info = env.step(np.array([2.0, 0.0]))
    assert info["reward_terms"]["forward"] == pytest.approx(0.2 * 0.1, rel=1e-3)


def test_simplified_traffic_is_six_cars(make_env):
    env = make_env(EnvConfig(traffic=TrafficConfig(mode="simplified")))
    _, info = env.reset(seed=0)
    assert info["oracle_types"] == ["passenger"] * 6


def test_participants_keep_circulating_and_change_lanes(make_env):
    env = make_env(EnvConfig(episode=EpisodeConfig(max_steps=500)))
    obs, info = env.reset(seed=5)
    lanes = {vid: {lane} for vid, lane in zip(info["oracle_ids"], info["oracle"][:, 9])}
    for _ in range(400):
        obs, r, term, trunc, info = env.step(np.array([-1.0, 0.0]))  # ego stays put
        for vid, lane in zip(info["oracle_ids"], info["oracle"][:, 9]):
            lanes[vid].add(lane)
    assert len(info["oracle_ids"]) == 9
    assert np.all(info["oracle"][:, 6] <= 10.0)  # slower than the ego may drive
    assert sum(len(v) > 1 for v in lanes.values()) >= 1


def test_collision_is_detected_by_own_box_overlap(make_env):
    cfg = EnvConfig(road=RoadConfig(lanes=1), traffic=TrafficConfig(count=1, spawn_min_ahead_m=15,
                                                                     spawn_max_ahead_m=30, speed_scale=0.1))
    env = make_env(cfg)
    ctl = KeepLane(env.road, env.cfg.ego, env.cfg.lidar)
    obs, info = env.reset(seed=0)
    for _ in range(200):
        a = ctl(obs, info)
        obs, r, term, trunc, info = env.step(np.array([4.5, a[1]]))
        if term:
            break
    assert info["reason"] == "collision" and info["collision"]
    assert info["collided_with"] == ["p0"]
    assert info["reward_terms"]["coll"] == -100.0  # the paper's, as every environment outside ours' training pays
    assert "sumo_collisions" in info  # SUMO's own report is recorded next to ours


def test_headway_term_grows_as_the_ego_closes_on_a_car(make_env):
    """r_head is 0 by default; with a weight it falls from 0 to -weight as the gap ahead closes."""
    traffic = TrafficConfig(count=1, spawn_min_ahead_m=20, spawn_max_ahead_m=40, speed_scale=0.1)
    runs = {}
    for weight in (0.0, 2.0):
        env = make_env(EnvConfig(road=RoadConfig(lanes=1), traffic=traffic,
                                 reward=RewardConfig(headway_weight=weight)))
        ctl = KeepLane(env.road, env.cfg.ego, env.cfg.lidar)
        obs, info = env.reset(seed=0)
        heads = []
        for _ in range(200):
            obs, r, term, trunc, info = env.step(np.array([4.5, ctl(obs, info)[1]]))
            heads.append(info["reward_terms"]["head"])
            assert r == pytest.approx(sum(info["reward_terms"].values()))
            if term:
                break
        assert info["reason"] == "collision"
        runs[weight] = np.array(heads)
        env.close()  # one libsumo simulation per process
    assert np.all(runs[0.0] == 0.0)
    head = runs[2.0][:-1]  # up to the step before the crash
    assert head[0] == 0.0 and head[-1] == -2.0  # clear at the start, the full envelope just before the crash
    assert np.all(np.diff(head) <= 0) and len(set(head)) >= 4  # graded, never easing while the gap closes
    assert len(runs[2.0]) == len(runs[0.0])  # the reward does not change the drive


def test_off_road_timeout_and_success(make_env):
    env = make_env(EnvConfig(episode=EpisodeConfig(max_steps=40, goal_distance_m=12.0, start_lane=2,
                                                   offroad_end_m=0.5)))
    obs, info = env.reset(seed=1)
    for _ in range(40):
        obs, r, term, trunc, info = env.step(np.array([3.0, 0.75]))
        if term or trunc:
            break
    assert info["reason"] == "off_road" and term and info["reward_terms"]["road"] <= -100.0  # + the end penalty
    obs, info = env.reset(seed=1)
    for _ in range(40):
        obs, r, term, trunc, info = env.step(np.array([0.0, 0.0]))
    assert info["reason"] == "timeout" and trunc and not term and info["reward_terms"]["time"] == -100.0
    ctl = KeepLane(env.road, env.cfg.ego, env.cfg.lidar)
    _, info = drive(env, 2, 40, ctl)
    assert info["reason"] == "success"
    assert info["reward_terms"]["speed"] == pytest.approx(info["mean_speed_mps"]) and info["mean_speed_mps"] > 0


def test_bad_actions(make_env):
    env = make_env()
    env.reset(seed=0)
    before = env.state.copy()
    for bad in (np.array([np.nan, 0.0]), np.array([0.0, np.inf]), np.array([1.0])):
        with pytest.raises(ValueError, match="finite"):
            env.step(bad)
    assert np.array_equal(env.state, before)  # nothing was applied or forwarded
    _, _, _, _, info = env.step(np.array([50.0, -3.0]))
    assert info["action_clipped"]
    assert info["control"][1] == pytest.approx(-0.75)
    assert info["control"][0] == pytest.approx(3.0)  # clipped to 4.5, then full throttle = 3 m/s^2
    with pytest.raises(RuntimeError, match="reset"):
        fresh = env
        fresh._done = True
        fresh.step(np.zeros(2))


def test_second_env_in_one_process_is_refused(make_env):
    env = make_env()
    env.reset(seed=0)
    other = make_env()
    with pytest.raises(SumoError, match="one per process"):
        other.reset(seed=0)
    env.close()
    other.reset(seed=0)  # once the first is closed, the second may run


def test_sumo_failure_does_not_poison_next_reset(make_env):
    env = make_env()
    env.reset(seed=0)
    env.step(np.zeros(2))
    libsumo.vehicle.remove("ego")  # the simulation loses the ego behind the env's back
    with pytest.raises(SumoError, match="SUMO failed while"):
        env.step(np.zeros(2))
    obs, info = env.reset(seed=0)
    obs2, *_ = env.step(np.zeros(2))
    assert np.all(np.isfinite(obs2)) and info["reason"] == "running"


def test_ego_vanishing_ends_the_episode_with_a_reason(make_env):
    env = make_env(EnvConfig(episode=EpisodeConfig(offroad_end_m=100.0)))
    obs, info = env.reset(seed=0)
    for _ in range(300):  # off the road without the off-road ending: SUMO drops the ego
        obs, r, term, trunc, info = env.step(np.array([3.0, 0.1]))
        if term:
            break
    assert info["reason"] == "ego_lost" and term


def test_lidar_range_rates_are_the_scan_differences(make_env):
    from latent_mpc.config import LidarConfig

    env = make_env(EnvConfig(lidar=LidarConfig(rate=True, rate_max_mps=15.0)))
    n = env.cfg.lidar.beams
    assert env.observation_space.shape == (4 + 2 * n,)
    low, high = env.feature_ranges()
    assert len(low) == 4 + 2 * n and low[-1] == -15.0 and high[-1] == 15.0
    obs, info = env.reset(seed=3)
    assert np.all(obs[4 + n:] == 0.0)  # no previous scan yet
    ctl = KeepLane(env.road, env.cfg.ego, env.cfg.lidar)
    prev = info["lidar"]
    moving = 0
    for _ in range(40):
        obs, _, term, trunc, info = env.step(ctl(obs, info))
        want = np.clip((info["lidar"] - prev) / env.cfg.step_s, -15.0, 15.0).astype(np.float32)
        assert np.array_equal(obs[4 + n:], want) and np.array_equal(obs[4:4 + n], info["lidar"].astype(np.float32))
        moving += int(np.any(want != 0))
        prev = info["lidar"]
        if term or trunc:
            break
    assert moving > 10  # the scene moves: the rates are not all zero
