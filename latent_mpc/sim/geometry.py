"""Road geometry as pure functions over arrays: the centerline frame T of Section III and boxes.

The reference centerline is a polyline, closed (a ring: ``x`` is unwrapped across laps against a hint, the
previous x) or open (a route: ``x`` runs from 0 at its first vertex; beyond either end the frame extends
along the end segments). ``y`` is the signed lateral offset (positive to the left of the driving direction)
and ``psi`` the heading relative to the local tangent. Both directions are exact on the polyline: the
projection is the paper's argmin (eq. 4) over straight segments.
"""

from __future__ import annotations

import math

from dataclasses import dataclass
from functools import cached_property

import numpy as np


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Angle(s) wrapped to [-pi, pi) [rad]."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


@dataclass(frozen=True)
class Polyline:
    """A closed polyline (the first vertex is not repeated at the end; its last segment closes the loop) or an
    open one (:meth:`open`: a segment between each pair of consecutive vertices), with per-segment data."""

    points: np.ndarray  # (M, 2) vertices [m]
    starts: np.ndarray  # (M, 2) segment start points [m]
    vectors: np.ndarray  # (M, 2) segment vectors [m]
    lengths: np.ndarray  # (M,) segment lengths [m]
    s0: np.ndarray  # (M,) arclength at each segment start [m]
    tangent_rad: np.ndarray  # (M,) tangent angle of each segment [rad]
    normals: np.ndarray  # (M, 2) unit left normals
    length_m: float  # total length [m]
    len2: np.ndarray  # (M,) squared segment lengths [m^2]
    loop: bool = True  # False: an open route (M vertices, M - 1 segments)

    @staticmethod
    def closed(points: np.ndarray) -> "Polyline":
        """Build from vertices of a closed loop (a repeated closing vertex is dropped)."""
        pts = np.asarray(points, dtype=float)
        if np.allclose(pts[0], pts[-1]):
            pts = pts[:-1]
        keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9]
        pts = pts[keep]
        if len(pts) < 3:
            raise ValueError("a closed polyline needs at least 3 distinct vertices")
        return Polyline._segments(pts, pts.copy(), np.roll(pts, -1, axis=0) - pts, loop=True)

    @staticmethod
    def open(points: np.ndarray) -> "Polyline":
        """Build an open route from its vertices in driving order (repeated vertices dropped)."""
        pts = np.asarray(points, dtype=float)
        pts = pts[np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9]]
        if len(pts) < 2:
            raise ValueError("an open polyline needs at least 2 distinct vertices")
        return Polyline._segments(pts, pts[:-1].copy(), np.diff(pts, axis=0), loop=False)

    @staticmethod
    def _segments(pts: np.ndarray, starts: np.ndarray, vec: np.ndarray, loop: bool) -> "Polyline":
        """The polyline of vertices ``pts`` whose segments start at ``starts`` along ``vec``, with their data."""
        lengths = np.linalg.norm(vec, axis=1)
        tangent = np.arctan2(vec[:, 1], vec[:, 0])
        normals = np.stack([-vec[:, 1], vec[:, 0]], axis=1) / lengths[:, None]
        s0 = np.r_[0.0, np.cumsum(lengths)[:-1]]
        return Polyline(pts, starts, vec, lengths, s0, tangent, normals, float(lengths.sum()), lengths**2, loop)

    @property
    def period_m(self) -> float:
        """The arclength after which x repeats: the loop's length, 0 for an open route [m]."""
        return self.length_m if self.loop else 0.0

    def offset(self, d_m: float) -> "Polyline":
        """The parallel polyline at lateral offset d (left positive) with mitred corners (an open one's ends
        are offset along their own segment's normal)."""
        if self.loop:
            n_prev = np.roll(self.normals, 1, axis=0)
            miter = (self.normals + n_prev) / (1.0 + np.sum(self.normals * n_prev, axis=1))[:, None]
            return Polyline.closed(self.points + d_m * miter)
        n_in, n_out = np.vstack([self.normals[:1], self.normals]), np.vstack([self.normals, self.normals[-1:]])
        miter = (n_in + n_out) / (1.0 + np.sum(n_in * n_out, axis=1))[:, None]
        return Polyline.open(self.points + d_m * miter)

    @cached_property
    def columns(self) -> tuple[list[float], ...]:
        """Per-segment start x, y, vector x, y, squared length, s0, length, normal x, y, tangent as
        Python floats (the scalar projection reads them without numpy's per-call overhead)."""
        return (self.starts[:, 0].tolist(), self.starts[:, 1].tolist(), self.vectors[:, 0].tolist(),
                self.vectors[:, 1].tolist(), self.len2.tolist(), self.s0.tolist(), self.lengths.tolist(),
                self.normals[:, 0].tolist(), self.normals[:, 1].tolist(), self.tangent_rad.tolist())

    def segments(self) -> np.ndarray:
        """(M, 4) array of segments (x0, y0, x1, y1) [m]."""
        return np.hstack([self.starts, self.starts + self.vectors])


