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

import numpy as np

from latent_mpc.config import RoadConfig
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
    stem = str(out_dir / ring_stem(road))
    nod = ET.Element("nodes")
    for k in range(EDGE_COUNT):
        a = 2.0 * math.pi * k / EDGE_COUNT
        ET.SubElement(nod, "node", id=f"n{k}", x=f"{radius * math.cos(a):.6f}", y=f"{radius * math.sin(a):.6f}",
                      type="priority")
    edg = ET.Element("edges")
    pieces = max(2, round(road.circumference_m / EDGE_COUNT / road.arc_resolution_m))
    for k in range(EDGE_COUNT):
        a0 = 2.0 * math.pi * k / EDGE_COUNT
        ang = a0 + np.linspace(0.0, 2.0 * math.pi / EDGE_COUNT, pieces + 1)
        shape = " ".join(f"{radius * math.cos(t):.6f},{radius * math.sin(t):.6f}" for t in ang)
        ET.SubElement(edg, "edge", id=f"e{k}", attrib={"from": f"n{k}", "to": f"n{(k + 1) % EDGE_COUNT}"},
                      numLanes=str(road.lanes), width=f"{road.lane_width_m}", speed="10.0", spreadType="center",
                      shape=shape)
    nod_path, edg_path = Path(stem + ".nod.xml"), Path(stem + ".edg.xml")
    ET.ElementTree(nod).write(nod_path, xml_declaration=True, encoding="UTF-8")
    ET.ElementTree(edg).write(edg_path, xml_declaration=True, encoding="UTF-8")
    return nod_path, edg_path


def build_ring(road: RoadConfig, out_dir: Path = NETS_DIR) -> Path:
    """Run netconvert on the ring's node/edge XML; returns the .net.xml path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    nod, edg = write_ring_xml(road, out_dir)
    net = out_dir / f"{ring_stem(road)}.net.xml"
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


def ring_net(road: RoadConfig) -> Path:
    """The net for this road config: ``road.net_file`` if given, else the (built on demand) ring."""
    if road.net_file:
        path = Path(road.net_file)
        if not path.exists():
            raise NetError(f"road.net_file: {path} does not exist")
        return path
    net = NETS_DIR / f"{ring_stem(road)}.net.xml"
    if net.exists():  # a ring shipped in sumo_nets/
        return net
    cached = NETS_DIR / "cache" / net.name  # other rings are built on demand, outside version control
    return cached if cached.exists() else build_ring(road, cached.parent)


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
