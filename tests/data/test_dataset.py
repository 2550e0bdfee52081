"""Writer/reader round trips and the errors a damaged dataset gives."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from fixtures.datasets import copy_dataset
from gazedrive import constants
from gazedrive.data.episode import Episode, split_for_episode
from gazedrive.data.info import DatasetInfo, write_info
from gazedrive.data.reader import DatasetReader
from gazedrive.data.writer import DatasetWriter
from gazedrive.errors import GazedriveError


def top_info(**changes) -> DatasetInfo:
    """A valid DatasetInfo of 96×96 top-view frames; ``changes`` replace fields."""
    fields = {
        "env_id": "test",
        "fps": 50.0,
        "frame_shape": (96, 96, 3),
        "camera": "top",
        "camera_params": {"kind": "top"},
        "hud_rows": 12,
        **changes,
    }
    return DatasetInfo(**fields)


def synthetic_episode(n: int = 7, seed: int = 0) -> Episode:
    rng = np.random.default_rng(seed)
    frames = rng.integers(0, 256, size=(n, 96, 96, 3), dtype=np.uint8)
    table = pd.DataFrame(
        {
            constants.FRAME_INDEX: np.arange(n, dtype=np.int32),
            constants.TIMESTAMP: np.arange(n) / 50.0,
            "steer": rng.uniform(-1, 1, n).astype(np.float32),
            "gas": rng.uniform(0, 1, n).astype(np.float32),
            "brake": rng.uniform(0, 1, n).astype(np.float32),
        }
    )
    track = rng.normal(size=(30, 4))
    return Episode(frames, table, track, {"seed": seed, "return": 1.5, "lap_finished": False})


def test_round_trip_is_exact(tmp_path):
    writer = DatasetWriter(tmp_path / "ds", top_info())
    episodes = {i: synthetic_episode(seed=i) for i in range(3)}
    for i, ep in episodes.items():
        writer.write_episode(i, ep)
    writer.rebuild_index()
    reader = DatasetReader(tmp_path / "ds")
    assert reader.episode_indices() == [0, 1, 2]
    for i, ep in episodes.items():
        back = reader.load_episode(i)
        assert np.array_equal(back.frames, ep.frames)
        assert back.frames.dtype == np.uint8
        assert np.array_equal(back.actions, ep.actions)
        assert np.array_equal(back.timestamps, ep.timestamps)
        assert np.array_equal(back.track, ep.track)
        assert back.meta["seed"] == i
        for (frame, action, t), j in zip(reader.iter_frames(i), range(len(ep.frames)), strict=True):
            assert np.array_equal(frame, ep.frames[j]) and t == ep.timestamps[j]
            assert np.array_equal(action, ep.actions[j])


def test_files_read_with_pandas_and_numpy_alone(tiny_dataset):
    root = tiny_dataset.root
    table = pd.read_parquet(root / "data" / "ep_000000.parquet")
    frames = np.load(root / "frames" / "ep_000000.npz")["frames"]
    assert len(table) == len(frames) == 150
    assert frames.shape[1:] == (96, 96, 3)
    index = pd.read_parquet(root / "meta" / "episodes.parquet")
    assert list(index["episode_index"]) == [0, 1, 2, 3, 4]
    assert list(index["split"]) == ["train"] * 4 + ["test"]


def test_recorded_timestamps_strictly_increase(tiny_dataset):
    for i in tiny_dataset.episode_indices():
        t = tiny_dataset.load_table(i)[constants.TIMESTAMP].to_numpy()
        assert np.all(np.diff(t) > 0)
        assert t[0] == 0.0 and np.allclose(np.diff(t), 1 / 50)


def test_recorded_episode_holds_every_promised_field(tiny_dataset):
    ep = tiny_dataset.load_episode(1)
    for column in (
        *constants.ACTION_COLUMNS,
        *constants.EXECUTED_COLUMNS,
        *constants.POSE_COLUMNS,
        *constants.TARGET_COLUMNS,
    ):
        assert column in ep.table and np.isfinite(ep.table[column]).all()
    assert ep.track.shape[1] == 4 and len(ep.track) > 100
    assert ep.meta["seed"] == 1 and "sync_markers" in ep.meta
    assert np.all((ep.actions[:, 1:] >= 0) & (ep.actions[:, 1:] <= 1))


def test_split_is_by_episode():
    assert [split_for_episode(i) for i in range(10)] == ["train"] * 4 + ["test"] + ["train"] * 4 + [
        "test"
    ]


def test_corrupt_files_give_clear_errors(tiny_dataset, tmp_path):
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    (root / "frames" / "ep_000001.npz").write_bytes(b"not a zip")
    reader = DatasetReader(root)
    with pytest.raises(GazedriveError, match=r"ep_000001\.npz: corrupt frames file"):
        reader.load_frames(1)
    data = root / "data" / "ep_000002.parquet"
    data.write_bytes(data.read_bytes()[:100])
    with pytest.raises(GazedriveError, match=r"ep_000002\.parquet"):
        reader.load_table(2)
    with pytest.raises(GazedriveError, match="episode 9 is missing"):
        reader.load_table(9)
    # The damage stays local: other episodes still load.
    assert len(reader.load_frames(0)) == 150


def test_missing_columns_and_wrong_versions(tmp_path, tiny_dataset):
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    path = root / "data" / "ep_000000.parquet"
    table = pq.read_table(path).drop(["steer"])
    pq.write_table(table, path)
    with pytest.raises(GazedriveError, match=r"missing column.*steer"):
        DatasetReader(root).load_table(0)
    info = root / "meta" / "info.json"
    info.write_text(info.read_text().replace('"format_version": 1', '"format_version": 99'))
    with pytest.raises(GazedriveError, match="format_version"):
        DatasetReader(root)
    with pytest.raises(GazedriveError, match="not a gazedrive dataset"):
        DatasetReader(tmp_path / "nowhere")


def test_written_files_get_ordinary_permissions(tmp_path):
    import os

    from gazedrive.io import write_json

    write_json(tmp_path / "x.json", {"a": 1})
    mask = os.umask(0)
    os.umask(mask)
    assert os.stat(tmp_path / "x.json").st_mode & 0o777 == 0o666 & ~mask


def test_dataset_info_is_typed_and_round_trips(tmp_path, tiny_dataset):
    info = tiny_dataset.dataset_info
    assert (info.fps, info.camera, info.frame_shape, info.hud_rows) == (
        50.0,
        "top",
        (96, 96, 3),
        12,
    )
    assert info.camera_params["kind"] == "top" and info.collect["episodes"] >= 1
    assert not hasattr(tiny_dataset, "info")  # one metadata object: the typed one
    write_info(tmp_path, info)
    assert DatasetInfo.read(tmp_path) == info


@pytest.mark.parametrize(
    ("field", "value", "expected"),
    [
        ("fps", 0, "a number > 0"),
        ("fps", "50", "a number > 0"),
        ("camera", "side", "'top' or 'hood'"),
        ("camera_params", {"kind": "hood"}, "'kind': 'top'"),
        ("hud_rows", 96, "a whole number in [0, 96)"),
        ("hud_rows", True, "a whole number"),
        ("env_id", "", "simulator's id"),
    ],
)
def test_dataset_info_refuses_a_bad_field_naming_file_and_field(tmp_path, field, value, expected):
    content = top_info().to_dict()
    content[field] = value
    path = tmp_path / "meta" / "info.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(content))
    with pytest.raises(GazedriveError) as error:
        DatasetInfo.read(tmp_path)
    message = str(error.value)
    assert message.startswith(f"{path}: field {field!r}") and expected in message
    assert "\n" not in message
    with pytest.raises(GazedriveError, match=f"DatasetInfo: field {field!r}"):
        top_info(**{field: value})


def test_dataset_info_missing_fields_are_refused_not_defaulted(tmp_path):
    content = top_info().to_dict()
    del content["hud_rows"], content["camera"]
    path = tmp_path / "meta" / "info.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(content))
    with pytest.raises(GazedriveError, match=r"info.json: missing field\(s\) camera, hud_rows"):
        DatasetReader(tmp_path)
