"""The raw gaze stream file: round trip, validation, and no file on bad input."""

from __future__ import annotations

import json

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


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"x": [1.5, 2.0, 1e30], "valid": [True, True, True]}, r"sample 2 lies at \(1e\+30, 4\)"),
        ({"x": [np.inf, 2.0, 3.0]}, r"sample 0 lies at \(inf, 2\), outside ±1e\+06"),
        ({"y": [2.0, -2e6, 4.0], "x": [1.0, 1.0, 1.0]}, r"sample 1 lies at \(1, -2e\+06\)"),
        ({"t": [10.0, 10.5, 1e12]}, r"sample time 1e\+12 s is outside ±1e\+11 s"),
        ({"rate_hz": 1e9}, "rate_hz must be a positive number up to 100000"),
        ({"markers": {"start": 1e20}}, r"marker 'start' has no finite time within ±1e\+11 s"),
    ],
)
def test_garbage_positions_and_times_are_refused_not_made_invalid(tmp_path, change, message):
    # A huge or infinite position flagged valid is garbage, not a blink: refused, not hidden.
    with pytest.raises(GazedriveError, match=message):
        write_stream(tmp_path, 0, _stream(**change))
    assert not list(tmp_path.rglob("*.parquet"))


def _hand_made(tmp_path, columns: dict, meta: dict | bytes | None = None, names=None):
    path = tmp_path / "gaze" / "ep_000005.parquet"
    path.parent.mkdir(exist_ok=True)
    table = pa.Table.from_arrays(list(columns.values()), names=names or list(columns))
    if meta is not None:
        raw = meta if isinstance(meta, bytes) else json.dumps(meta).encode()
        table = table.replace_schema_metadata({b"gazedrive": raw})
    pq.write_table(table, path)
    return path


GOOD = {
    "t": pa.array([0.0, 0.5]),
    "x": pa.array([1.0, 2.0], pa.float32()),
    "y": pa.array([1.0, 2.0], pa.float32()),
    "valid": pa.array([True, None]),
}
META = {"source": "tobii", "rate_hz": 60, "markers": {"start": 0.25}}


@pytest.mark.parametrize(
    ("columns", "meta", "message"),
    [
        ({**GOOD, "t": pa.array(["0", "1"])}, META, r"column 't' is string; expected numbers"),
        ({**GOOD, "valid": pa.array([0.5, 1.0])}, META, r"column 'valid' is double"),
        (GOOD, {**META, "rate_hz": "60"}, r"metadata 'rate_hz' is '60'; expected a number"),
        (GOOD, {**META, "rate_hz": None}, r"metadata 'rate_hz' is None"),
        (GOOD, {**META, "markers": ["start"]}, r"metadata 'markers' is \['start'\]"),
        (GOOD, {**META, "markers": {"start": "x"}}, r"metadata 'markers.start' is 'x'"),
        (GOOD, [1, 2], r"metadata 'gazedrive' is not a JSON object"),
        (GOOD, b"{", r"not a readable gazedrive gaze stream \(Expecting"),
        (GOOD, None, r"not a readable gazedrive gaze stream \(no 'gazedrive' metadata\)"),
    ],
)
def test_hand_made_files_of_the_wrong_shape_are_refused_in_one_line(
    tmp_path, columns, meta, message
):
    path = _hand_made(tmp_path, columns, meta)
    with pytest.raises(GazedriveError, match=message) as info:
        read_stream_file(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_hand_made_files_with_nulls_ints_and_a_doubled_column(tmp_path):
    # A null validity flag is not valid; integer columns are numbers (even beyond 2**53).
    back = read_stream_file(_hand_made(tmp_path, GOOD, META))
    np.testing.assert_array_equal(back.valid, [True, False])
    ints = {**GOOD, "t": pa.array([0, 2**60]), "valid": pa.array([1, 0])}
    with pytest.raises(GazedriveError, match=r"sample time 1\.15292e\+18 s is outside"):
        read_stream_file(_hand_made(tmp_path, ints, META))
    doubled = [*GOOD.values(), GOOD["t"]]
    path = _hand_made(tmp_path, dict(enumerate(doubled)), META, names=[*GOOD, "t"])
    with pytest.raises(GazedriveError, match="not a readable gazedrive gaze stream") as info:
        read_stream_file(path)
    assert "\n" not in str(info.value)
