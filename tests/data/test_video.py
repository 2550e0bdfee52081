"""Videos: MP4 (H.264) and GIF written by gazedrive.data.video, read back with ffmpeg and
Pillow; the episode viewer's video of a real recorded episode; the best-driver pick."""

from __future__ import annotations

import base64
import re
import subprocess
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest
from PIL import Image

from gazedrive.cli import main
from gazedrive.data.video import ffmpeg_exe, pad_even, playback_fps, write_video
from gazedrive.errors import GazedriveError
from gazedrive.report.document import Document
from gazedrive.reproduce.best_drive import best_driver

CHROMIUM = Path("/usr/bin/chromium")


def read_mp4(path: Path) -> tuple[dict, np.ndarray]:
    """(ffmpeg's metadata, frames as a (T, H, W, 3) uint8 array) of a video file."""
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    width, height = meta["size"]
    frames = [np.frombuffer(b, np.uint8).reshape(height, width, 3) for b in reader]
    return meta, np.stack(frames)


def sample_frames(count: int, height: int, width: int) -> list[np.ndarray]:
    """Flat CarRacing-like colours: grass, a grey road band that moves, a red square."""
    frames = []
    for i in range(count):
        f = np.empty((height, width, 3), np.uint8)
        f[:] = (102, 204, 102)
        f[:, 8 + i % 10 : 24 + i % 10] = (105, 105, 105)
        f[4:12, width - 12 : width - 4] = (220, 30, 30)
        frames.append(f)
    return frames


def test_mp4_is_h264_with_the_asked_frames_size_and_fps(tmp_path):
    frames = sample_frames(37, 48, 64)
    out = tmp_path / "drive.mp4"
    video = write_video(out, iter(frames), playback_fps(2))  # a generator is fine
    assert (video.format, video.frames, video.width, video.height) == ("mp4", 37, 64, 48)
    assert video.fps == 25.0 and video.path == out
    assert out.read_bytes()[4:8] == b"ftyp"  # an MP4 (ISO base media) container
    assert [p.name for p in tmp_path.iterdir()] == ["drive.mp4"]  # no temporary left behind
    meta, back = read_mp4(out)
    assert meta["codec"] == "h264" and meta["fps"] == 25.0
    assert meta["size"] == (64, 48) and len(back) == 37
    assert imageio_ffmpeg.count_frames_and_secs(str(out)) == (37, pytest.approx(37 / 25))
    # Lossy, but close: flat areas within a few levels, the whole frame within 4 on average.
    diff = np.abs(back[0].astype(int) - frames[0])
    assert diff.mean() < 4
    assert np.abs(back[0][20:40, 40:56].astype(int) - frames[0][20:40, 40:56]).max() <= 6
    assert np.abs(back[-1][20:40, 40:56].astype(int) - frames[-1][20:40, 40:56]).max() <= 6


def test_odd_sizes_are_padded_to_even_not_resized(tmp_path):
    frames = sample_frames(5, 35, 41)
    video = write_video(tmp_path / "odd.mp4", frames, 50.0)
    assert (video.width, video.height) == (42, 36)
    meta, back = read_mp4(video.path)
    assert meta["size"] == (42, 36) and len(back) == 5
    # Not rescaled: the pixels stay where they were (rows and columns away from the padding,
    # whose black bleeds into the last row and column's shared chroma samples).
    assert np.abs(back[0][:34, :40].astype(int) - frames[0][:34, :40]).mean() < 4
    assert pad_even(frames[0]).shape == (36, 42, 3)
    assert pad_even(frames[0])[35].max() == 0 and pad_even(frames[0])[:, 41].max() == 0


def test_gif_by_suffix_and_the_fallback_without_ffmpeg(tmp_path, monkeypatch, capsys):
    frames = sample_frames(6, 40, 50)
    video = write_video(tmp_path / "a.gif", frames, 25.0)
    assert (video.format, video.frames) == ("gif", 6)
    with Image.open(video.path) as gif:
        assert gif.n_frames == 6 and gif.info["duration"] == 40
        first = np.asarray(gif.convert("RGB"))
    np.testing.assert_array_equal(first, frames[0])  # few colours: the palette is exact
    # No usable ffmpeg (IMAGEIO_FFMPEG_EXE names nothing): an MP4 request writes a GIF
    # beside the asked-for name and says so.
    monkeypatch.setenv("IMAGEIO_FFMPEG_EXE", str(tmp_path / "no-ffmpeg"))
    exe, why = ffmpeg_exe()
    assert exe is None and "no-ffmpeg" in why
    video = write_video(tmp_path / "b.mp4", frames, 25.0)
    assert video.path == tmp_path / "b.gif" and video.format == "gif"
    assert not (tmp_path / "b.mp4").exists()
    message = capsys.readouterr().err
    assert "cannot write MP4" in message and "b.gif" in message and "imageio-ffmpeg" in message


