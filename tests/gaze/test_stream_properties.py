"""Property tests of the gaze-stream reader: any parquet file, well formed or hostile, reads
as a valid stream or stops with a GazedriveError, never another exception or garbage.

The default run draws a few hundred examples per property; the ``slow`` variants draw
10,000 (``pytest -m slow tests/gaze/test_stream_properties.py``).
"""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from gazedrive import constants
from gazedrive.errors import GazedriveError
from gazedrive.gaze.stream import (
    MAX_PIXELS,
    MAX_RATE_HZ,
    MAX_TIME_S,
    SOURCES,
    GazeStream,
    read_stream_file,
    write_stream,
)

FAST = settings(
    max_examples=300,
    deadline=None,
    database=None,  # nothing written into the work tree
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
SLOW = settings(FAST, max_examples=10_000)
HOSTILE_FLOATS = [math.nan, math.inf, -math.inf, 1e30, -1e30, 1e300, 1e39, 5e-324, -0.0]
COLUMN_TYPES = ["float64"] * 40 + ["float32"] * 5 + ["int64"] * 3 + ["bool", "string", "null"]


def mostly(good: st.SearchStrategy, bad: st.SearchStrategy, odds: int = 15) -> st.SearchStrategy:
    """``good`` but for about one draw in ``odds``, which comes from ``bad``."""
    # Hypothesis favours small integers, so the rare branch is the largest one.
    return st.integers(0, odds - 1).flatmap(lambda k: bad if k == odds - 1 else good)


def floats_like(low: float, high: float) -> st.SearchStrategy:
    """Mostly ordinary values in [low, high], now and then a hostile one or a null."""
    return mostly(st.floats(low, high), st.sampled_from([*HOSTILE_FLOATS, None]), odds=25)


def _array(kind: str, values: list) -> pa.Array:
    if kind == "null":
        return pa.nulls(len(values))
    if kind == "string":
        return pa.array([None if v is None else str(v) for v in values], pa.string())
    if kind == "bool":
        return pa.array([None if v is None else bool(v) for v in values], pa.bool_())
    if kind == "int64":
        ints = [None if v is None or not math.isfinite(v) else int(max(-2**62, min(2**62, v)))
                for v in values]  # fmt: skip
        return pa.array(ints, pa.int64())
    with np.errstate(over="ignore"):
        floats = np.array([np.nan if v is None else v for v in values], dtype=kind)
    return pa.array(floats, mask=np.array([v is None for v in values], dtype=bool))


@st.composite
def columns(draw, n: int, name: str) -> pa.Array:
    kind = draw(st.sampled_from(COLUMN_TYPES))
    if name == "valid":
        kind = draw(st.sampled_from(["bool"] * 40 + ["int64", "float64", "string", "null"]))
        values = draw(st.lists(st.sampled_from([True, True, True, False, None]), min_size=n,
                               max_size=n))  # fmt: skip
        return _array(kind, [None if v is None else float(v) for v in values])
    if name == "t":
        # Ordinary steps accumulate; a hostile draw (null, NaN, ±inf, 1e30, ...) is taken as
        # that sample's time itself, and the clock carries on from before it.
        steps = draw(st.lists(mostly(st.floats(0, 0.1), floats_like(-0.01, 0.1), odds=30),
                              min_size=n, max_size=n))  # fmt: skip
        now = draw(st.sampled_from([0.0, 1000.0, 1.7e9, -5.0, 1e12]))  # 1e12 s: out of range
        values = []
        for step in steps:
            if step is None or not math.isfinite(step) or abs(step) > 1:
                values.append(step)
            else:
                now += step
                values.append(now)
        return _array(kind, values)
    return _array(kind, draw(st.lists(floats_like(-20, 120), min_size=n, max_size=n)))


JSON_LEAVES = st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5)
JSON_VALUES = JSON_LEAVES | st.lists(JSON_LEAVES, max_size=3)


@st.composite
def metadata(draw) -> bytes | None:
    if draw(st.integers(0, 39)) == 39:
        return draw(st.sampled_from([None, b"", b"{", b"[1, 2]", b"null", b"\xff\xfe"]))
    meta = {
        "source": draw(mostly(st.sampled_from(SOURCES), st.sampled_from(["webcam", "", 3]))),
        "rate_hz": draw(mostly(st.floats(1, 2000), st.sampled_from(
            [0, -60, math.nan, math.inf, 1e9, "60", None, True]))),
        "markers": draw(mostly(
            st.dictionaries(st.sampled_from(["start", "end", "x"]), st.floats(-10, 2000),
                            max_size=2),
            st.sampled_from([[], "start", None, {"start": "0.5"}, {"start": None},
                             {"start": math.inf}, {"start": 1e20}, {"start": True}]),
        )),
        "note": draw(JSON_VALUES),
    }  # fmt: skip
    for key in ("source", "rate_hz", "markers"):
        if draw(st.integers(0, 39)) == 39:
            del meta[key]
    return json.dumps(meta).encode()


