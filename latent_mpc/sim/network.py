"""SUMO network files: building the ring with netconvert, validating nets, reading the road back.

Files are checked in a subprocess first (``sumo -n NET -r ROU --end 0``) because libsumo segfaults
on a truncated net and takes the Python process with it.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Sequence

import numpy as np

from latent_mpc.config import RoadConfig, Scenario, load_scenario
from latent_mpc.sim.geometry import LaneMap, Polyline, project, to_global

NETS_DIR = Path(__file__).resolve().parents[2] / "sumo_nets"
EDGE_COUNT = 4  # the ring is split into 4 edges (SUMO needs distinct from/to nodes)


class NetError(RuntimeError):
    """A network or route file SUMO cannot use; the message names the file."""


def sumo_binary(name: str) -> str:
    """Path of a SUMO tool from the eclipse-sumo wheel (no SUMO_HOME or system SUMO needed)."""
    here = Path(sys.executable).parent / name
    if here.exists():
        return str(here)
    try:
        import sumo  # the eclipse-sumo wheel

        cand = Path(sumo.SUMO_HOME) / "bin" / name
        if cand.exists():
            return str(cand)
    except ImportError:
        pass
    found = shutil.which(name)
    if found is None:
        raise NetError(f"SUMO tool '{name}' not found: install the project with 'make setup'")
    return found


def ring_stem(road: RoadConfig) -> str:
    """File stem of the ring built from this config, e.g. 'ring_c600_l3_w3.5'."""
    return f"ring_c{road.circumference_m:g}_l{road.lanes}_w{road.lane_width_m:g}_r{road.arc_resolution_m:g}"


def write_ring_xml(road: RoadConfig, out_dir: Path) -> tuple[Path, Path]:
    """Plain node and edge XML of a counter-clockwise ring centred at the origin."""
    radius = road.circumference_m / (2.0 * math.pi)
    pieces = max(2, round(road.circumference_m / EDGE_COUNT / road.arc_resolution_m))
    arcs = [2.0 * math.pi * k / EDGE_COUNT + np.linspace(0.0, 2.0 * math.pi / EDGE_COUNT, pieces + 1)
            for k in range(EDGE_COUNT)]
    return _write_plain_xml(out_dir / ring_stem(road), [radius * np.stack([np.cos(a), np.sin(a)], 1) for a in arcs],
                            road)


def course_points(half: Sequence[tuple[float, float]], step_m: float) -> np.ndarray:
    """Vertices of a closed course [m]: its first half as pieces (length [m], curvature [1/m]; > 0 turns
    left) from the origin heading east, then the same half turned by 180 deg about the midpoint of its
    ends, which closes any first half that turns by pi (the course is point-symmetric)."""
    turn = sum(length * k for length, k in half)
    if not math.isclose(turn, math.pi, abs_tol=1e-3):
        raise NetError(f"scenario course: its first half turns by {math.degrees(turn):.3f} deg, not 180")
    pts, _ = _integrate([np.zeros(2)], 0.0, half, step_m)
    first = np.array(pts)
    centre = 0.5 * (first[0] + first[-1])
    return np.vstack([first, (2 * centre - first)[1:-1]])


def _integrate(pts: list[np.ndarray], heading: float, pieces: Sequence[tuple[float, float]],
               step_m: float) -> tuple[list[np.ndarray], float]:
    """``pts`` continued along pieces (length [m], curvature [1/m]) in chords of at most ``step_m`` from the
    last point at ``heading`` [rad]; the points and the final heading."""
    for length, k in pieces:
        n = max(1, math.ceil(length / step_m))
        for _ in range(n):
            ds = length / n
            mid = heading + 0.5 * k * ds  # exact for arcs: the chord's direction is the mean heading
            chord = ds if k == 0 else 2.0 * math.sin(0.5 * k * ds) / k
            pts.append(pts[-1] + chord * np.array([math.cos(mid), math.sin(mid)]))
            heading += k * ds
    return pts, heading


def write_course_xml(stem: str, half: Sequence[tuple[float, float]], road: RoadConfig,
                     out_dir: Path) -> tuple[Path, Path]:
    """Plain node and edge XML of a closed course (:func:`course_points`) split into ``EDGE_COUNT`` edges
    of equal length, ``road.lanes`` lanes of ``road.lane_width_m``."""
    pts = course_points(half, road.arc_resolution_m)
    closed = np.vstack([pts, pts[:1]])
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))]
    cuts = [int(np.argmin(np.abs(s - s[-1] * k / EDGE_COUNT))) for k in range(EDGE_COUNT)] + [len(pts)]
    return _write_plain_xml(out_dir / stem, [closed[a:b + 1] for a, b in zip(cuts[:-1], cuts[1:])], road)


def _write_plain_xml(stem: Path, pieces: list[np.ndarray], road: RoadConfig) -> tuple[Path, Path]:
    """Node/edge XML of a loop of edges, edge k from node k to node k+1 along ``pieces[k]`` (its vertices)."""
    nod, edg = ET.Element("nodes"), ET.Element("edges")
    for k, piece in enumerate(pieces):
        ET.SubElement(nod, "node", id=f"n{k}", x=f"{piece[0, 0]:.6f}", y=f"{piece[0, 1]:.6f}", type="priority")
        shape = " ".join(f"{x:.6f},{y:.6f}" for x, y in piece)
        ET.SubElement(edg, "edge", id=f"e{k}", attrib={"from": f"n{k}", "to": f"n{(k + 1) % len(pieces)}"},
                      numLanes=str(road.lanes), width=f"{road.lane_width_m}", speed="10.0", spreadType="center",
                      shape=shape)
    nod_path, edg_path = Path(f"{stem}.nod.xml"), Path(f"{stem}.edg.xml")
    ET.ElementTree(nod).write(nod_path, xml_declaration=True, encoding="UTF-8")
    ET.ElementTree(edg).write(edg_path, xml_declaration=True, encoding="UTF-8")
    return nod_path, edg_path


def write_route_xml(stem: Path, pieces: Sequence[tuple[float, float, int]], lane_width_m: float,
                    step_m: float, ramp: tuple[int, float, float] | None = None) -> tuple[Path, Path, Path]:
    """Plain node, edge and connection XML of an open road from the origin heading east: edge ``e<k>`` per
    piece (length [m] and curvature [1/m] of the road's left boundary, lanes), its shape that boundary and
    its lanes spread to the right (a lane count that changes adds or drops lanes on the right: a lane drop,
    an acceleration lane), consecutive edges' lanes joined from the left. ``ramp`` (piece index, length [m], lateral offset
    [m]): a one-lane straight on-ramp ``ramp`` that ends at that piece's start beside the road's right
    boundary and feeds its rightmost lane (the piece must have one lane more than the one before)."""
    pts, heading, nodes, shapes = [np.zeros(2)], 0.0, [np.zeros(2)], []
    for length, k, _ in pieces:
        first = len(pts) - 1
        pts, heading = _integrate(pts, heading, [(length, k)], step_m)
        shapes.append(np.array(pts[first:]))
        nodes.append(pts[-1])
    nod, edg, con = ET.Element("nodes"), ET.Element("edges"), ET.Element("connections")
    for i, p in enumerate(nodes):
        ET.SubElement(nod, "node", id=f"n{i}", x=f"{p[0]:.6f}", y=f"{p[1]:.6f}", type="priority")
    for i, ((_, _, lanes), shape) in enumerate(zip(pieces, shapes)):
        ET.SubElement(edg, "edge", id=f"e{i}", attrib={"from": f"n{i}", "to": f"n{i + 1}"}, numLanes=str(lanes),
                      width=f"{lane_width_m}", speed="10.0", spreadType="right",
                      shape=" ".join(f"{x:.6f},{y:.6f}" for x, y in shape))
    for i in range(len(pieces) - 1):
        a, b = pieces[i][2], pieces[i + 1][2]
        for j in range(min(a, b)):  # joined from the left; a lane beyond the next edge's ends here
            ET.SubElement(con, "connection", attrib={"from": f"e{i}", "to": f"e{i + 1}", "fromLane": str(a - 1 - j),
                                                     "toLane": str(b - 1 - j)})
    if ramp is not None:
        into, length, offset = ramp
        if not 0 < into < len(pieces) or pieces[into][2] != pieces[into - 1][2] + 1:
            raise NetError(f"scenario route: the ramp feeds piece {into}, which needs one lane more than the one "
                           "before it")
        start, end = shapes[into][0], shapes[into][1]
        t = (end - start) / np.linalg.norm(end - start)
        right = np.array([t[1], -t[0]])
        join = start + right * pieces[into - 1][2] * lane_width_m  # the main road's right boundary
        origin = join - t * length + right * offset
        ET.SubElement(nod, "node", id="r0", x=f"{origin[0]:.6f}", y=f"{origin[1]:.6f}", type="priority")
        ET.SubElement(edg, "edge", id="ramp", attrib={"from": "r0", "to": f"n{into}"}, numLanes="1",
                      width=f"{lane_width_m}", speed="10.0", spreadType="right",
                      shape=f"{origin[0]:.6f},{origin[1]:.6f} {join[0]:.6f},{join[1]:.6f}")
        ET.SubElement(con, "connection", attrib={"from": "ramp", "to": f"e{into}", "fromLane": "0", "toLane": "0"})
    paths = tuple(Path(f"{stem}.{kind}.xml") for kind in ("nod", "edg", "con"))
    for tree, path in zip((nod, edg, con), paths):
        ET.ElementTree(tree).write(path, xml_declaration=True, encoding="UTF-8")
    return paths


def build_route(stem: str, pieces: Sequence[tuple[float, float, int]], lane_width_m: float, step_m: float,
                ramp: tuple[int, float, float] | None = None, out_dir: Path = NETS_DIR) -> Path:
    """Plain XML and net of an open road (:func:`write_route_xml`); returns the .net.xml path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    nod, edg, con = write_route_xml(out_dir / stem, pieces, lane_width_m, step_m, ramp)
    return netconvert(nod, edg, out_dir / f"{stem}.net.xml", con)


