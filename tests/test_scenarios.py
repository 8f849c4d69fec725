"""Scenarios as data: the shipped files, their nets, a user's own scenario, and what is refused before SUMO starts."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from latent_mpc.config import ConfigError, RoadConfig, load_scenario, make_config, scenario_names
from latent_mpc.sim import NetError
from latent_mpc.sim.controllers import KeepLane
from latent_mpc.sim.env import road_env
from latent_mpc.sim.network import NETS_DIR, build_course, course_points, load_road, netconvert, road_net


def test_every_shipped_scenario_loads_and_the_cli_lists_it():
    names = scenario_names()
    assert {"ring", "winding"} <= set(names)
    out = subprocess.run([sys.executable, "-m", "latent_mpc", "scenarios"], capture_output=True, text=True, check=True)
    for name in names:
        sc = load_scenario(name)
        assert sc.description and f"{name} " in out.stdout and sc.description in out.stdout
    assert make_config({}).env.scenario == "ring" and make_config({}).env.road == RoadConfig()  # the default is as before


def test_the_winding_net_is_what_its_course_and_its_plain_xml_build(tmp_path):
    """Committed: the course's plain node/edge XML and the net netconvert makes of it, byte for byte."""
    cfg = make_config({"env.scenario": "winding"}).env
    committed = road_net(cfg.road, "winding")
    assert committed.parent == NETS_DIR
    rebuilt = build_course("winding", cfg.road, tmp_path)
    for suffix in (".nod.xml", ".edg.xml", ".net.xml"):
        name = committed.name.replace(".net.xml", suffix)
        assert (tmp_path / name).read_bytes() == (NETS_DIR / name).read_bytes(), name
    stem = str(NETS_DIR / committed.name.removesuffix(".net.xml"))
    again = netconvert(Path(stem + ".nod.xml"), Path(stem + ".edg.xml"), tmp_path / "again.net.xml")
    assert again.read_bytes() == rebuilt.read_bytes() == committed.read_bytes()


def test_the_winding_course_bends_both_ways_within_60_m_and_closes():
    sc = load_scenario("winding")
    pts = course_points(sc.course, 1.0)
    closed = np.vstack([pts, pts[:1]])
    assert np.linalg.norm(closed[-1] - closed[-2]) < 1.1  # the second half ends where the first began
    d = np.diff(closed, axis=0)
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    curvature = np.diff(heading) / np.linalg.norm(d[1:], axis=1)
    assert heading[-1] - heading[0] == pytest.approx(2 * np.pi, abs=0.05)  # one turn: a simple loop
    assert curvature.max() >= 1 / 60 and curvature.min() <= -1 / 60  # left and right bends of radius <= 60 m
    road = load_road(road_net(make_config({"env.scenario": "winding"}).env.road, "winding"))
    assert road.lanes == 3 and road.centerline.length_m == pytest.approx(2 * sum(a for a, _ in sc.course), rel=1e-3)


def test_keep_lane_drives_the_winding_course_on_the_road(make_env):
    # the middle lane: KeepLane brakes for what its front beams see, and in the hairpins they see the outer
    # boundary 1.75 m beside the outer lane
    cfg = make_config({"env.scenario": "winding", "env.traffic.count": 0, "env.episode.start_lane": 1}).env
    env = make_env(cfg)
    ctrl = KeepLane(env.road, cfg.ego, cfg.lidar)
    obs, info = env.reset(seed=3)
    ys, vs = [], []
    for _ in range(500):
        obs, r, term, trunc, info = env.step(ctrl(obs, info))
        ys.append(info["ego_frenet"][1])
        vs.append(info["ego_frenet"][3])
        if term or trunc:
            break
    assert info["reason"] == "success"  # the goal 275 m ahead, through at least one bend (a third of the course)
    assert np.ptp(ys) < 1.0 and np.mean(vs) > 5.0  # in its lane through the bends, at speed


def _user_scenario(tmp_path, **changes):
    """A user's scenario file with its own net (the ring's, copied): the worked example of docs/extending.md."""
    shutil.copy(road_net(RoadConfig()), tmp_path / "my_road.net.xml")
    data = {"description": "my ring, shorter episodes", "net": "my_road.net.xml",
            "config": {"env.episode.goal_distance_m": 120.0, "env.traffic.mode": "simplified"}, **changes}
    path = tmp_path / "my_scenario.json"
    path.write_text(json.dumps(data))
    return path