@st.composite
def stream_files(draw) -> tuple[pa.Table, bytes | None]:
    n = draw(st.integers(0, 12))
    names = ["t", "x", "y", "valid"]
    if draw(st.integers(0, 29)) == 29:  # a missing, renamed, doubled or extra column
        i = draw(st.integers(0, 3))
        names = draw(st.sampled_from([
            names[:i] + names[i + 1:], [*names, names[i]], [*names, "extra"],
            [*names[:i], "T", *names[i + 1:]],
        ]))  # fmt: skip
    arrays = [draw(columns(n, name)) for name in names]
    return pa.Table.from_arrays(arrays, names=names), draw(metadata())


def check_stream_file(path: Path) -> None:
    """The property: a valid, bounded stream, or a one-line GazedriveError naming the file."""
    try:
        stream = read_stream_file(path)
    except GazedriveError as exc:
        assert "\n" not in str(exc) and str(path) in str(exc)
        event("refused")
        return
    event("read")
    n = len(stream)
    assert n > 0 and len(stream.x) == len(stream.y) == len(stream.valid) == n
    assert stream.t.dtype == np.float64 and stream.x.dtype == np.float32
    assert np.isfinite(stream.t).all() and (np.abs(stream.t) <= MAX_TIME_S).all()
    assert (np.diff(stream.t) >= 0).all()
    v = stream.valid
    assert np.isfinite(stream.x[v]).all() and np.isfinite(stream.y[v]).all()
    assert (np.abs(stream.x[v]) <= MAX_PIXELS).all() and (np.abs(stream.y[v]) <= MAX_PIXELS).all()
    assert np.isnan(stream.x[~v]).all() and np.isnan(stream.y[~v]).all()
    assert stream.source in SOURCES and 0 < stream.rate_hz <= MAX_RATE_HZ
    assert all(math.isfinite(t) and abs(t) <= MAX_TIME_S for t in stream.markers.values())


@pytest.fixture(scope="module")
def workdir():
    with tempfile.TemporaryDirectory() as folder:
        yield Path(folder)


def _file_property(workdir: Path, table: pa.Table, meta: bytes | None) -> None:
    path = workdir / "gaze" / "ep_000000.parquet"
    path.parent.mkdir(exist_ok=True)
    if meta is not None:
        table = table.replace_schema_metadata({constants.PARQUET_META_KEY: meta})
    pq.write_table(table, path)
    check_stream_file(path)


@FAST
@given(stream_files())
def test_any_stream_file_reads_as_a_valid_stream_or_a_gazedrive_error(workdir, case):
    _file_property(workdir, *case)


@pytest.mark.slow
@SLOW
@given(stream_files())
def test_any_stream_file_reads_as_a_valid_stream_or_a_gazedrive_error_10k(workdir, case):
    _file_property(workdir, *case)


def _damage_property(workdir: Path, case, edits: list[tuple[int, bytes]]) -> None:
    table, meta = case
    path = workdir / "gaze" / "ep_000001.parquet"
    path.parent.mkdir(exist_ok=True)
    if meta is not None:
        table = table.replace_schema_metadata({constants.PARQUET_META_KEY: meta})
    pq.write_table(table, path)
    data = bytearray(path.read_bytes())
    for at, chunk in edits:
        at %= len(data)
        data[at : at + len(chunk)] = chunk
    path.write_bytes(bytes(data))
    check_stream_file(path)


EDITS = st.lists(st.tuples(st.integers(0, 10**6), st.binary(min_size=1, max_size=8)), max_size=4)


@FAST
@given(stream_files(), EDITS)
def test_damaged_stream_files_read_as_valid_streams_or_a_gazedrive_error(workdir, case, edits):
    _damage_property(workdir, case, edits)


@pytest.mark.slow
@SLOW
@given(stream_files(), EDITS)
def test_damaged_stream_files_read_as_valid_streams_or_a_gazedrive_error_10k(workdir, case, edits):
    _damage_property(workdir, case, edits)


SAMPLES = st.integers(1, 30).flatmap(
    lambda n: st.tuples(
        st.lists(st.floats(-1e3, 1e3), min_size=n, max_size=n),
        st.lists(st.one_of(st.floats(-200, 200), st.sampled_from(HOSTILE_FLOATS)), min_size=n,
                 max_size=n),
        st.lists(st.booleans(), min_size=n, max_size=n),
    )
)  # fmt: skip


@FAST
@given(SAMPLES)
def test_written_streams_read_back_the_same_or_are_refused_before_writing(workdir, samples):
    t, x, valid = samples
    root = workdir / "root"
    stream = GazeStream(
        t=np.sort(t), x=x, y=x[::-1], valid=valid, source="synthetic", rate_hz=60.0,
        markers={"start": float(np.min(t))},
    )  # fmt: skip
    try:
        path = write_stream(root, 0, stream)
    except GazedriveError:
        # Refused only for a position that is valid but infinite or beyond the bound.
        far = stream.valid & ~((np.abs(stream.x) <= MAX_PIXELS) & (np.abs(stream.y) <= MAX_PIXELS))
        assert far.any()
        return
    back = read_stream_file(path)
    np.testing.assert_array_equal(back.t, stream.t)
    np.testing.assert_array_equal(back.x, stream.x)
    np.testing.assert_array_equal(back.valid, stream.valid)
