"""Bird's-eye rendering of logged episodes (matplotlib): frames, GIF/MP4 animations, key-frame sheets.

Reads only a run directory's logs (steps.parquet, vehicles.parquet, config.json), like the paper's
Figs. 3-6: the ego in red, participants coloured by type, lidar beams and hits, the MPC's predicted
trajectory and the learned reference x_ref as a red waypoint, ours-plus' perceived objects (the boxes its
MPC keeps clear of) dashed, a camera following the ego and an inset of the whole ring.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib import animation  # noqa: E402
from matplotlib.patches import Polygon  # noqa: E402

from latent_mpc.config import LidarConfig, RoadConfig  # noqa: E402
from latent_mpc.sim.geometry import box_corners, to_global  # noqa: E402
from latent_mpc.sim.lidar import beam_angles  # noqa: E402
from latent_mpc.sim.network import Road, read_road, road_net  # noqa: E402

COLORS = {"ego": "#d62728", "passenger": "#2ca02c", "van": "#17becf", "motorcycle": "#ff7f0e",
          "bicycle": "#9467bd"}
EGO_RGB = (214, 39, 40)


class RenderError(RuntimeError):
    """Nothing to render, or an output format that cannot be written here."""


class EpisodeLog:
    """One logged episode of a run directory, with the road it was driven on."""

    def __init__(self, run: str | Path, episode: int, method: str | None = None):
        run = Path(run)
        if not (run / "steps.parquet").exists():
            raise RenderError(f"{run} has no steps.parquet (run 'rollout' or 'compare' with step logs)")
        steps = pd.read_parquet(run / "steps.parquet")
        veh = pd.read_parquet(run / "vehicles.parquet")
        if method is not None and "method" in steps:
            steps, veh = steps[steps.method == method], veh[veh.method == method]
        elif "method" in steps and steps.method.nunique() > 1:
            first = steps.method.iloc[0]
            steps, veh = steps[steps.method == first], veh[veh.method == first]
        self.steps = steps[steps.episode == episode].reset_index(drop=True)
        self.vehicles = veh[veh.episode == episode]
        if self.steps.empty:
            raise RenderError(f"episode {episode} is not in {run}/steps.parquet "
                              f"(episodes: {sorted(steps.episode.unique().tolist())[:20]})")
        cfg = json.loads((run / "config.json").read_text())["env"]
        scenario = cfg.get("scenario", "ring")
        self.road = read_road(road_net(RoadConfig(**cfg["road"]), scenario), scenario)
        lid = cfg["lidar"]
        self.beams = beam_angles(LidarConfig(**lid))
        self.range_m = lid["range_m"]
        self.by_t = {t: g for t, g in self.vehicles.groupby("t")}

    def row_at(self, t: float) -> pd.Series:
        """The logged step nearest to time t [s]."""
        return self.steps.iloc[int(np.argmin(np.abs(self.steps.t.to_numpy() - t)))]


def _road_patches(ax, road: Road, lw: float = 1.0) -> None:
    outer, inner = road.boundaries()
    if road.closed:
        surface = np.vstack([outer.points, outer.points[:1], inner.points[:1], inner.points[::-1]])
        close = lambda p: np.vstack([p, p[:1]])  # noqa: E731
    else:
        surface, close = np.vstack([outer.points, inner.points[::-1]]), lambda p: p
    ax.add_patch(Polygon(surface, closed=True, facecolor="#d9d9d9", edgecolor="none", zorder=0))
    for line in (outer, inner):
        p = close(line.points)
        ax.plot(p[:, 0], p[:, 1], color="k", lw=lw, zorder=1)
    if road.closed:
        for k in range(1, road.lanes):
            p = close(road.centerline.offset(-road.half_width_m + k * road.lane_width_m).points)
            ax.plot(p[:, 0], p[:, 1], color="white", lw=lw, ls=(0, (4, 4)), zorder=1)
        return
    x = np.arange(0.0, road.centerline.length_m, 1.0)
    lanes = road.lanes_at(x)
    for k in range(1, int(lanes.max())):  # lane lines from the left, where both lanes exist
        y = np.where(lanes > k, road.half_width_m - k * road.lane_width_m, np.nan)
        X, Y, _ = to_global(road.centerline, x, y, np.zeros(len(x)))
        ax.plot(X, Y, color="white", lw=lw, ls=(0, (4, 4)), zorder=1)


def draw_frame(ax, log: EpisodeLog, row: pd.Series, window_m: float = 60.0, lidar: bool = True,
               inset: bool = True) -> None:
    """Draw one logged step into ``ax`` (camera centred on the ego, ``window_m`` wide)."""
    X, Y, yaw = row.X, row.Y, row.yaw
    _road_patches(ax, log.road)
    veh = log.by_t.get(row.t, log.vehicles.iloc[:0])
    for _, v in veh.iterrows():
        c = box_corners(np.array([v.X, v.Y, v.yaw, v.length, v.width]))[0]
        color = COLORS.get(v.type, "#7f7f7f")
        ax.add_patch(Polygon(c, closed=True, facecolor=color, edgecolor="k", lw=0.6, zorder=4 if v.id == "ego" else 3))
    if lidar:
        d = np.array([row[f"lidar_{i}"] for i in range(len(log.beams))])
        ang = yaw + log.beams
        hx, hy = X + d * np.cos(ang), Y + d * np.sin(ang)
        for x1, y1 in zip(hx, hy):
            ax.plot([X, x1], [Y, y1], color="#ff9896", lw=0.3, alpha=0.6, zorder=2)
        hit = d < log.range_m - 1e-6
        ax.scatter(hx[hit], hy[hit], s=4, color="#8c564b", zorder=5)
    if "seen_X" in row and row.seen_X is not None and len(row.seen_X):  # what ours-plus' constraints kept clear of
        for sx, sy, syaw, sl, sw in zip(row.seen_X, row.seen_Y, row.seen_yaw, row.seen_length, row.seen_width):
            ax.add_patch(Polygon(box_corners(np.array([sx, sy, syaw, sl, sw]))[0], closed=True, fill=False,
                                 edgecolor="#1f77b4", lw=1.0, ls="--", zorder=5))
    if "plan_X" in row and row.plan_X is not None and len(row.plan_X):
        ax.plot(row.plan_X, row.plan_Y, color="#1f77b4", lw=1.5, zorder=5, label="MPC plan")
    if "X_ref" in row and np.isfinite(row.X_ref):
        ax.scatter([row.X_ref], [row.Y_ref], s=60, color="#d62728", edgecolor="k", marker="o", zorder=6,
                   label="x_ref")
    half = window_m / 2
    ax.set_xlim(X - half, X + half)
    ax.set_ylim(Y - half * 0.6, Y + half * 0.6)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.text(0.01, 0.98, f"t={row.t:.1f} s  v={row.v:.1f} m/s  r={row.reward:+.2f}",
            transform=ax.transAxes, va="top", fontsize=7, family="monospace",
            bbox={"facecolor": "white", "alpha": 0.8, "lw": 0})
    if inset:
        ins = ax.inset_axes([0.74, 0.02, 0.25, 0.25])
        p = log.road.centerline.points
        p = np.vstack([p, p[:1]]) if log.road.closed else p
        ins.plot(p[:, 0], p[:, 1], color="#7f7f7f", lw=3)
        ins.scatter([X], [Y], color=COLORS["ego"], s=12, zorder=3)
        if len(veh):
            others = veh[veh.id != "ego"]
            ins.scatter(others.X, others.Y, color=COLORS["passenger"], s=4, zorder=2)
        ins.set_aspect("equal")
        ins.set_xticks([])
        ins.set_yticks([])


def _figure(size_in=(6.4, 4.0), dpi: int = 100):
    fig, ax = plt.subplots(figsize=size_in, dpi=dpi)
    fig.subplots_adjust(0, 0, 1, 1)
    return fig, ax


def render_png(log: EpisodeLog, t: float, out: Path, window_m: float = 60.0, dpi: int = 100) -> Path:
    """One frame at time t as a PNG."""
    fig, ax = _figure(dpi=dpi)
    draw_frame(ax, log, log.row_at(t), window_m)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def render_animation(log: EpisodeLog, out: Path, every: int = 2, fps: int = 10, window_m: float = 60.0,
                     dpi: int = 80) -> Path:
    """Animate the episode to .gif (Pillow), .mp4 (needs ffmpeg) or a folder of PNG frames."""
    rows = [log.steps.iloc[i] for i in range(0, len(log.steps), every)]
    out = Path(out)
    if out.suffix == "":
        out.mkdir(parents=True, exist_ok=True)
        for k, row in enumerate(rows):
            fig, ax = _figure(dpi=dpi)
            draw_frame(ax, log, row, window_m)
            fig.savefig(out / f"frame_{k:05d}.png", dpi=dpi)
            plt.close(fig)
        return out
    if out.suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise RenderError("MP4 needs ffmpeg on the PATH (e.g. 'apt-get install ffmpeg'); use a .gif or a "
                              "frames/ folder instead")
        writer = animation.FFMpegWriter(fps=fps)
    elif out.suffix == ".gif":
        writer = animation.PillowWriter(fps=fps)
    else:
        raise RenderError(f"unknown output type {out.suffix!r}: use .gif, .mp4 or a folder name")
    fig, ax = _figure(dpi=dpi)

    def frame(k: int):
        ax.clear()
        for extra in list(ax.child_axes):
            extra.remove()
        draw_frame(ax, log, rows[k], window_m)

    anim = animation.FuncAnimation(fig, frame, frames=len(rows))
    anim.save(out, writer=writer, dpi=dpi)
    plt.close(fig)
    return out


def keyframe_sheet(log: EpisodeLog, times: list[float], out: Path, window_m: float = 50.0, dpi: int = 100) -> Path:
    """Several instants of one episode side by side (like the paper's Fig. 4)."""
    fig, axes = plt.subplots(1, len(times), figsize=(3.2 * len(times), 2.4), dpi=dpi)
    for ax, t in zip(np.atleast_1d(axes), times):
        draw_frame(ax, log, log.row_at(t), window_m, lidar=False, inset=False)
    fig.tight_layout()
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out