def build_ring(road: RoadConfig, out_dir: Path = NETS_DIR) -> Path:
    """Run netconvert on the ring's node/edge XML; returns the .net.xml path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    nod, edg = write_ring_xml(road, out_dir)
    return netconvert(nod, edg, out_dir / f"{ring_stem(road)}.net.xml")


def netconvert(nod: Path, edg: Path, net: Path, con: Path | None = None) -> Path:
    """Build ``net`` from plain node/edge (and connection) XML with the wheel's netconvert, byte-identically
    (no time stamp)."""
    cmd = [sumo_binary("netconvert"), "--node-files", str(nod), "--edge-files", str(edg), "-o", str(net),
           "--offset.disable-normalization", "true", "--no-turnarounds", "true", "--junctions.corner-detail", "0",
           "--no-warnings", "true", "--output.street-names", "false"]
    cmd += ["--connection-files", str(con)] if con else []
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        raise NetError(f"netconvert failed for {net}: {res.stderr.strip()[-2000:]}")
    # netconvert's header comment holds a time stamp and absolute paths: drop it so builds are byte-identical.
    text = net.read_text()
    net.write_text(re.sub(r"<!-- generated on .*?-->\s*", "", text, count=1, flags=re.S))
    return net


def course_stem(name: str, road: RoadConfig) -> str:
    """File stem of a scenario's course built with this road config, e.g. 'winding_l3_w3.5_r3'."""
    return f"{name}_l{road.lanes}_w{road.lane_width_m:g}_r{road.arc_resolution_m:g}"


