"""Rendering of a short real rollout: images have the right size, the ego is where its pose says."""

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib import animation
from PIL import Image

from latent_mpc.cli import main
from latent_mpc.harness.render import EGO_RGB, EpisodeLog, RenderError, draw_frame, keyframe_sheet, render_animation


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("render") / "run"
    assert main(["rollout", "--episodes", "1", "--seed", "2", "--episode.max-steps", "40", "--out", str(out)]) == 0
    return out


def test_frame_shows_the_ego_at_its_pose(run, tmp_path):
    log = EpisodeLog(run, 0)
    row = log.row_at(3.0)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=100)
    fig.subplots_adjust(0, 0, 1, 1)
    draw_frame(ax, log, row, window_m=40.0)
    png = tmp_path / "f.png"
    fig.savefig(png, dpi=100)
    px, py = ax.transData.transform((row.X, row.Y))
    plt.close(fig)
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert img.shape == (400, 640, 3)
    ego = img[int(round(400 - py)), int(round(px))]
    assert np.abs(ego - np.array(EGO_RGB)).max() < 40  # the red ego rectangle covers its centre
    red = (np.abs(img - np.array(EGO_RGB)).max(axis=2) < 40).sum()
    assert 100 < red < 20000  # a car-sized red patch, not the whole picture


def test_png_gif_frames_and_keyframes(run, tmp_path):
    assert main(["render", str(run), "--episode", "0", "--at", "2.0", "--out", str(tmp_path / "one.png")]) == 0
    assert Image.open(tmp_path / "one.png").format == "PNG"
    log = EpisodeLog(run, 0)
    gif = render_animation(log, tmp_path / "ep.gif", every=10)
    im = Image.open(gif)
    assert im.format == "GIF" and im.n_frames == len(range(0, len(log.steps), 10))
    frames = render_animation(log, tmp_path / "frames", every=20)
    assert len(list(frames.glob("frame_*.png"))) == len(range(0, len(log.steps), 20))
    sheet = keyframe_sheet(log, [0.5, 1.5, 2.5], tmp_path / "k.png")
    w, h = Image.open(sheet).size
    assert w > 2.5 * h  # three panels side by side


def test_clear_errors(run, tmp_path):
    log = EpisodeLog(run, 0)
    if not animation.writers.is_available("ffmpeg"):
        with pytest.raises(RenderError, match="ffmpeg"):
            render_animation(log, tmp_path / "x.mp4")
    with pytest.raises(RenderError, match="episode 7 is not in"):
        EpisodeLog(run, 7)
    with pytest.raises(RenderError, match="no steps.parquet"):
        EpisodeLog(tmp_path, 0)
