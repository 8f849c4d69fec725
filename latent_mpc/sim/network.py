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
from pathlib import Path
from typing import Sequence

import numpy as np

from latent_mpc.config import RoadConfig, Scenario, load_scenario
from latent_mpc.sim.geometry import Polyline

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
    pts, heading = [np.zeros(2)], 0.0
    for length, k in half:
        n = max(1, math.ceil(length / step_m))
        for _ in range(n):
            ds = length / n
            mid = heading + 0.5 * k * ds  # exact for arcs: the chord's direction is the mean heading
            chord = ds if k == 0 else 2.0 * math.sin(0.5 * k * ds) / k
            pts.append(pts[-1] + chord * np.array([math.cos(mid), math.sin(mid)]))
            heading += k * ds
    first = np.array(pts)
    centre = 0.5 * (first[0] + first[-1])
    return np.vstack([first, (2 * centre - first)[1:-1]])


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


def build_ring(road: RoadConfig, out_dir: Path = NETS_DIR) -> Path:
    """Run netconvert on the ring's node/edge XML; returns the .net.xml path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    nod, edg = write_ring_xml(road, out_dir)
    return netconvert(nod, edg, out_dir / f"{ring_stem(road)}.net.xml")


def netconvert(nod: Path, edg: Path, net: Path) -> Path:
    """Build ``net`` from plain node/edge XML with the wheel's netconvert, byte-identically (no time stamp)."""
    cmd = [sumo_binary("netconvert"), "--node-files", str(nod), "--edge-files", str(edg), "-o", str(net),
           "--offset.disable-normalization", "true", "--no-turnarounds", "true", "--junctions.corner-detail", "0",
           "--no-warnings", "true", "--output.street-names", "false"]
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
    else the scenario's course, else the ring, each from ``sumo_nets/`` when shipped there and otherwise
    built on demand into ``sumo_nets/cache/`` (outside version control)."""
    if road.net_file:
        path = Path(road.net_file)
        if not path.exists():
            raise NetError(f"road.net_file: {path} does not exist")
        return path
    sc = load_scenario(scenario)
    stem, build = ((course_stem(sc.name, road), lambda d: build_course(sc, road, d)) if sc.course
                   else (ring_stem(road), lambda d: build_ring(road, d)))
    net = NETS_DIR / f"{stem}.net.xml"
    if net.exists():
        return net
    cached = NETS_DIR / "cache" / net.name
    return cached if cached.exists() else build(cached.parent)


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
    """The ring as read from a net: edge order, centerline, boundaries and lane geometry."""

    net_file: Path
    edges: tuple[str, ...]  # ring order, following the driving direction
    edge_starts_m: tuple[float, ...]  # centerline arclength where each edge begins [m]
    edge_lengths_m: tuple[float, ...]  # per edge, along the centerline, without junctions [m]
    lanes: int
    lane_width_m: float
    centerline: Polyline  # the reference path P_ref (road centre)
    lane_lengths_m: tuple[tuple[float, ...], ...]  # [edge][lane] SUMO lane lengths

    @property
    def half_width_m(self) -> float:
        """|y| of the road boundaries in the centerline frame [m]."""
        return self.lanes * self.lane_width_m / 2.0

    def lane_center_y(self, lane: int) -> float:
        """y of lane `lane`'s centre (lane 0 is the rightmost, i.e. outermost on a CCW ring) [m]."""
        return -self.half_width_m + (lane + 0.5) * self.lane_width_m

    def boundaries(self) -> tuple[Polyline, Polyline]:
        """(right/outer, left/inner) road boundary polylines."""
        return self.centerline.offset(-self.half_width_m), self.centerline.offset(self.half_width_m)

    def lane_position(self, s_m: float, lane: int) -> tuple[int, float]:
        """(ring-edge index, SUMO lane position [m]) of centerline arclength s on a lane.

        Lanes are parallel to the centerline, so distances scale by lane length / edge length.
        """
        s = s_m % self.centerline.length_m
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
    return Road(Path(net), tuple(e.getID() for e in order), starts, tuple(lens), lanes, width, line, lane_lengths)