def build_course(scenario: str | Scenario, road: RoadConfig, out_dir: Path = NETS_DIR) -> Path:
    """Plain XML and net of a scenario's course (:func:`course_points`); returns the .net.xml path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    nod, edg = write_course_xml(course_stem(sc.name, road), sc.course, road, out_dir)
    return netconvert(nod, edg, out_dir / f"{course_stem(sc.name, road)}.net.xml")


def road_net(road: RoadConfig, scenario: str = "ring") -> Path:
    """The net of a road config in a scenario: ``road.net_file`` if given (a scenario's own net sets it),
    else the scenario's course or route, else the ring, each from ``sumo_nets/`` when shipped there and
    otherwise built on demand into ``sumo_nets/cache/`` (outside version control)."""
    if road.net_file:
        path = Path(road.net_file)
        if not path.exists():
            raise NetError(f"road.net_file: {path} does not exist")
        return path
    sc = load_scenario(scenario)
    if sc.route:
        stem, w, step = course_stem(sc.name, road), road.lane_width_m, road.arc_resolution_m
        build = lambda d: build_route(stem, sc.route, w, step, sc.ramp, d)  # noqa: E731
    elif sc.course:
        stem, build = course_stem(sc.name, road), lambda d: build_course(sc, road, d)
    else:
        stem, build = ring_stem(road), lambda d: build_ring(road, d)
    net = NETS_DIR / f"{stem}.net.xml"
    if net.exists():
        return net
    cached = NETS_DIR / "cache" / net.name
    return cached if cached.exists() else build(cached.parent)


def read_road(net: Path, scenario: str = "ring") -> "Road":
    """The road an environment drives: a scenario's open route (its edges ``e0``, ``e1``, ... in order, or a
    user's net's ``edges``), or the single loop of ``net``."""
    sc = load_scenario(scenario)
    if sc.edges:
        return load_route(net, sc.edges)
    if not sc.route:
        return load_road(net)
    return load_route(net, [f"e{i}" for i in range(len(sc.route))], "ramp" if sc.ramp else "")


def check_road(road: "Road", cfg: RoadConfig) -> None:
    """Refuse a net whose lanes, lane width or length disagree with the configuration that sizes the
    MPCs' bounds, the decision ranges and the traffic (NetError naming the field), before SUMO starts."""
    for name, net_value, cfg_value, tol in (("road.lanes", road.lanes, cfg.lanes, 0.0),  # netconvert writes
                                            ("road.lane_width_m", road.lane_width_m, cfg.lane_width_m, 0.01),  # cm
                                            ("road.circumference_m", road.centerline.length_m, cfg.circumference_m,
                                             0.01 * cfg.circumference_m)):
        if abs(net_value - cfg_value) > tol:
            raise NetError(f"{name}: {road.net_file} has {net_value:g}, the configuration says {cfg_value:g} "
                           "(set it to the net's)")


