"""The LeRobot export, read back with pyarrow, pandas and ffmpeg against the dataset it came from.

LeRobot's own loader is not run here: lerobot needs torchvision, and torchvision's wheel for
this torch (2.13, CPU build) needs a CUDA torch, which is not installed (nor allowed) here
(a one-off check by hand with lerobot 0.4.4 is described in gazedrive.data.lerobot_export).
The tests check the layout LeRobot's source documents instead (v3.0, lerobot 0.6.2, commit
7427f31: ``meta/info.json``'s fields and feature schema, the parquet types HF datasets gives
each feature shape, ``meta/episodes`` and ``meta/tasks.parquet`` as LeRobot's metadata
reader reads them, frame ``i`` of an episode at ``from_timestamp + i / fps`` in its video).
"""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from PIL import Image

from fixtures.datasets import copy_dataset
from fixtures.synced import write_ideal_gaze
from gazedrive.data.lerobot_export import (
    ACTION,
    GAZE_POINT,
    GAZE_VALID,
    STATE,
    EpisodeGaze,
    LeRobotExportConfig,
    export_lerobot,
)
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.gaze.sync.dataset import latest_sync, load_sync

IMAGE = "observation.images.top"
# Keys LeRobot's DatasetInfo (lerobot/datasets/utils.py) reads from meta/info.json; it warns
# about any other key and ignores it.
INFO_KEYS = {
    "codebase_version",
    "fps",
    "features",
    "total_episodes",
    "total_frames",
    "total_tasks",
    "chunks_size",
    "data_files_size_in_mb",
    "video_files_size_in_mb",
    "data_path",
    "video_path",
    "robot_type",
    "splits",
}
INDEX_COLUMNS = ["timestamp", "frame_index", "episode_index", "index", "task_index"]
STAT_KEYS = {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}
# Episodes exported: 0 (train, gaze with a blink), 2 (train, no gaze stream: not synced) and 4
# (the test split, so it comes last).
EPISODES = (4, 0, 2)
# AV1 at LeRobot's CRF 30 in yuv420p (half-resolution colour) loses a little: measured 3.7
# levels of 255 at worst for one frame's mean |difference| on these frames.
VIDEO_MEAN_ABS_TOLERANCE = 6.0


def synced_source(root: Path):
    sync_hash = latest_sync(root)

    def gaze(episode: int) -> EpisodeGaze | None:
        if not (root / "sync" / sync_hash / f"ep_{episode:06d}.parquet").is_file():
            return None
        t = load_sync(root, sync_hash, episode)
        return EpisodeGaze(t["x"].to_numpy(), t["y"].to_numpy(), t["valid"].to_numpy())

    return gaze


@pytest.fixture(scope="module")
def synced(tiny_dataset, tmp_path_factory) -> Path:
    root = copy_dataset(tiny_dataset, tmp_path_factory.mktemp("lerobot") / "ds")
    write_ideal_gaze(root, [0, 1, 3, 4], blink=(0, slice(40, 60)))
    return root