@dataclass(frozen=True)
class LaneMap:
    """A road as a vehicle's map holds it: its reference line (the centerline frame's), the lane width and the
    lane count along x. Lanes are stacked from the left boundary, the reference lanes' (|y| = half their width);
    a lane added or dropped is on the right."""

    line: Polyline
    lanes: int  # the reference lane count
    lane_width_m: float
    lane_sets: tuple[tuple[float, int], ...] = ()  # (x where it begins [m], lanes) along an open route

    @property
    def half_width_m(self) -> float:
        """|y| of the reference lanes' boundaries [m]."""
        return self.lanes * self.lane_width_m / 2.0

    def lanes_at(self, x_m: np.ndarray | float) -> np.ndarray:
        """The number of lanes at x (the reference count everywhere without lane sets) [-]."""
        x = np.asarray(x_m, dtype=float)
        if not self.lane_sets:
            return np.full(x.shape, self.lanes)
        starts, counts = self._lane_table
        return counts[np.clip(np.searchsorted(starts, x, side="right") - 1, 0, len(counts) - 1)]

    @cached_property
    def _lane_table(self) -> tuple[np.ndarray, np.ndarray]:
        """:attr:`lane_sets` as arrays (where each begins [m], lanes), made once: every step reads them."""
        return np.array([a for a, _ in self.lane_sets]), np.array([n for _, n in self.lane_sets])

    def bounds_at(self, x_m: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """(right, left) boundary y at x [m]."""
        left = np.full(np.shape(x_m), self.half_width_m)
        return left - self.lanes_at(x_m) * self.lane_width_m, left

    def to_dict(self) -> dict:
        """JSON-ready (floats written as Python's repr: read back bit for bit by :meth:`from_dict`)."""
        return {"points": self.line.points.tolist(), "loop": self.line.loop, "lanes": self.lanes,
                "lane_width_m": self.lane_width_m, "lane_sets": [list(a) for a in self.lane_sets]}

    @staticmethod
    def from_dict(d: dict) -> "LaneMap":
        """The map :meth:`to_dict` wrote."""
        line = (Polyline.closed if d["loop"] else Polyline.open)(np.array(d["points"], dtype=float))
        return LaneMap(line, int(d["lanes"]), float(d["lane_width_m"]),
                       tuple((float(a), int(n)) for a, n in d["lane_sets"]))


def project(line: Polyline, xy: np.ndarray, seg_hint: np.ndarray | None = None,
            window: int = 6) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest-point projection of points (K, 2) onto the polyline.

    Returns (s in [0, length) [m], signed lateral offset y [m], segment index) per point. With
    ``seg_hint`` (each point's previous segment) only +-window segments around it are searched; a
    point whose best match lies on the window's edge is searched again over the whole polyline.
    """
    q = np.atleast_2d(np.asarray(xy, dtype=float))
    m = len(line.lengths)
    if seg_hint is None or 2 * window + 1 >= m:
        cand = np.broadcast_to(np.arange(m), (len(q), m))
        px, py, vx, vy, l2 = line.starts[:, 0], line.starts[:, 1], line.vectors[:, 0], line.vectors[:, 1], line.len2
    else:
        cand = np.asarray(seg_hint).reshape(-1, 1) + np.arange(-window, window + 1)
        cand = cand % m if line.loop else np.clip(cand, 0, m - 1)
        px, py = line.starts[cand, 0], line.starts[cand, 1]
        vx, vy, l2 = line.vectors[cand, 0], line.vectors[cand, 1], line.len2[cand]
    rx, ry = q[:, :1] - px, q[:, 1:] - py
    t = (rx * vx + ry * vy) / l2
    if line.loop:
        t = np.clip(t, 0.0, 1.0)
    else:  # an open route's frame extends beyond its ends along the end segments
        t = np.clip(t, np.where(cand == 0, -np.inf, 0.0), np.where(cand == m - 1, np.inf, 1.0))
    dx, dy = rx - t * vx, ry - t * vy
    j = np.argmin(dx * dx + dy * dy, axis=1)
    k = np.arange(len(q))
    seg = cand[k, j]
    if cand.shape[1] < m:
        edge = (j == 0) | (j == cand.shape[1] - 1)
        if edge.any():
            s_e, y_e, seg_e = project(line, q[edge])
            s, y, seg_all = project(line, q[~edge], seg[~edge], window) if (~edge).any() else (None, None, None)
            out_s, out_y, out_seg = np.empty(len(q)), np.empty(len(q)), np.empty(len(q), dtype=int)
            out_s[edge], out_y[edge], out_seg[edge] = s_e, y_e, seg_e
            if s is not None:
                out_s[~edge], out_y[~edge], out_seg[~edge] = s, y, seg_all
            return out_s, out_y, out_seg
    s = line.s0[seg] + t[k, j] * line.lengths[seg]
    n = line.normals[seg]
    y = dx[k, j] * n[:, 0] + dy[k, j] * n[:, 1]
    return s, y, seg


def unwrap(s: np.ndarray | float, x_hint: np.ndarray | float, period_m: float) -> np.ndarray:
    """The lap-unwrapped arclength equal to s modulo period_m that lies closest to x_hint; s itself when the
    period is 0 (an open route: :attr:`Polyline.period_m`) [m]."""
    if period_m == 0:
        return np.asarray(s, dtype=float)
    return s + period_m * np.round((np.asarray(x_hint) - s) / period_m)


def to_frenet(line: Polyline, X: np.ndarray, Y: np.ndarray, yaw: np.ndarray,
              x_hint: np.ndarray | float = 0.0, seg_hint: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """T(X, Y, Psi) -> (x, y, psi, segment): global poses [m, m, rad] to the centerline frame.

    ``x_hint`` picks the lap (x is unwrapped to lie closest to it); ``seg_hint`` speeds up the search.
    """
    X, Y, yaw = np.atleast_1d(X), np.atleast_1d(Y), np.atleast_1d(yaw)
    s, y, seg = project(line, np.column_stack([X, Y]), seg_hint)
    return unwrap(s, x_hint, line.period_m), y, wrap_angle(yaw - line.tangent_rad[seg]), seg


def to_frenet_point(line: Polyline, X: float, Y: float, yaw: float, x_hint: float,
                    seg_hint: int, window: int = 6) -> tuple[float, float, float, int]:
    """:func:`to_frenet` of one pose with a segment hint, in plain floats: the same operations in the
    same order, so the same bits, at a fraction of the cost (the ego's projection every step).
    Falls back to :func:`to_frenet` when the best segment lies on the window's edge (or, on an open route,
    the window reaches an end)."""
    px, py, vx, vy, l2, s0, lengths, nx, ny, tangent = line.columns
    m = len(l2)
    if 2 * window + 1 >= m or not (line.loop or window <= seg_hint < m - window):
        x, y, psi, seg = to_frenet(line, X, Y, yaw, x_hint, np.array([seg_hint]))
        return float(x[0]), float(y[0]), float(psi[0]), int(seg[0])
    best, bj = math.inf, 0
    for j in range(2 * window + 1):
        k = (seg_hint - window + j) % m
        rx, ry = X - px[k], Y - py[k]
        t = min(max((rx * vx[k] + ry * vy[k]) / l2[k], 0.0), 1.0)
        dx, dy = rx - t * vx[k], ry - t * vy[k]
        d2 = dx * dx + dy * dy
        if d2 < best:
            best, bj, bt, bdx, bdy = d2, j, t, dx, dy
    if bj == 0 or bj == 2 * window:
        x, y, psi, seg = to_frenet(line, X, Y, yaw, x_hint, np.array([seg_hint]))
        return float(x[0]), float(y[0]), float(psi[0]), int(seg[0])
    k = (seg_hint - window + bj) % m
    s = s0[k] + bt * lengths[k]
    L = line.period_m
    x = s + L * round((x_hint - s) / L) if L else s
    psi = (yaw - tangent[k] + math.pi) % (2.0 * math.pi) - math.pi
    return x, bdx * nx[k] + bdy * ny[k], psi, k


def to_global(line: Polyline, x: np.ndarray, y: np.ndarray, psi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """T^-1(x, y, psi) -> (X, Y, Psi): centerline-frame poses back to global [m, m, rad]."""
    x, y, psi = np.atleast_1d(x), np.atleast_1d(y), np.atleast_1d(psi)
    s = np.mod(x, line.length_m) if line.loop else x  # an open route extends along its end segments
    seg = np.clip(np.searchsorted(line.s0, s, side="right") - 1, 0, len(line.s0) - 1)
    frac = (s - line.s0[seg]) / line.lengths[seg]
    p = line.starts[seg] + frac[:, None] * line.vectors[seg] + y[:, None] * line.normals[seg]
    return p[:, 0], p[:, 1], wrap_angle(line.tangent_rad[seg] + psi)


# --------------------------------------------------------------------------------------- boxes
# A box is (cx [m], cy [m], yaw [rad], length [m], width [m]); arrays of boxes are (K, 5).


def box_corners(boxes: np.ndarray) -> np.ndarray:
    """(K, 4, 2) corners of oriented rectangles, counter-clockwise from front-left."""
    b = np.atleast_2d(boxes)
    c, s = np.cos(b[:, 2]), np.sin(b[:, 2])
    hl, hw = b[:, 3] / 2.0, b[:, 4] / 2.0
    local = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float)  # (4, 2) in (l, w) units
    lx = local[None, :, 0] * hl[:, None]
    ly = local[None, :, 1] * hw[:, None]
    x = b[:, None, 0] + lx * c[:, None] - ly * s[:, None]
    y = b[:, None, 1] + lx * s[:, None] + ly * c[:, None]
    return np.stack([x, y], axis=2)


def boxes_overlap(box: np.ndarray, others: np.ndarray, others_corners: np.ndarray | None = None) -> np.ndarray:
    """Separating-axis test of one box against each of K boxes: (K,) bool, True where they overlap.

    Boxes farther apart than the sum of their circumradii cannot overlap and skip the test.
    ``others_corners`` may pass ``box_corners(others)`` when the caller has it already.
    """
    others = np.atleast_2d(others)
    out = np.zeros(len(others), dtype=bool)
    if len(others) == 0:
        return out
    reach = 0.5 * (np.hypot(box[3], box[4]) + np.hypot(others[:, 3], others[:, 4]))
    near = np.hypot(others[:, 0] - box[0], others[:, 1] - box[1]) <= reach
    if not near.any():
        return out
    others = others[near]
    a = box_corners(box)[0]  # (4, 2)
    b = box_corners(others) if others_corners is None else others_corners[near]  # (K, 4, 2)
    ya, yb = box[2], others[:, 2]
    axes = np.concatenate([  # (K, 4, 2): both boxes' edge normals
        np.broadcast_to(np.array([[np.cos(ya), np.sin(ya)], [-np.sin(ya), np.cos(ya)]]), (len(others), 2, 2)),
        np.stack([np.stack([np.cos(yb), np.sin(yb)], 1), np.stack([-np.sin(yb), np.cos(yb)], 1)], 1),
    ], axis=1)
    pa = np.einsum("ci,kai->kac", a, axes)  # (K, 4 axes, 4 corners)
    pb = np.einsum("kci,kai->kac", b, axes)
    separated = (pa.max(2) < pb.min(2)) | (pb.max(2) < pa.min(2))
    out[near] = ~separated.any(axis=1)
    return out


def headway_intrusion(ego_box: np.ndarray, speed_mps: float, others: np.ndarray, headway_s: float,
                      margin_m: float, levels: int = 4, others_corners: np.ndarray | None = None) -> float:
    """How deep other boxes reach into the ego's headway envelope, in [0, 1].

    Envelope k (k = 1..levels) is the ego box grown by ``margin_m`` on every side and stretched forward
    by ``speed_mps * headway_s * k / levels``; the envelopes nest, so the result is the fraction of
    them that some other box overlaps: 0 with at least ``headway_s`` of headway (plus the margin) to
    everything ahead, 1 when a box is within the margin of the ego's body. ``others_corners`` as in
    :func:`boxes_overlap`.
    """
    others = np.atleast_2d(others)
    if len(others) == 0:
        return 0.0
    corners = box_corners(others) if others_corners is None else others_corners
    cx, cy, yaw, length, width = ego_box
    c, s = np.cos(yaw), np.sin(yaw)
    for k in range(1, levels + 1):
        ahead = speed_mps * headway_s * k / levels  # [m]
        env_box = np.array([cx + c * ahead / 2, cy + s * ahead / 2, yaw, length + ahead + 2 * margin_m,
                            width + 2 * margin_m])
        if boxes_overlap(env_box, others, corners).any():
            return (levels - k + 1) / levels
    return 0.0


def footprint_lateral_extent(psi: np.ndarray | float, length_m: float, width_m: float) -> np.ndarray | float:
    """Half of the lateral span of a box at relative heading psi (straight-road approximation) [m]."""
    return 0.5 * length_m * np.abs(np.sin(psi)) + 0.5 * width_m * np.abs(np.cos(psi))