def preflight(net: Path, routes: Path | None = None, timeout_s: float = 60.0) -> None:
    """Load the files in a throw-away ``sumo`` process; raise :class:`NetError` if SUMO can't."""
    cmd = [sumo_binary("sumo"), "-n", str(net), "--end", "0", "--no-step-log", "true", "--no-warnings", "true"]
    if routes is not None:
        cmd += ["-r", str(routes)]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
    except subprocess.TimeoutExpired as exc:
        raise NetError(f"SUMO preflight of {net} timed out after {timeout_s} s") from exc
    if res.returncode != 0:
        why = res.stderr.strip()[-1500:] or f"the process died with signal {-res.returncode}"
        raise NetError(f"SUMO cannot load {net}{' with ' + str(routes) if routes else ''}: {why}")


@dataclass(frozen=True)
class Road:
    """A road as read from a net: the ring, or an open route (:func:`load_route`) whose lane count may change
    along it; edge order, centerline (the frame's reference line), boundaries and lane geometry."""

    net_file: Path
    edges: tuple[str, ...]  # route order, following the driving direction
    edge_starts_m: tuple[float, ...]  # centerline arclength where each edge begins [m]
    edge_lengths_m: tuple[float, ...]  # per edge, along the centerline, without junctions [m]
    lanes: int  # the reference lane count: the ring's, or an open route's first edge's
    lane_width_m: float
    centerline: Polyline  # the reference path P_ref (the ring's centre; a route's first edge's centre, extended)
    lane_sets: tuple[tuple[float, int], ...] = ()  # (x where it begins [m], lanes) along an open route
    lane_lengths_m: tuple[tuple[float, ...], ...] = ()  # [edge][lane] SUMO lane lengths
    ramp_route: tuple[str, ...] = ()  # an on-ramp and the route's edges from the one it feeds
    ramp_length_m: float = 0.0

    @property
    def closed(self) -> bool:
        """Whether the road is a loop (the ring) rather than an open route."""
        return self.centerline.loop

    @cached_property
    def lane_map(self) -> LaneMap:
        """The road as a vehicle's map holds it (reference line, lanes along x): what perception reads."""
        return LaneMap(self.centerline, self.lanes, self.lane_width_m, self.lane_sets)

    @property
    def half_width_m(self) -> float:
        """|y| of the reference lanes' boundaries in the centerline frame [m]."""
        return self.lane_map.half_width_m

    def lanes_at(self, x_m: np.ndarray | float) -> np.ndarray:
        """The number of lanes at x (the ring's everywhere) [-]."""
        return self.lane_map.lanes_at(x_m)

    def bounds_at(self, x_m: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """(right, left) boundary y at x: the lanes are stacked from the left boundary, which is the
        reference lanes' (a lane added or dropped is on the right) [m]."""
        return self.lane_map.bounds_at(x_m)

    def lane_center_y(self, lane: int, x_m: float | None = None) -> float:
        """y of lane `lane`'s centre (lane 0 is the rightmost, i.e. outermost on a CCW ring), at x on an open
        route whose lane count changes [m]."""
        if x_m is None or not self.lane_sets:
            return -self.half_width_m + (lane + 0.5) * self.lane_width_m
        return float(self.bounds_at(x_m)[0]) + (lane + 0.5) * self.lane_width_m

    def boundaries(self) -> tuple[Polyline, Polyline]:
        """(right/outer, left/inner) road boundary polylines; an open route's right one steps where a lane
        begins or ends."""
        if self.closed:
            return self.centerline.offset(-self.half_width_m), self.centerline.offset(self.half_width_m)
        line = self.centerline
        x = np.unique(np.r_[line.s0, line.length_m, [a for a, _ in self.lane_sets[1:]]])
        x = np.sort(np.r_[x, [a - 1e-3 for a, _ in self.lane_sets[1:]]])  # the step, 1 mm long
        X, Y, _ = to_global(line, x, self.bounds_at(x)[0], np.zeros(len(x)))
        return Polyline.open(np.column_stack([X, Y])), line.offset(self.half_width_m)

    def sumo_lane(self, x_m: float, lane: int, at_m: float) -> int:
        """The index at ``at_m`` of the lane that is ``lane`` at ``x_m`` (lanes are stacked from the left,
        so an index shifts where lanes begin or end on the right); negative where that lane is gone."""
        return lane - int(self.lanes_at(x_m)) + int(self.lanes_at(at_m))

    def lane_position(self, s_m: float, lane: int) -> tuple[int, float]:
        """(edge index, SUMO lane position [m]) of centerline arclength s on a lane (an index at s).

        Lanes are parallel to the centerline, so distances scale by lane length / edge length.
        """
        s = s_m % self.centerline.length_m if self.closed else s_m
        k = int(np.searchsorted(self.edge_starts_m, s, side="right") - 1)
        lane_len = self.lane_lengths_m[k][lane]
        return k, min((s - self.edge_starts_m[k]) * lane_len / self.edge_lengths_m[k], lane_len - 0.01)


def load_road(net: Path) -> Road:
    """Read a single-ring net: every edge has one successor and following them visits all edges."""
    import sumolib  # local import: only needed once per environment

    try:
        n = sumolib.net.readNet(str(net))
    except Exception as exc:  # sumolib raises bare xml/sax errors on malformed files
        raise NetError(f"cannot parse {net}: {exc}") from exc
    edges = [e for e in n.getEdges() if e.getFunction() != "internal"]
    if not edges:
        raise NetError(f"{net} has no edges")
    order = [min(edges, key=lambda e: e.getID())]
    while True:
        nxt = [e for e in order[-1].getOutgoing() if e.getFunction() != "internal"]
        if len(nxt) != 1:
            raise NetError(f"{net} is not a single ring: edge {order[-1].getID()} has {len(nxt)} successors")
        if nxt[0] is order[0]:
            break
        if nxt[0] in order or len(order) > len(edges):
            raise NetError(f"{net} is not a single ring (loop does not return to {order[0].getID()})")
        order.append(nxt[0])
    if len(order) != len(edges):
        raise NetError(f"{net} is not a single ring: {len(edges) - len(order)} edges are off the loop")
    lane_counts = {e.getLaneNumber() for e in order}
    if len(lane_counts) != 1:
        raise NetError(f"{net}: every ring edge needs the same number of lanes, found {sorted(lane_counts)}")
    lanes = lane_counts.pop()
    width = float(order[0].getLanes()[0].getWidth())
    pts, lens = [], []
    for e in order:
        outer = np.array(e.getLanes()[0].getShape())
        inner = np.array(e.getLanes()[-1].getShape())
        centre = 0.5 * (outer + inner)
        pts.append(centre)
        lens.append(float(np.linalg.norm(np.diff(centre, axis=0), axis=1).sum()))
    all_pts = np.concatenate(pts)
    line = Polyline.closed(all_pts)
    # Junction gaps between edges are straight pieces of the centerline.
    gaps = [float(np.linalg.norm(pts[(i + 1) % len(pts)][0] - pts[i][-1])) for i in range(len(pts))]
    starts = tuple(float(v) for v in np.r_[0.0, np.cumsum(np.add(lens, gaps))[:-1]])
    lane_lengths = tuple(tuple(float(ln.getLength()) for ln in e.getLanes()) for e in order)
    return Road(Path(net), tuple(e.getID() for e in order), starts, tuple(lens), lanes, width, line,
                lane_lengths_m=lane_lengths)


def load_route(net: Path, route: Sequence[str], ramp: str = "") -> Road:
    """Read an open route of ``net``'s edges (each the successor of the one before) as a :class:`Road`: its
    left boundary from each edge's leftmost lane, the reference line its first edge's lanes' centre, the lane
    sets along it, and the on-ramp ``ramp`` feeding one of its edges; NetError naming the edge when the route
    is not connected, names an edge the net lacks, mixes lane widths or the ramp feeds none of its edges."""
    import sumolib

    try:
        n = sumolib.net.readNet(str(net))
    except Exception as exc:
        raise NetError(f"cannot parse {net}: {exc}") from exc
    if not route:
        raise NetError(f"{net}: the route names no edge")
    edges = []
    for eid in route:
        if not n.hasEdge(eid):
            raise NetError(f"scenario route: edge {eid!r} is not in {net}")
        e = n.getEdge(eid)
        if edges and e not in edges[-1].getOutgoing():
            raise NetError(f"scenario route: edge {eid!r} does not follow {edges[-1].getID()!r} in {net}")
        edges.append(e)
    widths = {round(float(ln.getWidth()), 2) for e in edges for ln in e.getLanes()}
    if len(widths) != 1:
        raise NetError(f"{net}: the route's lanes have different widths {sorted(widths)}")
    width = widths.pop()
    left = [Polyline.open(np.array(e.getLanes()[-1].getShape())).offset(width / 2).points for e in edges]
    boundary = Polyline.open(np.concatenate(left))  # junction gaps are straight pieces
    ref = edges[0].getLaneNumber()
    line = boundary.offset(-ref * width / 2)
    starts = [float(project(line, piece[:1])[0][0]) for piece in left]
    starts[0] = 0.0
    ends = [float(project(line, piece[-1:])[0][0]) for piece in left]
    sets: list[tuple[float, int]] = []
    for k, e in enumerate(edges):  # a lane that ends is gone from its edge's end (no lane of it in the junction);
        n_k = e.getLaneNumber()  # one that begins is there from its edge's start
        if not sets or sets[-1][1] != n_k:
            sets.append((starts[k] if not sets or n_k > sets[-1][1] else ends[k - 1], n_k))
    ramp_route, ramp_length = (), 0.0
    if ramp:
        if not n.hasEdge(ramp):
            raise NetError(f"scenario route: the ramp {ramp!r} is not in {net}")
        fed = [k for k, e in enumerate(edges) if e in n.getEdge(ramp).getOutgoing()]
        if not fed:
            raise NetError(f"scenario route: the ramp {ramp!r} feeds none of the route's edges in {net}")
        ramp_route, ramp_length = (ramp, *route[fed[0]:]), float(n.getEdge(ramp).getLength())
    return Road(Path(net), tuple(route), tuple(starts), tuple(b - a for a, b in zip(starts, ends)), ref, width, line,
                tuple(sets), tuple(tuple(float(ln.getLength()) for ln in e.getLanes()) for e in edges),
                ramp_route, ramp_length)
