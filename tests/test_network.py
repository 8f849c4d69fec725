"""Ring building with netconvert and validation of malformed nets (without crashing the process)."""

import pytest

from latent_mpc.config import EnvConfig, RoadConfig
from latent_mpc.sim import NetError, RingRoadEnv
from latent_mpc.sim.network import build_ring, load_road, preflight, road_net


def test_build_is_reproducible_and_matches_config(tmp_path):
    road_cfg = RoadConfig(circumference_m=400.0, lanes=2, lane_width_m=3.2)
    a = build_ring(road_cfg, tmp_path / "a")
    b = build_ring(road_cfg, tmp_path / "b")
    assert a.read_bytes() == b.read_bytes()
    road = load_road(a)
    assert road.lanes == 2 and road.lane_width_m == pytest.approx(3.2)
    assert road.centerline.length_m == pytest.approx(400.0, rel=2e-3)
    assert road.edges == ("e0", "e1", "e2", "e3")


def test_committed_default_net_is_what_make_nets_builds(tmp_path):
    committed = road_net(RoadConfig())
    rebuilt = build_ring(RoadConfig(), tmp_path)
    assert committed.read_bytes() == rebuilt.read_bytes()


def test_truncated_net_is_a_clear_error_not_a_segfault(tmp_path):
    good = road_net(RoadConfig())
    bad = tmp_path / "truncated.net.xml"
    bad.write_bytes(good.read_bytes()[: len(good.read_bytes()) // 2])
    with pytest.raises(NetError, match="truncated.net.xml"):
        RingRoadEnv(EnvConfig(road=RoadConfig(net_file=str(bad))))
    with pytest.raises(NetError):
        preflight(bad)


def test_missing_and_non_road_nets(tmp_path):
    with pytest.raises(NetError, match="does not exist"):
        road_net(RoadConfig(net_file=str(tmp_path / "nope.net.xml")))
    (tmp_path / "l.nod.xml").write_text('<nodes><node id="a" x="0" y="0"/><node id="b" x="100" y="0"/></nodes>')
    (tmp_path / "l.edg.xml").write_text('<edges><edge id="ab" from="a" to="b" numLanes="2"/></edges>')
    import subprocess

    from latent_mpc.sim.network import sumo_binary

    subprocess.run([sumo_binary("netconvert"), "-n", str(tmp_path / "l.nod.xml"), "-e", str(tmp_path / "l.edg.xml"),
                    "-o", str(tmp_path / "line.net.xml")], check=True, capture_output=True)
    with pytest.raises(NetError, match="not a single ring"):
        load_road(tmp_path / "line.net.xml")


LANEDROP = [(300.0, 0.0, 3), (300.0, 0.0, 2)]
MERGE = [(250.0, 0.0, 3), (150.0, 0.0, 4), (300.0, 1 / 150.0, 3)]  # an acceleration lane, then a left bend


def test_an_open_route_with_a_lane_drop_has_its_lane_sets_and_boundaries_along_x(tmp_path):
    import numpy as np

    from latent_mpc.sim.network import build_route, load_route

    net = build_route("drop", LANEDROP, 3.5, 3.0, out_dir=tmp_path)
    again = build_route("drop", LANEDROP, 3.5, 3.0, out_dir=tmp_path / "again")
    assert net.read_bytes() == again.read_bytes()  # a byte-identical rebuild
    preflight(net)
    road = load_route(net, ["e0", "e1"])
    assert not road.closed and road.lanes == 3 and road.lane_width_m == 3.5
    assert road.lane_sets[0] == (0.0, 3) and road.lane_sets[1][1] == 2
    assert 290 < road.lane_sets[1][0] < 300  # from e0's end: no lane of it in the junction
    x = np.array([10.0, 250.0, 350.0, 590.0])
    right, left = road.bounds_at(x)
    assert np.allclose(left, 5.25) and np.allclose(right, [-5.25, -5.25, -1.75, -1.75])  # the right lane ended
    assert road.lane_center_y(0, 10.0) == -3.5 and road.lane_center_y(0, 400.0) == 0.0  # lane 0 is the next one
    assert abs(road.centerline.length_m - 600.0) < 1.0
    outer, inner = road.boundaries()
    from latent_mpc.sim.geometry import to_frenet

    _, y_out, _, _ = to_frenet(road.centerline, outer.points[:, 0], outer.points[:, 1], np.zeros(len(outer.points)))
    s_out = to_frenet(road.centerline, outer.points[:, 0], outer.points[:, 1], np.zeros(len(outer.points)))[0]
    assert np.allclose(y_out[s_out < 290], -5.25) and np.allclose(y_out[s_out > 310], -1.75)
    _, y_in, _, _ = to_frenet(road.centerline, inner.points[:, 0], inner.points[:, 1], np.zeros(len(inner.points)))
    assert np.allclose(y_in, 5.25, atol=1e-6)


def test_a_merge_feeds_an_acceleration_lane_from_its_on_ramp_and_bad_routes_are_refused(tmp_path):
    import numpy as np
    import sumolib

    from latent_mpc.sim.network import build_route, load_route

    net = build_route("merge", MERGE, 3.5, 3.0, ramp=(1, 150.0, 20.0), out_dir=tmp_path)
    preflight(net)
    road = load_route(net, ["e0", "e1", "e2"])
    assert [n for _, n in road.lane_sets] == [3, 4, 3]
    right, _ = road.bounds_at(np.array([100.0, 320.0, 600.0]))
    assert np.allclose(right, [-5.25, -8.75, -5.25])  # the acceleration lane on the right, then gone
    ramp = sumolib.net.readNet(str(net)).getEdge("ramp")
    to = [(c.getTo().getID(), c.getToLane().getIndex()) for cs in ramp.getOutgoing().values() for c in cs]
    assert to == [("e1", 0)]  # the ramp feeds the acceleration lane
    with pytest.raises(NetError, match="'e2' does not follow 'e0'"):
        load_route(net, ["e0", "e2"])
    with pytest.raises(NetError, match="'e9' is not in"):
        load_route(net, ["e0", "e9"])
    with pytest.raises(NetError, match="one lane more"):
        build_route("bad", LANEDROP, 3.5, 3.0, ramp=(1, 100.0, 10.0), out_dir=tmp_path)
