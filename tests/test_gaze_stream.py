"""The raw gaze stream file: round trip, validation, and no file on bad input."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from gazedrive.errors import GazedriveError
from gazedrive.gaze.stream import (
    GazeStream,
    read_stream,
    read_stream_file,
    refuse_existing,
    stream_episodes,
    stream_path,
    write_stream,
)


def _stream(**kw) -> GazeStream:
    base = dict(
        t=[10.0, 10.5, 11.0],
        x=[1.5, np.nan, 3.0],
        y=[2.0, 5.0, 4.0],
        valid=[True, True, False],
        source="synthetic",
        rate_hz=60.0,
        markers={"start": 10.25},
        extra={"note": "hand-made"},
    )
    base.update(kw)
    return GazeStream(**base)


def test_round_trip_keeps_every_value(tmp_path):
    stream = _stream()
    path = write_stream(tmp_path, 7, stream)
    assert path == tmp_path / "gaze" / "ep_000007.parquet"
    back = read_stream(tmp_path, 7)
    np.testing.assert_array_equal(back.t, [10.0, 10.5, 11.0])
    # A NaN position is not a gaze point (sample 1); an invalid sample loses its position (2).
    np.testing.assert_array_equal(back.valid, [True, False, False])
    np.testing.assert_array_equal(back.x, np.array([1.5, np.nan, np.nan], np.float32))
    np.testing.assert_array_equal(back.y, np.array([2.0, np.nan, np.nan], np.float32))
    assert back.x.dtype == np.float32 and back.t.dtype == np.float64
    assert back.source == "synthetic" and back.rate_hz == 60.0
    assert back.markers == {"start": 10.25} and back.extra == {"note": "hand-made"}
    assert stream_episodes(tmp_path) == [7]
    schema = pq.read_schema(path)
    assert [f.name for f in schema] == ["t", "x", "y", "valid"]


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"t": [10.0, 9.0, 11.0]}, "go backwards at sample 1"),
        ({"t": [], "x": [], "y": [], "valid": []}, "no samples"),
        ({"source": "webcam"}, "source 'webcam'"),
        ({"rate_hz": 0.0}, "rate_hz"),
        ({"markers": {"start": float("nan")}}, "marker 'start'"),
    ],
)
def test_bad_stream_is_refused_and_nothing_is_written(tmp_path, change, message):
    with pytest.raises(GazedriveError, match=message) as info:
        write_stream(tmp_path, 0, _stream(**change))
    assert "ep_000000.parquet" in str(info.value)  # the message names the file
    assert not list(tmp_path.rglob("*.parquet"))


def test_reading_something_else_names_the_file(tmp_path):
    path = tmp_path / "gaze" / "ep_000001.parquet"
    path.parent.mkdir()
    pq.write_table(pa.table({"a": [1]}), path)
    with pytest.raises(GazedriveError, match=r"ep_000001\.parquet: not a readable"):
        read_stream_file(path)
    with pytest.raises(GazedriveError, match="no gaze stream"):
        read_stream(tmp_path, 2)


def test_existing_streams_are_not_replaced_silently(tmp_path):
    write_stream(tmp_path, 3, _stream())
    with pytest.raises(GazedriveError, match=r"episode\(s\) 3; pass --overwrite"):
        refuse_existing(tmp_path, [2, 3], overwrite=False)
    refuse_existing(tmp_path, [2, 3], overwrite=True)
    assert stream_path(tmp_path, 3).is_file()