@pytest.fixture(scope="module")
def video_export(synced, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("lerobot-video") / "out"
    config = LeRobotExportConfig(episodes=EPISODES)
    export_lerobot(synced, out, config, synced_source(synced), "sync/test")
    return out


def read_json(path: Path) -> dict:
    return json.loads(path.read_text())


def episodes_meta(out: Path) -> pd.DataFrame:
    return pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pandas()


def data_table(out: Path) -> pa.Table:
    return pq.read_table(out / "data/chunk-000/file-000.parquet")


def check_schema(out: Path, info: dict) -> None:
    """Every non-video feature is a parquet column of the type HF datasets gives LeRobot's
    declaration (lerobot/datasets/feature_utils.py get_hf_features_from_features): shape (1,)
    a scalar, (D,) a fixed-size list of D, 'image' a struct of PNG bytes and a path."""
    schema = pq.read_schema(out / "data/chunk-000/file-000.parquet")
    stored = [k for k, f in info["features"].items() if f["dtype"] != "video"]
    assert schema.names == stored
    for key in stored:
        feature, kind = info["features"][key], schema.field(key).type
        assert set(feature) >= {"dtype", "shape", "names"}
        if feature["dtype"] == "image":
            assert kind == pa.struct([("bytes", pa.binary()), ("path", pa.string())])
        elif feature["shape"] == [1]:
            assert kind == pa.from_numpy_dtype(np.dtype(feature["dtype"]))
        else:
            assert kind == pa.list_(
                pa.from_numpy_dtype(np.dtype(feature["dtype"])), feature["shape"][0]
            )
        if feature["names"] is not None and feature["dtype"] not in ("image", "video"):
            assert len(feature["names"]) == feature["shape"][0]


def test_info_json_follows_lerobot_v3(video_export, synced):
    info = read_json(video_export / "meta/info.json")
    assert set(info) == INFO_KEYS
    assert info["codebase_version"] == "v3.0" and info["fps"] == 50
    assert info["robot_type"] == "CarRacing-v3"
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (3, 450, 1)
    assert info["splits"] == {"train": "0:2", "test": "2:3"}
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["video_path"] == (
        "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    )
    features = info["features"]
    assert list(features) == [IMAGE, STATE, ACTION, GAZE_POINT, GAZE_VALID, *INDEX_COLUMNS]
    assert features[ACTION] == {
        "dtype": "float32",
        "shape": [3],
        "names": ["steer", "gas", "brake"],
    }
    assert features[STATE] == {"dtype": "float32", "shape": [1], "names": ["speed"]}
    assert features[GAZE_POINT]["shape"] == [2] and features[GAZE_VALID]["dtype"] == "bool"
    image = features[IMAGE]
    assert image["dtype"] == "video" and image["shape"] == [96, 96, 3]
    assert image["names"] == ["height", "width", "channels"]
    check_schema(video_export, info)
    # The video stream is what info.json says it is.
    mp4 = video_export / info["video_path"].format(video_key=IMAGE, chunk_index=0, file_index=0)
    meta = next(imageio_ffmpeg.read_frames(str(mp4)))
    video = image["info"]
    assert (video["video.codec"], meta["codec"]) == ("av1", "av1")
    assert (
        meta["pix_fmt"].startswith(video["video.pix_fmt"]) and video["video.pix_fmt"] == "yuv420p"
    )
    assert meta["size"] == (video["video.width"], video["video.height"]) == (96, 96)
    assert meta["fps"] == video["video.fps"] == 50
    assert (video["video.g"], video["video.crf"], video["has_audio"]) == (2, 30, False)
    tasks = pd.read_parquet(video_export / "meta/tasks.parquet")
    assert tasks.index.name == "task" and list(tasks.index) == ["drive the lap"]
    assert tasks["task_index"].tolist() == [0]
    provenance = read_json(video_export / "meta/gazedrive.json")
    assert provenance["hud_rows"] == 12 and provenance["gaze"] == "sync/test"
    assert provenance["episodes"] == {"0": 0, "1": 2, "2": 4}
    assert provenance["source"] == str(synced.resolve())


def test_rows_hold_the_datasets_values(video_export, synced):
    reader = DatasetReader(synced)
    data = data_table(video_export).to_pandas()
    meta = episodes_meta(video_export)
    assert meta["gazedrive/episode_index"].tolist() == [0, 2, 4]
    assert meta["gazedrive/split"].tolist() == ["train", "train", "test"]
    assert meta["episode_index"].tolist() == [0, 1, 2]
    assert meta["tasks"].map(list).tolist() == [["drive the lap"]] * 3
    assert data["index"].tolist() == list(range(450))
    assert (data["task_index"] == 0).all()
    start = 0
    for _, row in meta.iterrows():
        source = reader.load_episode(row["gazedrive/episode_index"])
        rows = data[data["episode_index"] == row["episode_index"]]
        n = len(source.frames)
        assert row["length"] == len(rows) == n
        assert (row["dataset_from_index"], row["dataset_to_index"]) == (start, start + n)
        assert row["data/chunk_index"] == row["data/file_index"] == 0
        assert rows["index"].tolist() == list(range(start, start + n))
        assert rows["frame_index"].tolist() == list(range(n))
        np.testing.assert_array_equal(np.stack(rows[ACTION]), source.actions)
        np.testing.assert_array_equal(rows[STATE], source.table["speed"].to_numpy(np.float32))
        np.testing.assert_array_equal(rows["timestamp"], source.timestamps.astype(np.float32))
        start += n


def test_video_frames_decode_close_to_the_stored_ones(video_export, synced):
    reader = DatasetReader(synced)
    mp4 = video_export / f"videos/{IMAGE}/chunk-000/file-000.mp4"
    decoded = np.stack(
        [
            np.frombuffer(b, np.uint8).reshape(96, 96, 3)
            for b in list(imageio_ffmpeg.read_frames(str(mp4)))[1:]
        ]
    )
    assert len(decoded) == 450
    meta = episodes_meta(video_export)
    start = 0
    for _, row in meta.iterrows():
        frames = reader.load_frames(row["gazedrive/episode_index"])
        # An episode's frames lie at from_timestamp + i / fps, after the previous episode's.
        assert row[f"videos/{IMAGE}/from_timestamp"] == pytest.approx(start / 50)
        assert row[f"videos/{IMAGE}/to_timestamp"] == pytest.approx((start + len(frames)) / 50)
        assert row[f"videos/{IMAGE}/chunk_index"] == row[f"videos/{IMAGE}/file_index"] == 0
        first = round(row[f"videos/{IMAGE}/from_timestamp"] * 50)
        mine = decoded[first : first + len(frames)].astype(np.int16)
        per_frame = np.abs(mine - frames).mean(axis=(1, 2, 3))
        assert per_frame.max() <= VIDEO_MEAN_ABS_TOLERANCE
        # ... and closer to stored frame i than to its neighbours: the frames are not shifted
        # (the car stands still at first, so the comparison is over the whole episode).
        assert per_frame.mean() < np.abs(mine[1:] - frames[:-1]).mean()
        assert per_frame.mean() < np.abs(mine[:-1] - frames[1:]).mean()
        start += len(frames)


def test_gaze_columns_are_the_synced_gaze(video_export, synced):
    data = data_table(video_export).to_pandas()
    sync_hash = latest_sync(synced)
    for new, old in enumerate((0, 2, 4)):
        rows = data[data["episode_index"] == new]
        point, valid = np.stack(rows[GAZE_POINT]), rows[GAZE_VALID].to_numpy()
        if old == 2:  # no gaze stream, so not synced: no valid point
            assert not valid.any() and np.isnan(point).all()
            continue
        synced_gaze = load_sync(synced, sync_hash, old)
        np.testing.assert_array_equal(valid, synced_gaze["valid"].to_numpy())
        xy = synced_gaze[["x", "y"]].to_numpy(np.float64) / 96
        np.testing.assert_allclose(point[valid], xy[valid], rtol=0, atol=1e-7)
        assert np.isnan(point[~valid]).all()
        if old == 0:
            # the blink (sync keeps a sample up to --max-age-ms 100, 5 frames, after it)
            assert not valid[45:60].any() and valid.mean() > 0.8


def test_stats_match_the_exported_values(video_export, synced):
    data = data_table(video_export).to_pandas()
    stats = read_json(video_export / "meta/stats.json")
    assert set(stats) == {IMAGE, STATE, ACTION, GAZE_POINT, GAZE_VALID, *INDEX_COLUMNS}
    actions = np.stack(data[ACTION]).astype(np.float64)
    assert set(stats[ACTION]) == STAT_KEYS and stats[ACTION]["count"] == [450]
    np.testing.assert_allclose(stats[ACTION]["mean"], actions.mean(axis=0), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(stats[ACTION]["std"], actions.std(axis=0), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(stats[ACTION]["min"], actions.min(axis=0))
    np.testing.assert_allclose(stats[STATE]["max"], [data[STATE].max()])
    assert np.array(stats[IMAGE]["mean"]).shape == (3, 1, 1)
    assert 0 <= np.min(stats[IMAGE]["min"]) < np.max(stats[IMAGE]["max"]) <= 1
    points = np.stack(data[GAZE_POINT]).astype(np.float64)
    valid = data[GAZE_VALID].to_numpy()
    assert stats[GAZE_POINT]["count"] == [int(valid.sum())]
    np.testing.assert_allclose(stats[GAZE_POINT]["mean"], points[valid].mean(axis=0), rtol=1e-9)
    assert stats[GAZE_VALID]["mean"] == pytest.approx([valid.mean()])
    # Per episode, in meta/episodes: that episode's values; no gaze at all gives null stats.
    meta = episodes_meta(video_export)
    for _, row in meta.iterrows():
        rows = data[data["episode_index"] == row["episode_index"]]
        np.testing.assert_allclose(
            row[f"stats/{ACTION}/mean"], np.stack(rows[ACTION]).astype(np.float64).mean(axis=0)
        )
        assert row[f"stats/{ACTION}/count"].tolist() == [len(rows)]
        q = np.quantile(rows[STATE].to_numpy(np.float64), 0.9)
        assert row[f"stats/{STATE}/q90"].tolist() == pytest.approx([q])
    assert meta[f"stats/{GAZE_POINT}/mean"].isna().tolist() == [False, True, False]
    # An image's stats: per channel, pixels / 255, over 100 frames evenly spread (of 150).
    frames = DatasetReader(synced).load_frames(4)
    picked = frames[np.round(np.linspace(0, 149, 100)).astype(int)].astype(np.float64) / 255
    table = pq.read_table(video_export / "meta/episodes/chunk-000/file-000.parquet")
    image_mean = np.array(table.column(f"stats/{IMAGE}/mean").to_pylist()[2])
    assert image_mean.shape == (3, 1, 1)
    np.testing.assert_allclose(image_mean.reshape(3), picked.mean(axis=(0, 1, 2)), rtol=1e-9)
    assert meta[f"stats/{IMAGE}/count"].iloc[2].tolist() == [100]


def test_images_are_lossless_and_fps_keeps_every_nth_frame(synced, tmp_path):
    out = tmp_path / "png"
    out.mkdir()  # an empty OUT folder is fine
    config = LeRobotExportConfig(images=True, fps=25, episodes=(0, 1))
    done = export_lerobot(synced, out, config)
    assert (done.storage, done.fps, done.stride, done.frames, done.gaze) == (
        "image",
        25,
        2,
        150,
        False,
    )
    info = read_json(out / "meta/info.json")
    assert info["fps"] == 25 and info["video_path"] is None and not (out / "videos").exists()
    assert info["features"][IMAGE]["dtype"] == "image" and GAZE_POINT not in info["features"]
    check_schema(out, info)
    data = data_table(out).to_pandas()
    reader = DatasetReader(synced)
    for new, old in enumerate((0, 1)):
        rows = data[data["episode_index"] == new]
        source = reader.load_episode(old)
        frames = np.stack([np.asarray(Image.open(io.BytesIO(r["bytes"]))) for r in rows[IMAGE]])
        np.testing.assert_array_equal(frames, source.frames[::2])  # bit for bit
        np.testing.assert_array_equal(rows["timestamp"], source.timestamps[::2].astype(np.float32))
        np.testing.assert_allclose(rows["timestamp"], np.arange(len(rows)) / 25, atol=1e-6)
        np.testing.assert_array_equal(np.stack(rows[ACTION]), source.actions[::2])
        assert rows["frame_index"].tolist() == list(range(75))
    assert not any(p.name.startswith(".tmp-") for p in tmp_path.iterdir())


def test_h264_video_is_lerobots_other_codec(synced, tmp_path):
    done = export_lerobot(
        synced, tmp_path / "h264", LeRobotExportConfig(vcodec="h264", episodes=(1,))
    )
    info = read_json(done.out / "meta/info.json")
    assert info["features"][IMAGE]["info"]["video.codec"] == "h264"
    mp4 = done.out / f"videos/{IMAGE}/chunk-000/file-000.mp4"
    meta = next(imageio_ffmpeg.read_frames(str(mp4)))
    assert meta["codec"] == "h264" and meta["fps"] == 50


def off_grid_copy(synced: Path, dest: Path, episode: int) -> Path:
    """A copy whose ``episode`` has timestamps 1 % slow (still increasing, so the reader
    accepts them), which LeRobot's time lookup cannot use."""
    root = copy_dataset(synced, dest)
    path = root / f"data/ep_{episode:06d}.parquet"
    table = pq.read_table(path)
    slow = pa.array(table.column("timestamp").to_numpy() * 1.01, pa.float64())
    pq.write_table(
        table.set_column(table.schema.get_field_index("timestamp"), "timestamp", slow), path
    )
    return root


def test_bad_inputs_are_refused_in_one_line_and_leave_nothing(synced, tmp_path):
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / "keep.txt").write_text("mine")
    with pytest.raises(GazedriveError, match="exists and is not empty"):
        export_lerobot(synced, taken)
    assert [p.name for p in taken.iterdir()] == ["keep.txt"]
    with pytest.raises(GazedriveError, match=r"--fps 7: expected a whole number that divides"):
        export_lerobot(synced, tmp_path / "a", LeRobotExportConfig(fps=7))
    with pytest.raises(GazedriveError, match=r"no episode 9 \(the dataset has 0, 1, 2, 3, 4\)"):
        export_lerobot(synced, tmp_path / "b", LeRobotExportConfig(episodes=(0, 9)))
    with pytest.raises(GazedriveError, match="--vcodec vp9: expected one of h264, libsvtav1"):
        export_lerobot(synced, tmp_path / "c", LeRobotExportConfig(vcodec="vp9"))
    # Timestamps off LeRobot's frame grid in the second episode: refused naming the file and
    # row, after the first episode was written, and nothing is left behind.
    bad = off_grid_copy(synced, tmp_path / "bad", episode=1)
    out = tmp_path / "out" / "off-grid"
    with pytest.raises(GazedriveError) as caught:
        export_lerobot(bad, out, LeRobotExportConfig(episodes=(0, 1)))
    message = str(caught.value)
    assert f"{bad / 'data/ep_000001.parquet'}: column 'timestamp' row " in message
    assert "expected" in message and "\n" not in message
    assert not out.exists() and list(out.parent.iterdir()) == []
    shutil.rmtree(bad)
