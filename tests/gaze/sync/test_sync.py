"""Sync: hand-built streams, numbers worked by hand."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from fixtures.datasets import copy_dataset
from gazedrive.errors import GazedriveError
from gazedrive.gaze.stream import GazeStream, write_stream
from gazedrive.gaze.sync.clock import fit_clock
from gazedrive.gaze.sync.dataset import SyncConfig, sync_dataset, sync_dir, sync_episode

W = H = 96


def _stream(t, x, y, valid, markers) -> GazeStream:
    return GazeStream(
        t=t, x=x, y=y, valid=valid, source="synthetic", rate_hz=100.0, markers=markers
    )


def test_hand_built_stream_gives_the_hand_computed_point():
    # Tracker clock = sim clock + 100 s (one marker: offset only). Samples 10 ms apart.
    stream = _stream(
        t=100 + np.array([0.00, 0.01, 0.02, 0.03, 0.04, 0.05, 0.06]),
        x=[10.0, 11.0, 12.0, 30.0, 99.0, 14.0, 50.0],
        y=[20.0] * 7,
        valid=[True, True, True, True, False, True, True],
        markers={"start": 100.0},
    )
    points, fit = sync_episode(stream, np.array([0.055]), {"start": 0.0}, SyncConfig(), W, H)
    assert fit.scale == 1.0 and fit.markers == ("start",)
    # Frame at sim 0.055: the reference is sample 5 (t 0.05, x 14), the latest valid one at or
    # before it (sample 6 at 0.06 is later). Window = samples 5, 4, 3, 2, 1 (k = 0..4):
    #   sample 4 is a blink (invalid)                     → dropped
    #   sample 3 is 16 px from the reference > 4.229 px   → outlier, dropped (radius 10/227·96)
    #   samples 2 (k=3, weight 0.8³=0.512) and 1 (k=4, 0.8⁴=0.4096) are 2 and 3 px away → kept
    # x = (14·1 + 12·0.512 + 11·0.4096) / (1 + 0.512 + 0.4096) = 24.6496 / 1.9216 = 12.82764
    assert points["x"][0] == pytest.approx(12.82764, abs=1e-4)
    assert points["y"][0] == pytest.approx(20.0)
    assert points["n_samples"][0] == 3 and bool(points["valid"][0])


def test_two_markers_fit_offset_and_drift():
    # Tracker runs 0.2 % fast: markers at tracker 50.00 and 60.02 for sim 0 and 10.
    # A sample at tracker 55.01 is sim (55.01 - 50)·10/10.02 = 5.0000 exactly.
    stream = _stream(
        t=[50.0, 55.01, 60.02],
        x=[1.0, 40.0, 2.0],
        y=[1.0, 30.0, 2.0],
        valid=[True, True, True],
        markers={"start": 50.0, "end": 60.02},
    )
    sim = {"start": 0.0, "end": 10.0}
    points, fit = sync_episode(stream, np.array([5.0 + 1e-9]), sim, SyncConfig(window=1), W, H)
    assert fit.drift_ppm == pytest.approx(-1996.0, abs=0.5)  # 10/10.02 - 1 = -0.1996 %
    assert (points["x"][0], points["y"][0]) == (40.0, 30.0)
    # With the start marker alone the same sample lands at sim 5.01, after the frame; the
    # latest sample before the frame is then the one at sim 0, 5 s old: no gaze for it.
    points, fit = sync_episode(
        stream, np.array([5.0 + 1e-9]), {"start": 0.0}, SyncConfig(window=1), W, H
    )
    assert fit.to_sim(55.01) == pytest.approx(5.01)
    assert not points["valid"][0] and np.isnan(points["x"][0])


def test_frames_without_valid_gaze_are_flagged_not_filled():
    stream = _stream(
        t=[1.0, 1.01, 1.02, 1.5],
        x=[5.0, 5.0, 5.0, 6.0],
        y=[5.0] * 4,
        valid=[True, True, True, False],
        markers={"start": 1.0},
    )
    frames = np.array([-0.1, 0.025, 0.2, 0.6])  # before any sample; fine; stale; only a blink
    points, _ = sync_episode(stream, frames, {"start": 0.0}, SyncConfig(max_age_s=0.1), W, H)
    np.testing.assert_array_equal(points["valid"], [False, True, False, False])
    assert np.isnan(points["x"][[0, 2, 3]]).all() and points["x"][1] == 5.0
    np.testing.assert_array_equal(points["n_samples"], [0, 3, 0, 0])


def test_off_frame_samples_are_not_used_unless_asked():
    stream = _stream(
        t=[0.0, 0.01], x=[10.0, 120.0], y=[10.0, 10.0], valid=[True, True], markers={"start": 0.0}
    )
    points, _ = sync_episode(stream, np.array([0.015]), {"start": 0.0}, SyncConfig(), W, H)
    assert points["x"][0] == 10.0  # the 120-px sample is off the 96-px frame
    kept, _ = sync_episode(
        stream, np.array([0.015]), {"start": 0.0}, SyncConfig(drop_off_frame=False, window=1), W, H
    )
    assert kept["x"][0] == 120.0


def test_markers_that_do_not_agree_are_refused():
    with pytest.raises(GazedriveError, match="no sync marker in common"):
        fit_clock({"begin": 1.0}, {"start": 0.0}, "ep_000003.parquet")
    with pytest.raises(GazedriveError, match=r"ep_000003\.parquet: markers end, start imply"):
        fit_clock({"start": 0.0, "end": 20.0}, {"start": 0.0, "end": 10.0}, "ep_000003.parquet")


def test_sync_dataset_writes_the_format(tiny_dataset, tmp_path):
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    times = tiny_dataset.load_table(1)["timestamp"].to_numpy()
    # Episode 1: gaze fixed at (30.5, 40.5) on a clock 1000 s ahead, sampled at 60 Hz.
    t = 1000 + np.arange(-0.1, times[-1] + 0.1, 1 / 60)
    write_stream(
        root,
        1,
        _stream(
            t,
            np.full(len(t), 30.5),
            np.full(len(t), 40.5),
            np.ones(len(t), bool),
            {"start": 1000.0, "end": 1000 + times[-1]},
        ),
    )
    config = SyncConfig()
    summary = sync_dataset(root, config, progress=False)
    assert summary["episode_index"].tolist() == [1]
    out = sync_dir(root, config)
    assert SyncConfig.load(out / "config.json") == config
    points = pd.read_parquet(out / "ep_000001.parquet")
    assert list(points.columns) == ["frame_index", "x", "y", "valid", "n_samples"]
    assert points["frame_index"].dtype == np.int32 and points["n_samples"].dtype == np.int8
    assert points["valid"].all() and np.allclose(points[["x", "y"]], [30.5, 40.5])
    clock = json.loads((out / "clock.json").read_text())["ep_000001"]
    assert clock["drift_ppm"] == pytest.approx(0.0, abs=1e-6)


def test_sync_without_streams_says_what_to_run(tiny_dataset):
    with pytest.raises(GazedriveError, match="gaze synth"):
        sync_dataset(tiny_dataset.root, SyncConfig(), progress=False)


def _one_frame(x: list[float], y: list[float] | None = None, config: SyncConfig | None = None):
    """Sync five valid samples 10 ms apart to one frame just after the last (the reference)."""
    n = len(x)
    stream = _stream(
        t=np.arange(n) * 0.01,
        x=x,
        y=y if y is not None else [20.0] * n,
        valid=[True] * n,
        markers={"start": 0.0},
    )
    frame = np.array([(n - 1) * 0.01 + 0.001])
    points, _ = sync_episode(stream, frame, {"start": 0.0}, config or SyncConfig(), W, H)
    return float(points["x"][0]), float(points["y"][0]), int(points["n_samples"][0])


def test_a_lone_outlier_reference_gives_way_to_the_four_agreeing_samples():
    # Samples (oldest first) 10, 11, 12, 13 agree; the reference (newest, k = 0) is at 40,
    # 27 px from its nearest neighbour (radius 4.229 px): the reference is the outlier.
    # Newest other sample (13, k = 1) is the anchor; 10..13 lie within the radius of it.
    # x = (13·0.8 + 12·0.64 + 11·0.512 + 10·0.4096) / (0.8 + 0.64 + 0.512 + 0.4096)
    #   = 27.808 / 2.3616 = 11.77507
    x, y, n = _one_frame([10.0, 11.0, 12.0, 13.0, 40.0])
    assert x == pytest.approx(27.808 / 2.3616, abs=1e-4) and y == 20.0 and n == 4
    # The same in y: distance is 2-D.
    x, y, n = _one_frame([10.0] * 5, [20.0, 20.0, 21.0, 21.0, 60.0])
    assert x == 10.0 and y == pytest.approx(
        (21 * 0.8 + 21 * 0.64 + 20 * 0.512 + 20 * 0.4096) / 2.3616, abs=1e-4
    )


def test_the_paper_rule_holds_when_the_reference_has_a_neighbour_or_no_majority():
    # Saccade: the reference and the sample before it are at the new place (40, 41): the
    # reference has a neighbour, so the paper's rule keeps those two and drops the old three.
    x, _, n = _one_frame([10.0, 11.0, 12.0, 41.0, 40.0])
    assert n == 2 and x == pytest.approx((40 * 1 + 41 * 0.8) / 1.8, abs=1e-4)
    # Reference isolated, but the others do not agree (newest other at 70, the rest near 10):
    # only 1 of 5 samples is near the anchor, no majority → the reference stands alone.
    x, _, n = _one_frame([10.0, 11.0, 12.0, 70.0, 40.0])
    assert (x, n) == (40.0, 1)
    # Two samples only (reference + one, far apart): no majority of others can exist.
    x, _, n = _one_frame([10.0, 40.0])
    assert (x, n) == (40.0, 1)
    # A majority of three of five (anchor 13 and 12, 11 agree; 70 does not) is enough:
    # x = (13·0.8 + 12·0.64 + 11·0.512) / (0.8 + 0.64 + 0.512) = 23.712 / 1.952
    x, _, n = _one_frame([70.0, 11.0, 12.0, 13.0, 40.0])
    assert n == 3 and x == pytest.approx(23.712 / 1.952, abs=1e-4)


def test_long_windows_are_bounded_and_processed_in_blocks():
    # A window of 127 (the largest) over a long episode gives the same points as frame by frame.
    rng = np.random.default_rng(0)
    t = np.arange(0, 30, 1 / 60)
    stream = _stream(
        t,
        rng.uniform(0, 96, len(t)),
        rng.uniform(0, 96, len(t)),
        rng.random(len(t)) > 0.1,
        {"start": 0.0},
    )
    frames = np.arange(0.05, 29.9, 1 / 50)
    config = SyncConfig(window=127, max_age_s=1.0)
    whole, _ = sync_episode(stream, frames, {"start": 0.0}, config, W, H)
    one, _ = sync_episode(stream, frames[100:101], {"start": 0.0}, config, W, H)
    assert whole["n_samples"].max() <= 127
    np.testing.assert_array_equal(
        whole.iloc[100][["x", "y", "n_samples"]].to_numpy(),
        one.iloc[0][["x", "y", "n_samples"]].to_numpy(),
    )


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"window": 1_000_000_000}, r"window 1000000000: expected a whole number in \[1, 127\]"),
        ({"window": 0}, "window"),
        ({"window": 2.5}, "window"),
        ({"window": True}, "window"),
        ({"max_age_s": float("inf")}, "max_age_s inf: expected a finite number"),
        ({"max_age_s": float("nan")}, "max_age_s"),
        ({"max_age_s": 1e9}, "max_age_s"),
        ({"outlier_radius_frac": float("inf")}, "outlier_radius_frac"),
        ({"weight_decay": float("nan")}, "weight_decay"),
        ({"max_drift_ppm": float("nan")}, "max_drift_ppm"),
    ],
)
def test_sync_config_refuses_values_that_cannot_work(change, message):
    with pytest.raises(ValueError, match=message):
        SyncConfig(**change)


def test_sync_cli_refuses_a_huge_window_in_one_line(tiny_dataset, capsys):
    from gazedrive.cli import main

    assert main(["sync", str(tiny_dataset.root), "--window", "1000000000"]) == 2
    assert main(["sync", str(tiny_dataset.root), "--max-age-ms", "inf"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "--window 1000000000: expected a whole number in [1, 127]" in err[0]
    assert "max_age_s must be a finite number" in err[1] and "--max-age-ms inf" in err[1]