@pytest.mark.skipif(
    not CHROMIUM.exists(),
    reason="needs /usr/bin/chromium: apt-get install -y --no-install-recommends chromium",
)
def test_a_browser_plays_the_report_video(tmp_path):
    """The report's <video> (the MP4 inline as base64) loads in headless Chromium: H.264 in
    yuv420p is what browsers decode; the duration is frames / fps."""
    video = write_video(tmp_path / "v.mp4", sample_frames(50, 64, 96), 25.0)
    doc = Document("t")
    doc.video(video.path, "a drive")
    tag = re.search(r"<video[^>]*src='(data:video/mp4;base64,[^']+)'", doc.html())
    assert tag and base64.b64decode(tag.group(1).split(",", 1)[1]) == video.path.read_bytes()
    assert "[▶ v.mp4](v.mp4)" in doc.markdown(tmp_path)
    page = tmp_path / "play.html"
    page.write_text(
        f"<video id=v muted src='{tag.group(1)}'></video><p id=out>pending</p><script>"
        "const v = document.getElementById('v'), out = document.getElementById('out');"
        "v.onloadedmetadata = () => out.textContent = `meta ${v.duration} ${v.videoWidth}x"
        "${v.videoHeight}`; v.onerror = () => out.textContent = `error ${v.error.code}`;"
        "</script>"
    )
    dom = subprocess.run(
        [
            str(CHROMIUM),
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--virtual-time-budget=5000",
            "--dump-dom",
            page.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    ).stdout
    assert re.search(r'<p id="out">meta 2 96x64</p>', dom), dom[-300:]


def test_bad_names_and_frames_are_refused(tmp_path):
    frames = sample_frames(2, 16, 16)
    with pytest.raises(GazedriveError, match=r"\.mp4 \(H\.264\) or \.gif"):
        write_video(tmp_path / "v.avi", frames, 25.0)
    with pytest.raises(ValueError, match="no frames"):
        write_video(tmp_path / "v.mp4", [], 25.0)
    with pytest.raises(ValueError, match="shape"):
        write_video(tmp_path / "v.mp4", [frames[0], frames[1][:8]], 25.0)
    with pytest.raises(ValueError, match="uint8"):
        write_video(tmp_path / "v.mp4", [frames[0].astype(np.float32)], 25.0)
    with pytest.raises(ValueError, match="fps"):
        write_video(tmp_path / "v.mp4", frames, 0)
    assert list(tmp_path.iterdir()) == []  # nothing half-written


def test_view_writes_an_episode_video_with_gaze_and_maps(tmp_path, capsys):
    root = tmp_path / "ds"
    steps = [
        ["collect", "--episodes", "1", "--max-steps", "30", "--camera", "hood", "--out", str(root)],
        ["gaze", "synth", str(root)],
        ["sync", str(root)],
        ["salmaps", str(root)],
    ]
    for argv in steps:
        assert main([*argv, "--no-progress"]) == 0, argv
    out = tmp_path / "ep.mp4"
    assert main(["view", str(root), "--episode", "0", "--video", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "mp4, 30 frames" in printed and "at 50 fps" in printed
    assert not (root / "view").exists()  # the page only with --out
    meta, back = read_mp4(out)
    assert meta["codec"] == "h264" and meta["fps"] == 50.0 and len(back) == 30
    width, height = meta["size"]
    assert (width, height) == (96 * 4 * 2 + 4, 96 * 4 + 18)  # two ×4 panels + the text strip
    # The right panel is the left one under the saliency map (red) and the gaze ring (cyan).
    left = back[:, : 96 * 4, : 96 * 4].astype(int)
    right = back[:, : 96 * 4, 96 * 4 + 4 : 96 * 8 + 4].astype(int)
    redder = (right[..., 0] - right[..., 1]) - (left[..., 0] - left[..., 1])
    assert (redder > 60).mean() > 0.005
    cyan = (right[..., 2] > 200) & (right[..., 1] > 180) & (right[..., 0] < 80)
    assert cyan.sum() > 100
    # --max-frames: every 3rd frame of 30, at 50 / 3 fps (still real time), as a GIF.
    gif = tmp_path / "ep.gif"
    assert main(["view", str(root), "--video", str(gif), "--max-frames", "10"]) == 0
    with Image.open(gif) as image:
        assert image.n_frames == 10 and image.info["duration"] == 60


def _loop(rewards_per_seed: dict[str, list[float]]) -> dict:
    """A results.json's closed-loop section: each driver's reward per training seed."""
    drivers = {"Oracle": {"per_seed": [{"seed": None, "reward": 900.0}]}}
    for name, rewards in rewards_per_seed.items():
        drivers[name] = {
            "per_seed": [{"seed": s, "reward": r} for s, r in enumerate(rewards)],
            "ci": {"reward": {"mean": float(np.mean(rewards))}},
        }
    return {"closed_loop": {"drivers": drivers}}


def test_best_driver_of_the_driving_section_else_the_papers(tmp_path):
    results = _loop(
        {
            "Model1": [990.0],  # the paper's drivers never win while a driving section exists
            "Model1 speed+DAgger": [800.0, 700.0],
            "Model2 speed+DAgger": [600.0, 950.0],  # mean 775: the best; seed 1 its best
        }
    )
    pick = best_driver(results, tmp_path / "runs")
    assert (pick.name, pick.section, pick.seed) == ("Model2 speed+DAgger", "driving", 1)
    assert pick.run == tmp_path / "runs" / "seed_1" / "model2_dagger"
    assert (pick.mean_reward, pick.seed_reward) == (775.0, 950.0)
    pick = best_driver(_loop({"Model1": [300.0, 500.0], "Model3": [450.0]}), tmp_path)
    assert (pick.name, pick.section, pick.seed, pick.run.name) == ("Model3", "paper", 0, "model3")
    assert best_driver(_loop({}), tmp_path) is None  # only the oracle