def test_a_users_scenario_file_with_its_own_net_runs_an_episode(tmp_path, make_env):
    cfg = make_config({"env.scenario": str(_user_scenario(tmp_path))})
    assert cfg.env.episode.goal_distance_m == 120.0 and cfg.env.road.net_file.endswith("my_road.net.xml")
    assert make_config({"env.scenario": str(_user_scenario(tmp_path)), "env.episode.goal_distance_m": 90.0}
                       ).env.episode.goal_distance_m == 90.0  # the command line wins over the scenario
    env = make_env(cfg.env)
    obs, info = env.reset(seed=0)
    assert info["x_goal_m"] - info["ego_frenet"][0] == pytest.approx(120.0) and len(env.ids) == 6


@pytest.mark.parametrize("changes, field", [
    ({"corse": []}, "scenario.corse"),
    ({"description": ""}, "scenario.description"),
    ({"net": "nope.net.xml"}, "scenario.net"),
    ({"course": [[10.0, 0.0]]}, "scenario.course"),
    ({"config": {"env.episode.goal_distance_m": -5.0}}, "episode.goal_distance_m"),
    ({"config": {"env.road.lanez": 2}}, "road.lanez"),
    ({"config": {"env.scenario": "ring"}}, "scenario.config"),
])
def test_a_malformed_scenario_is_refused_naming_the_field(tmp_path, changes, field):
    with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
        make_config({"env.scenario": str(_user_scenario(tmp_path, **changes))})


def test_a_net_that_disagrees_with_the_configuration_is_refused_before_sumo_starts(tmp_path, make_env):
    """(The env checks the net before it builds its SUMO: the suite's fixture sees no simulation left.)"""
    path = _user_scenario(tmp_path, config={"env.road.lanes": 2})
    with pytest.raises(NetError, match="road.lanes"):
        make_env(make_config({"env.scenario": str(path)}).env)
    with pytest.raises(ConfigError, match="scenario"):
        make_config({"env.scenario": "no-such-scenario"})


def test_y_ref_spans_the_scenarios_outer_lane_centres_unless_given(tmp_path):
    assert make_config({}).mpc.ranges.y_ref_m == (-3.5, 3.5)  # the ring's 3 lanes of 3.5 m, as before
    two = _user_scenario(tmp_path, config={"env.road.lanes": 2, "env.road.lane_width_m": 3.0})
    assert make_config({"env.scenario": str(two)}).mpc.ranges.y_ref_m == (-1.5, 1.5)
    assert make_config({"env.scenario": str(two), "mpc.ranges.y_ref_m": (-1.0, 0.5)}).mpc.ranges.y_ref_m == (-1.0, 0.5)


def _keep_lane(env, lane_y, steps=500):
    """Drive at 8 m/s holding lateral offset lane_y; the last info."""
    info = env.reset(seed=3)[1]
    for _ in range(steps):
        x, y, psi, v = info["ego_frenet"]
        *_, term, trunc, info = env.step(np.array([0.8 * (8.0 - v), -0.05 * (y - lane_y) - 0.8 * psi]))
        if term or trunc:
            break
    return info


def test_an_open_route_with_a_lane_drop_is_driven_and_its_ended_lane_is_off_the_road():
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    from latent_mpc.sim import ROAD_ENV_ID

    assert "lanedrop" in scenario_names()
    cfg = make_config({"env.scenario": "lanedrop"})
    assert (cfg.env.road.lanes, cfg.env.road.circumference_m, cfg.mpc.ranges.y_ref_m) == (3, 640.0, (-3.5, 3.5))
    env = gym.make(ROAD_ENV_ID, scenario="lanedrop", **{"env.traffic.count": 0, "env.episode.start_lane": 0})
    try:
        check_env(env.unwrapped, skip_render_check=True)
        road = env.unwrapped.road
        assert not road.closed and [n for _, n in road.lane_sets] == [3, 2]
        kept = _keep_lane(env, -3.5)  # the right lane: it ends after 320 m (SUMO may drop the ego first, at the
        assert kept["reason"] in ("off_road", "ego_lost") and 310.0 < kept["ego_frenet"][0] < 340.0  # junction)
        left = _keep_lane(env, 3.5)  # the left lane goes on to the goal
        assert left["reason"] == "success" and left["ego_frenet"][0] >= left["x_goal_m"]
    finally:
        env.close()
    with pytest.raises(ConfigError, match="beyond the route's"):
        road_env("lanedrop", **{"env.episode.goal_distance_m": 620.0})


def test_on_an_open_route_traffic_spawns_only_where_its_lane_exists():
    env = road_env("lanedrop", **{"env.traffic.mode": "simplified", "env.episode.start_x_m": (200.0, 300.0),
                                  "env.episode.goal_distance_m": 300.0})
    try:
        road = env.unwrapped.road
        for seed in range(4):
            _, info = env.reset(seed=seed)
            o = info["oracle"]
            assert len(o) == 6
            right, left = road.bounds_at(o[:, 0])
            assert np.all((o[:, 1] > right) & (o[:, 1] < left))  # every participant inside the road at its x
        assert (o[:, 0] > road.lane_sets[1][0]).any()  # some beyond the drop, in the two lanes left there
    finally:
        env.close()


