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
