"""Centerline frame T (round trips, laps) and box overlap (no SUMO)."""

import math

import numpy as np
import pytest

from latent_mpc.sim.geometry import (Polyline, box_corners, boxes_overlap, footprint_lateral_extent, headway_intrusion,
                                     project, to_frenet, to_frenet_point, to_global, unwrap, wrap_angle)


def ring(radius=80.0, n=120):
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return Polyline.closed(np.column_stack([radius * np.cos(a), radius * np.sin(a)]))


SQUARE = Polyline.closed(np.array([[0, 0], [100, 0], [100, 100], [0, 100]], dtype=float))


def test_polyline_length_and_closing_vertex():
    assert SQUARE.length_m == pytest.approx(400.0)
    again = Polyline.closed(np.array([[0, 0], [100, 0], [100, 100], [0, 100], [0, 0]], dtype=float))
    assert len(again.points) == 4


def test_square_known_points():
    x, y, psi, _ = to_frenet(SQUARE, np.array([30.0, 100.0 + 2.0]), np.array([1.5, 40.0]), np.array([0.1, 0.0]))
    assert x == pytest.approx([30.0, 140.0])
    assert y == pytest.approx([1.5, -2.0])  # left of +x is +y; right of the upward edge is -y
    assert psi == pytest.approx([0.1, -np.pi / 2])


@pytest.mark.parametrize("line", [SQUARE, ring()], ids=["square", "ring"])
def test_round_trip_is_exact_on_segment_interiors(line):
    rng = np.random.default_rng(0)
    seg = rng.integers(len(line.lengths), size=200)
    frac = rng.uniform(0.3, 0.7, size=200)
    x = line.s0[seg] + frac * line.lengths[seg] + line.length_m * rng.integers(-2, 3, size=200)
    y = rng.uniform(-1.0, 1.0, size=200)
    psi = rng.uniform(-1.0, 1.0, size=200)
    X, Y, yaw = to_global(line, x, y, psi)
    x2, y2, psi2, _ = to_frenet(line, X, Y, yaw, x_hint=x + rng.uniform(-50, 50, size=200))
    assert np.max(np.abs(x2 - x)) < 1e-9
    assert np.max(np.abs(y2 - y)) < 1e-9
    assert np.max(np.abs(wrap_angle(psi2 - psi))) < 1e-9


def test_unwrap_across_laps():
    assert unwrap(5.0, 398.0, 400.0) == pytest.approx(405.0)
    assert unwrap(395.0, 2.0, 400.0) == pytest.approx(-5.0)
    assert unwrap(10.0, 1210.0, 400.0) == pytest.approx(1210.0)


def test_windowed_search_equals_full_search():
    line = ring()
    rng = np.random.default_rng(1)
    pts = rng.uniform(-85, 85, size=(300, 2))
    s_full, y_full, seg_full = project(line, pts)
    hint = (seg_full + rng.integers(-20, 21, size=300)) % len(line.lengths)
    s_w, y_w, seg_w = project(line, pts, seg_hint=hint)
    assert np.allclose(s_w, s_full) and np.allclose(y_w, y_full)


def test_offset_of_a_ring_is_a_ring():
    line = ring(80.0, 360)
    inner = line.offset(5.0)
    r = np.hypot(inner.points[:, 0], inner.points[:, 1])
    # each side moves in by exactly 5 m: the vertex radius shrinks by 5 / cos(half the corner angle)
    assert np.allclose(r, 80.0 - 5.0 / math.cos(math.pi / 360), atol=1e-9)


def test_box_corners_and_overlap():
    c = box_corners(np.array([0, 0, 0, 4, 2]))[0]
    assert np.allclose(c, [[2, 1], [-2, 1], [-2, -1], [2, -1]])
    ego = np.array([0, 0, 0, 4, 2])
    others = np.array([
        [3.9, 0, 0, 4, 2],  # overlapping by 0.1 m
        [4.1, 0, 0, 4, 2],  # 0.1 m gap
        [0, 2.1, 0, 4, 2],  # side gap
        [3.0, 2.0, np.pi / 4, 4, 2],  # rotated, corner pokes in
        [3.6, 2.6, np.pi / 4, 4, 2],  # rotated, clear: SAT on its axis separates
    ])
    assert boxes_overlap(ego, others).tolist() == [True, False, False, True, False]
    assert boxes_overlap(ego, np.zeros((0, 5))).shape == (0,)


def test_headway_intrusion_grades_the_gap_ahead():
    ego = np.array([0, 0, 0, 4, 2])  # front bumper at x = 2 m; at 8 m/s a 1 s headway reaches 8 m past it
    ahead = lambda x, y=0.0: headway_intrusion(ego, 8.0, np.array([[x, y, 0, 4, 2]]), 1.0, 0.3)  # rear at x - 2
    assert ahead(4.2) == 1.0  # 0.2 m gap: inside the first (2 m) envelope and its margin
    assert ahead(7.0) == 0.75  # 3 m gap: the 4 m envelope and beyond
    assert ahead(12.0) == 0.25  # 8 m gap: only the full 8 m (+ 0.3) envelope
    assert ahead(12.5) == 0.0  # 8.5 m gap: clear
    assert ahead(-4.5) == 0.0  # behind the ego (0.5 m gap > margin): the envelope only grows forward
    assert ahead(7.0, 2.4) == 0.0 and ahead(7.0, 2.2) == 0.75  # a car in the next lane: 0.4 / 0.2 m lateral gap
    assert headway_intrusion(ego, 0.0, np.array([[4.5, 0, 0, 4, 2]]), 1.0, 0.3) == 0.0  # standing: margin only
    assert headway_intrusion(ego, 8.0, np.zeros((0, 5)), 1.0, 0.3) == 0.0
    # the deepest box counts, whichever order the boxes come in
    two = np.array([[12.0, 0, 0, 4, 2], [7.0, 0, 0, 4, 2]])
    assert headway_intrusion(ego, 8.0, two, 1.0, 0.3) == headway_intrusion(ego, 8.0, two[::-1], 1.0, 0.3) == 0.75