def test_an_episode_on_an_open_route_renders(tmp_path):
    from latent_mpc.cli import main
    from latent_mpc.harness.render import EpisodeLog, render_png

    assert main(["rollout", "--scenario", "lanedrop", "--controller", "keep-lane", "--episodes", "1",
                 "--episode.max-steps", "60", "--traffic", "simplified", "--out", str(tmp_path / "r")]) == 0
    log = EpisodeLog(tmp_path / "r", 0)
    assert not log.road.closed
    png = render_png(log, float(log.steps.t.iloc[-1]), tmp_path / "frame.png")
    assert png.stat().st_size > 10_000


def test_a_merge_sends_its_ramp_cars_into_the_main_lanes_ahead_of_the_ego():
    cfg = make_config({"env.scenario": "merge"})
    assert cfg.mpc.ranges.y_ref_m == (-7.0, 3.5)  # ours' y_ref spans the acceleration lane's centre too
    env = road_env("merge", **{"env.traffic.mode": "simplified"})
    try:
        road = env.road
        assert [n for _, n in road.lane_sets] == [3, 4, 3] and road.ramp_route == ("ramp", "e1", "e2")
        _, info = env.reset(seed=0)
        start_x = info["ego_frenet"][0]
        merged = {}
        for _ in range(250):  # the ego waits; SUMO's own models merge the ramp cars in
            *_, info = env.step(np.array([-3.0, 0.0]))
            for vid, row in zip(info["oracle_ids"], info["oracle"]):
                if vid in ("p4", "p5") and row[0] > road.lane_sets[1][0] and row[1] > -5.25:
                    merged.setdefault(vid, row[0])
        assert set(merged) == {"p4", "p5"} and min(merged.values()) > start_x  # both merged in ahead of the ego
    finally:
        env.close()
    with pytest.raises(ConfigError, match="traffic.ramp_count.*has none"):
        road_env("lanedrop", **{"env.traffic.ramp_count": 1})


def test_every_ramp_car_is_placed_clear_of_the_next_and_a_crowded_ramp_is_refused():
    from latent_mpc.config import PASSENGER
    from latent_mpc.sim.traffic import TrafficError, ramp_positions

    cars = (PASSENGER,) * 3
    for seed in range(200):  # two independent draws overlapped on 17 of the test block's 100 merge trials
        pos = ramp_positions(np.random.default_rng(seed), cars, 150.0, 4.0)
        assert len(pos) == 3 and np.all(np.diff(pos) >= PASSENGER.length_m + 4.0)
        assert 0.15 * 150 <= pos[0] and pos[-1] <= 0.75 * 150
    assert ramp_positions(np.random.default_rng(0), (), 150.0, 4.0) == []
    with pytest.raises(TrafficError, match="do not fit"):
        ramp_positions(np.random.default_rng(0), cars * 4, 60.0, 4.0)
    env = road_env("merge", **{"env.traffic.mode": "simplified"})
    try:
        for seed in (877179296, 48074769, 764536449):  # test-block trials SUMO could not fill before
            _, info = env.reset(seed=seed)
            assert len(info["oracle_ids"]) == 6
    finally:
        env.close()


def test_a_users_open_route_through_their_own_net_runs_and_a_route_that_is_not_connected_is_refused(tmp_path):
    from latent_mpc.sim.network import build_route

    build_route("mine", [(300.0, 0.0, 3), (300.0, 0.0, 2)], 3.5, 3.0, out_dir=tmp_path)
    good = {"description": "my lane drop", "net": "mine.net.xml", "edges": ["e0", "e1"],
            "config": {"env.road.circumference_m": 600.0, "env.episode.start_x_m": [10.0, 20.0],
                       "env.episode.goal_distance_m": 250.0}}
    (tmp_path / "mine.json").write_text(json.dumps(good))
    env = road_env(str(tmp_path / "mine.json"), **{"env.traffic.mode": "simplified"})
    try:
        assert not env.road.closed and [n for _, n in env.road.lane_sets] == [3, 2]
        _, info = env.reset(seed=0)
        assert 10.0 <= info["ego_frenet"][0] <= 20.0 and len(info["oracle"]) == 6
    finally:
        env.close()
    (tmp_path / "bad.json").write_text(json.dumps({**good, "edges": ["e1", "e0"]}))
    with pytest.raises(NetError, match="'e0' does not follow 'e1'"):
        road_env(str(tmp_path / "bad.json"))
    (tmp_path / "alone.json").write_text(json.dumps({"description": "x", "edges": ["e0"]}))
    with pytest.raises(ConfigError, match="scenario.edges"):
        load_scenario(str(tmp_path / "alone.json"))
