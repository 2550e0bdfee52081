"""The synthetic driver-gaze model: its statistics, checked like a recording would be."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fixtures.datasets import copy_dataset
from gazedrive.data.info import DatasetInfo
from gazedrive.errors import GazedriveError
from gazedrive.gaze.stream import read_stream
from gazedrive.gaze.sync.clock import fit_clock
from gazedrive.gaze.synth.episodes import SynthGazeConfig, synth_dataset, synthesize
from gazedrive.sim.cameras import camera_for
from gazedrive.sim.top_camera import FULL_ZOOM, TopDownCamera

CONFIG = SynthGazeConfig()


def drive_along(track: np.ndarray, speed: float, seconds: float, fps: float = 50.0):
    """Poses of a car following a real recorded centre line at constant speed (a long drive)."""
    pts = track[:, 2:]
    arc = np.r_[0, np.cumsum(np.linalg.norm(np.roll(pts, -1, 0) - pts, axis=1))]
    closed = np.vstack([pts, pts[:1]])
    t = np.arange(int(seconds * fps)) / fps
    s = (speed * t) % arc[-1]
    ahead = (s + 0.5) % arc[-1]
    x, y = np.interp(s, arc, closed[:, 0]), np.interp(s, arc, closed[:, 1])
    dx, dy = np.interp(ahead, arc, closed[:, 0]) - x, np.interp(ahead, arc, closed[:, 1]) - y
    table = pd.DataFrame(
        {
            "frame_index": np.arange(len(t)),
            "timestamp": t,
            "x": x,
            "y": y,
            "heading": np.arctan2(-dx, dy),
            "speed": speed,
            "zoom": FULL_ZOOM,
        }
    )
    return table, {"sync_markers": {"start": 0.0, "end": float(t[-1])}}


def ivt_fixations(t, x, y, valid, px_per_degree):
    """Fixation durations by the Tobii I-VT filter defaults (Olsen 2012): 3-sample moving
    average, 30 deg/s velocity threshold, merge fixations < 75 ms and < 0.5 deg apart,
    discard those shorter than 60 ms."""
    k = np.ones(3) / 3
    xs, ys = np.convolve(np.nan_to_num(x), k, "same"), np.convolve(np.nan_to_num(y), k, "same")
    ok = valid & (np.convolve(valid.astype(float), k, "same") > 0.99)
    speed = np.hypot(np.diff(xs), np.diff(ys)) / px_per_degree / np.diff(t)
    slow = np.r_[False, (speed < 30.0) & ok[1:] & ok[:-1]].astype(int)
    edges = np.diff(np.r_[0, slow, 0])
    runs = zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1, strict=True)
    merged: list[list[float]] = []
    for a, b in runs:
        f = [t[a], t[b], xs[a : b + 1].mean(), ys[a : b + 1].mean()]
        if (
            merged
            and f[0] - merged[-1][1] < 0.075
            and np.hypot(f[2] - merged[-1][2], f[3] - merged[-1][3]) / px_per_degree < 0.5
        ):
            merged[-1][1] = f[1]
        else:
            merged.append(f)
    durations = np.array([b - a for a, b, _, _ in merged])
    return durations[durations >= 0.06]


@pytest.fixture(scope="module")
def long_drive(tiny_dataset):
    table, meta = drive_along(tiny_dataset.load_track(2), speed=40.0, seconds=90.0)
    stream, events = synthesize(
        table,
        tiny_dataset.load_track(2),
        meta,
        camera_for(tiny_dataset.dataset_info),
        CONFIG,
        episode=2,
    )
    return stream, events


def test_sampling_rate_is_60_hz_with_jitter(long_drive):
    stream, _ = long_drive
    dt = np.diff(stream.t)
    assert 1 / np.median(dt) == pytest.approx(60.0, rel=0.002)
    assert dt.min() > 0 and np.std(dt) > 0  # jitter, never out of order
    assert len(stream) == pytest.approx(91 * 60, rel=0.01)  # 90 s + 0.5 s before and after


def test_fixation_durations_fall_in_200_to_400_ms(long_drive):
    stream, events = long_drive
    assert 0.2 <= (events["end"] - events["start"]).median() <= 0.4
    detected = ivt_fixations(stream.t, stream.x, stream.y, stream.valid, CONFIG.px_per_degree)
    assert len(detected) > 100
    assert 0.2 <= np.median(detected) <= 0.4
    kinds = events["kind"].value_counts(normalize=True)
    assert kinds["path"] + kinds["tangent"] == pytest.approx(CONFIG.p_guiding, abs=0.08)
    assert kinds["tangent"] > 0.05  # this track has bends


def test_blinks_are_invalid_samples_at_a_plausible_rate(long_drive):
    stream, _ = long_drive
    invalid = ~stream.valid
    # 12 blinks/min of ~150 ms: ~3 % of the time.
    assert 0.01 < invalid.mean() < 0.07
    assert np.isnan(stream.x[invalid]).all()
    starts = np.flatnonzero(np.diff(invalid.astype(int)) == 1)
    assert 8 <= len(starts) <= 32  # ~18 expected in 91 s


def test_tracker_clock_differs_from_the_sim_clock_and_markers_align_it(long_drive):
    stream, _ = long_drive
    assert stream.t[0] > 99  # offset of 100..5000 s
    fit = fit_clock(stream.markers, {"start": 0.0, "end": 89.98})
    assert abs(fit.drift_ppm) < CONFIG.drift_ppm + 100  # marker jitter adds little over 90 s
    assert fit.to_sim(stream.t[0]) == pytest.approx(-0.5, abs=0.01)  # recording began 0.5 s early


def test_most_valid_samples_fall_on_road_pixels_of_the_real_frames(tiny_dataset):
    on_road, total = 0, 0
    for i in tiny_dataset.episode_indices():
        table, frames = tiny_dataset.load_table(i), tiny_dataset.load_frames(i)
        stream, _ = synthesize(
            table,
            tiny_dataset.load_track(i),
            tiny_dataset.load_meta(i),
            camera_for(tiny_dataset.dataset_info),
            CONFIG,
            episode=i,
        )
        times = table["timestamp"].to_numpy()
        sim_t = fit_clock(stream.markers, tiny_dataset.load_meta(i)["sync_markers"]).to_sim(
            stream.t
        )
        keep = stream.valid & (sim_t >= times[0]) & (sim_t <= times[-1])
        frame = np.searchsorted(times, sim_t[keep], side="right") - 1
        col, row = np.floor(stream.x[keep]).astype(int), np.floor(stream.y[keep]).astype(int)
        inside = (col >= 0) & (col < 96) & (row >= 0) & (row < 96)
        rgb = np.zeros((len(frame), 3), int)
        rgb[inside] = frames[frame[inside], row[inside], col[inside]]
        # CarRacing's road grey is (102..107) on all channels; allow the anti-aliased edge.
        grey = inside & (rgb.min(1) >= 98) & (rgb.max(1) <= 112) & (np.ptp(rgb, 1) <= 6)
        on_road += int(grey.sum())
        total += len(frame)
    assert total > 800  # 5 episodes × 3 s × 60 Hz, minus blinks
    assert on_road / total >= 0.8


def test_same_seed_same_stream_other_seed_other_stream(tiny_dataset):
    args = (
        tiny_dataset.load_table(0),
        tiny_dataset.load_track(0),
        tiny_dataset.load_meta(0),
        camera_for(tiny_dataset.dataset_info),
    )
    a, _ = synthesize(*args, CONFIG, episode=0)
    b, _ = synthesize(*args, CONFIG, episode=0)
    c, _ = synthesize(*args, SynthGazeConfig(seed=1), episode=0)
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.x, b.x)
    assert a.markers == b.markers
    assert not np.array_equal(a.t, c.t)


def test_the_camera_is_a_parameter(tiny_dataset):
    # The same drive seen by a 192-px camera: gaze lands in 192-px frame coordinates.
    args = (tiny_dataset.load_table(0), tiny_dataset.load_track(0), tiny_dataset.load_meta(0))
    big, _ = synthesize(*args, TopDownCamera(192, 192), CONFIG, episode=0)
    small, _ = synthesize(*args, TopDownCamera(96, 96), CONFIG, episode=0)
    assert np.nanmax(big.x) > 100 and np.nanmax(small.x) < 96
    with pytest.raises(GazedriveError, match="field 'camera' is fisheye"):
        DatasetInfo("CarRacing-v3", 50.0, (96, 96, 3), "fisheye", {"kind": "fisheye"}, 12)
    hood = camera_for(
        DatasetInfo(
            "CarRacing-v3", 50.0, (64, 64, 3), "hood", {"kind": "hood", "pitch_deg": 8.0}, 0
        )
    )
    assert (hood.width, hood.pitch_deg, hood.hud_rows) == (64, 8.0, 0)


def test_gaze_on_hood_frames_lands_on_the_road(tmp_path):
    from fixtures.colors import is_road
    from fixtures.datasets import make_dataset

    # The pursuit oracle's drive, as the tolerance below was set on: at the racing oracle's
    # speeds the 1–2 s headway puts more fixations at the far end of the visible road, where
    # the road is a pixel or two wide, and 75 % of samples land within a pixel of it.
    reader = make_dataset(
        tmp_path / "hood", episodes=1, max_steps=200, camera="hood", oracle_name="pursuit"
    )
    camera = camera_for(reader.dataset_info)
    stream, _ = synthesize(
        reader.load_table(0), reader.load_track(0), reader.load_meta(0), camera, CONFIG, episode=0
    )
    frames = reader.load_frames(0)
    start = stream.markers["start"]
    ok = stream.valid & np.isfinite(stream.x)
    idx = np.clip(np.round((stream.t[ok] - start) * 50).astype(int), 0, len(frames) - 1)
    cols = np.clip(np.floor(stream.x[ok]).astype(int), 0, 95)
    rows = np.clip(np.floor(stream.y[ok]).astype(int), 0, 95)
    on_road = is_road(frames[idx, rows, cols])
    # The far point sits a pixel or two under the horizon: allow a pixel of tolerance.
    near = np.zeros_like(on_road)
    for dr in (-1, 0, 1):
        near |= is_road(frames[idx, np.clip(rows + dr, 0, 95), cols])
    assert near.mean() >= 0.8, (on_road.mean(), near.mean())


def test_synth_dataset_writes_real_streams_and_refuses_to_overwrite(tiny_dataset, tmp_path):
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    paths = synth_dataset(root, CONFIG, episodes=[0, 3], progress=False)
    assert [p.name for p in paths] == ["ep_000000.parquet", "ep_000003.parquet"]
    stream = read_stream(root, 3)
    assert stream.source == "synthetic" and set(stream.markers) == {"start", "end"}
    assert SynthGazeConfig.load(root / "gaze" / "config.json") == CONFIG
    with pytest.raises(GazedriveError, match="--overwrite"):
        synth_dataset(root, CONFIG, episodes=[3], progress=False)
    with pytest.raises(GazedriveError, match=r"no episode\(s\) 9"):
        synth_dataset(root, CONFIG, episodes=[9], progress=False)


def test_synth_dataset_writes_nothing_when_an_episode_fails(tiny_dataset, tmp_path):
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    data = root / "data" / "ep_000001.parquet"
    good = data.read_bytes()
    data.write_bytes(good[: len(good) // 2])  # episode 1 cut short: read after episode 0
    with pytest.raises(GazedriveError, match=r"ep_000001\.parquet: corrupt episode data file"):
        synth_dataset(root, CONFIG, progress=False)
    assert not (root / "gaze").exists()  # episode 0's stream was built but not written
    data.write_bytes(good)  # repaired: the rerun needs no --overwrite
    paths = synth_dataset(root, CONFIG, progress=False)
    assert [p.name for p in paths] == [f"ep_{i:06d}.parquet" for i in range(5)]


def test_an_episode_named_twice_is_synthesised_once(tiny_dataset, tmp_path):
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    paths = synth_dataset(root, CONFIG, episodes=[3, 0, 3, 0], progress=False)
    assert [p.name for p in paths] == ["ep_000003.parquet", "ep_000000.parquet"]
    assert sorted(p.name for p in (root / "gaze").glob("*.parquet")) == [
        "ep_000000.parquet",
        "ep_000003.parquet",
    ]