def test_footprint_extent():
    assert footprint_lateral_extent(0.0, 4.0, 2.0) == pytest.approx(1.0)
    assert footprint_lateral_extent(np.pi / 2, 4.0, 2.0) == pytest.approx(2.0)


def test_the_scalar_projection_gives_the_same_bits_as_the_array_one():
    from latent_mpc.config import RoadConfig
    from latent_mpc.sim.network import load_road, road_net

    line = load_road(road_net(RoadConfig())).centerline
    rng = np.random.default_rng(1)
    edge_cases = 0
    for _ in range(3000):
        x0, y0, psi0 = rng.uniform(-700, 1400), rng.uniform(-8, 8), rng.uniform(-1, 1)
        X, Y, yaw = (float(a[0]) for a in to_global(line, np.array([x0]), np.array([y0]), np.array([psi0])))
        seg = int(to_frenet(line, X, Y, yaw)[3][0])
        offset = int(rng.integers(-8, 9))  # beyond +-6: the best match is on the window's edge
        edge_cases += abs(offset) >= 6
        hint, x_hint = (seg + offset) % len(line.lengths), x0 + rng.uniform(-3, 3)
        want = [a[0] for a in to_frenet(line, X, Y, yaw, x_hint=x_hint, seg_hint=np.array([hint]))]
        assert list(to_frenet_point(line, X, Y, yaw, x_hint, hint)) == want
    assert edge_cases > 100


def _s_route() -> Polyline:
    """An open S-shaped route: 40 m straight, a left and a right arc of radius 60 m, 30 m straight."""
    pts = [np.array([0.0, 0.0]), np.array([40.0, 0.0])]
    heading, centre_turn = 0.0, [(1 / 60.0, 30), (-1 / 60.0, 30)]
    for k, n in centre_turn:
        for _ in range(n):
            heading += k * 2.0
            pts.append(pts[-1] + 2.0 * np.array([np.cos(heading), np.sin(heading)]))
    pts.append(pts[-1] + 30.0 * np.array([np.cos(heading), np.sin(heading)]))
    return Polyline.open(np.array(pts))


def test_an_open_route_has_its_own_frame_and_round_trips_on_straight_and_curved_pieces():
    straight = Polyline.open(np.array([[0.0, 0.0], [100.0, 0.0], [200.0, 0.0]]))
    assert not straight.loop and straight.period_m == 0 and straight.length_m == 200.0
    assert len(straight.lengths) == 2  # no closing segment
    x, y, psi, _ = to_frenet(straight, np.array([50.0, 150.0]), np.array([1.5, -2.0]), np.array([0.1, 0.0]),
                             x_hint=1e6)  # no lap to unwrap, whatever the hint
    assert np.allclose(x, [50.0, 150.0]) and np.allclose(y, [1.5, -2.0]) and np.allclose(psi, [0.1, 0.0])
    route = _s_route()
    rng = np.random.default_rng(0)
    xs, ys = rng.uniform(1.0, route.length_m - 1.0, 200), rng.uniform(-5.0, 5.0, 200)
    X, Y, yaw = to_global(route, xs, ys, np.zeros(200))
    x2, y2, psi2, seg = to_frenet(route, X, Y, yaw)
    # exact on straight pieces; on the arcs (2 m chords turning 1/30 rad) a point up to 5 m aside may project
    # onto the neighbouring chord: x moves by at most |y| * (1/30 rad), y by far less
    assert np.abs(x2 - xs).max() <= 5.0 / 30.0 and np.abs(y2 - ys).max() < 1e-3
    straight_part = xs < 39.0
    assert np.allclose(x2[straight_part], xs[straight_part]) and np.allclose(y2[straight_part], ys[straight_part])
    assert np.abs(psi2).max() <= 1 / 30.0 + 1e-9
    for i in range(0, 200, 7):  # the scalar path gives the array path's bits, with a hint and without a lap
        got = to_frenet_point(route, float(X[i]), float(Y[i]), float(yaw[i]), 0.0, int(seg[i]))
        assert got == (float(x2[i]), float(y2[i]), float(psi2[i]), int(seg[i]))


def test_an_open_route_extends_beyond_its_ends_and_offsets_open():
    route = _s_route()
    end = route.points[-1]
    ahead = end + 10.0 * route.vectors[-1] / route.lengths[-1]  # 10 m past the end, on the extension
    x, y, _, _ = to_frenet(route, ahead[:1], ahead[1:], np.zeros(1))
    assert np.isclose(x[0], route.length_m + 10.0) and abs(y[0]) < 1e-9
    back = route.points[0] - np.array([5.0, -1.0])  # 5 m before the start, 1 m to the left
    x, y, _, _ = to_frenet(route, back[:1], back[1:], np.zeros(1))
    assert np.isclose(x[0], -5.0) and np.isclose(y[0], 1.0)
    X, Y, _ = to_global(route, np.array([route.length_m + 10.0, -5.0]), np.array([0.0, 1.0]), np.zeros(2))
    assert np.allclose([X[0], Y[0]], ahead) and np.allclose([X[1], Y[1]], back)
    left = route.offset(3.5)
    assert not left.loop and len(left.points) == len(route.points)
    _, y_left, _, _ = to_frenet(route, left.points[:, 0], left.points[:, 1], np.zeros(len(left.points)))
    assert np.allclose(y_left, 3.5, atol=1e-6)
