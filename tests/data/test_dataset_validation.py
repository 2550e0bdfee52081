"""Hostile input for the dataset reader, `gazedrive check` and `collect --seed` (issue 12):
every damaged file gives a one-line GazedriveError naming it, never another exception, and
nothing damaged is silently accepted."""

from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fixtures.datasets import copy_dataset
from gazedrive import constants
from gazedrive.cli import main
from gazedrive.data.checks import ACTION_RANGES, ACTION_TOLERANCE
from gazedrive.data.episode import Episode
from gazedrive.data.info import DatasetInfo
from gazedrive.data.reader import DatasetReader
from gazedrive.data.writer import DatasetWriter
from gazedrive.errors import GazedriveError
from gazedrive.sim import collect as collect_module
from gazedrive.sim.collect import CollectConfig, collect


@pytest.fixture
def ds(tiny_dataset, tmp_path) -> Path:
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    return root


def data_file(root: Path, i: int = 0) -> Path:
    return root / constants.DATA_DIR / f"ep_{i:06d}.parquet"


def frames_file(root: Path, i: int = 0) -> Path:
    return root / constants.FRAMES_DIR / f"ep_{i:06d}.npz"


def rewrite_column(root: Path, column: str, values, i: int = 0) -> None:
    path = data_file(root, i)
    table = pq.read_table(path)
    meta = table.schema.metadata
    position = table.column_names.index(column)
    table = table.set_column(position, column, pa.array(values))
    pq.write_table(table.replace_schema_metadata(meta), path)


def rewrite_frames(root: Path, frames: np.ndarray, i: int = 0) -> None:
    path = frames_file(root, i)
    with np.load(path) as npz:
        track = npz["track"]
    np.savez_compressed(path, frames=frames, track=track)


def one_line_error(call, *patterns: str) -> str:
    with pytest.raises(GazedriveError) as info:
        call()
    message = str(info.value)
    assert "\n" not in message
    for pattern in patterns:
        assert pattern in message, message
    return message


# ---------------------------------------------------------------- info.json


def test_info_json_as_a_list_or_latin1_is_refused(ds):
    info = ds / constants.META_DIR / constants.INFO_FILE
    info.write_text("[1, 2, 3]")
    one_line_error(lambda: DatasetReader(ds), "info.json", "JSON object", "list")
    info.write_bytes('{"env_id": "Café"}'.encode("latin-1"))
    one_line_error(lambda: DatasetReader(ds), "info.json", "cannot read")
    info.write_text("{not json")
    one_line_error(lambda: DatasetReader(ds), "info.json", "invalid JSON")


@pytest.mark.parametrize(
    "shape", [[96, 96], [96, 96, 4], [96, -1, 3], "96x96x3", [96.0, 96, 3], [True, 96, 3]]
)
def test_bad_frame_shape_in_info_json_is_refused(ds, shape):
    info = ds / constants.META_DIR / constants.INFO_FILE
    content = json.loads(info.read_text())
    content["frame_shape"] = shape
    info.write_text(json.dumps(content))
    one_line_error(lambda: DatasetReader(ds), "info.json", "frame_shape")


# ---------------------------------------------------------------- episodes.parquet


def test_corrupt_index_is_computed_in_memory_and_never_written(ds):
    index = ds / constants.META_DIR / constants.EPISODES_FILE
    index.write_bytes(b"PAR1 definitely not parquet")
    reader = DatasetReader(ds)
    assert reader.episode_indices() == [0, 1, 2, 3, 4]
    assert reader.episode_indices(constants.SPLIT_TEST) == [4]
    assert index.read_bytes() == b"PAR1 definitely not parquet"  # read-only: not repaired
    one_line_error(reader.read_index, "episodes.parquet", "corrupt episode index")


def test_reader_never_writes(ds):
    (ds / constants.META_DIR / constants.EPISODES_FILE).unlink()

    def snapshot():
        return {
            str(p.relative_to(ds)): (p.stat().st_mtime_ns, p.stat().st_size) for p in ds.rglob("*")
        }

    before = snapshot()
    reader = DatasetReader(ds)
    eps = reader.episodes
    assert list(eps[constants.EPISODE_INDEX]) == [0, 1, 2, 3, 4]
    assert list(eps["split"]) == ["train"] * 4 + ["test"]
    for i in reader.episode_indices():
        reader.load_episode(i)
        reader.load_track(i)
    assert sum(1 for _ in reader.iter_frames(0)) == 150
    assert snapshot() == before
    assert not (ds / constants.META_DIR / constants.EPISODES_FILE).exists()


# ---------------------------------------------------------------- data parquet


def test_corrupt_data_parquet_bytes(ds):
    path = data_file(ds, 1)
    raw = bytearray(path.read_bytes())
    raw[4:40] = b"\xff" * 36
    path.write_bytes(bytes(raw))
    reader = DatasetReader(ds)
    one_line_error(lambda: reader.load_table(1), "ep_000001.parquet")
    path.write_bytes(b"PAR1garbagePAR1")
    one_line_error(lambda: reader.load_meta(1), "ep_000001.parquet")
    one_line_error(lambda: reader.load_episode(1), "ep_000001.parquet")


@pytest.mark.parametrize("column", ["steer", "gas", "brake"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_actions_are_refused(ds, column, bad):
    values = pq.read_table(data_file(ds)).column(column).to_numpy().copy()
    values[7] = bad
    rewrite_column(ds, column, values)
    one_line_error(
        lambda: DatasetReader(ds).load_table(0), "ep_000000.parquet", repr(column), "row 7"
    )


@pytest.mark.parametrize(
    ("column", "bad"), [("steer", 1.5), ("steer", -1.01), ("gas", -0.2), ("brake", 3.0)]
)
def test_actions_out_of_range_are_refused(ds, column, bad):
    values = pq.read_table(data_file(ds)).column(column).to_numpy().copy()
    values[3] = bad
    rewrite_column(ds, column, values)
    one_line_error(lambda: DatasetReader(ds).load_table(0), repr(column), "row 3", "expected")


def test_actions_within_the_tolerance_are_accepted(ds):
    values = pq.read_table(data_file(ds)).column("steer").to_numpy().copy()
    values[3] = 1.0 + ACTION_TOLERANCE / 2
    rewrite_column(ds, "steer", values)
    assert len(DatasetReader(ds).load_table(0)) == 150


def test_non_numeric_action_column_is_refused(ds):
    rewrite_column(ds, "gas", ["x"] * 150)
    one_line_error(lambda: DatasetReader(ds).load_table(0), "'gas'", "expected numbers")


@pytest.mark.parametrize(
    ("bad", "said"),
    [("bool", "is bool; expected float32"), ("negative", "row 5 is -1.0"), ("nan", "row 5 is nan")],
)
def test_a_bad_speed_column_is_refused(ds, bad, said):
    # Found by the damage property test: a speed column of booleans read as 0/1 speeds.
    speed = pq.read_table(data_file(ds)).column(constants.SPEED).to_numpy().copy()
    if bad == "bool":
        values = speed > 10
    else:
        speed[5] = -1.0 if bad == "negative" else np.nan
        values = speed
    rewrite_column(ds, constants.SPEED, values)
    one_line_error(lambda: DatasetReader(ds).load_table(0), repr(constants.SPEED), said)


@pytest.mark.parametrize("bad", ["nan", "decreasing", "inf"])
def test_bad_timestamps_are_refused(ds, bad):
    t = np.arange(150) / 50.0
    if bad == "nan":
        t[10] = np.nan
    elif bad == "inf":
        t[-1] = np.inf
    else:
        t[20] = t[18]
    rewrite_column(ds, constants.TIMESTAMP, t)
    message = one_line_error(lambda: DatasetReader(ds).load_episode(0), "ep_000000.parquet")
    assert "timestamp" in message and ("decreases" in message or "finite" in message)


def test_metadata_naming_another_episode_is_refused(ds):
    path = data_file(ds, 2)
    table = pq.read_table(path)
    meta = json.loads(table.schema.metadata[constants.PARQUET_META_KEY])
    meta[constants.EPISODE_INDEX] = 3
    pq.write_table(
        table.replace_schema_metadata({constants.PARQUET_META_KEY: json.dumps(meta)}), path
    )
    one_line_error(lambda: DatasetReader(ds).load_meta(2), "ep_000002.parquet", "episode_index")


def test_damaged_pandas_metadata_is_refused(ds):
    # Found by the property test: a flipped byte in "numpy_type" made to_pandas raise KeyError.
    path = ds / constants.META_DIR / constants.EPISODES_FILE
    table = pq.read_table(path)
    meta = dict(table.schema.metadata)
    meta[b"pandas"] = meta[b"pandas"].replace(b"numpy_type", b"numpy_txpe")
    pq.write_table(table.replace_schema_metadata(meta), path)
    reader = DatasetReader(ds)
    one_line_error(reader.read_index, "episodes.parquet", "corrupt")
    assert reader.episode_indices() == [0, 1, 2, 3, 4]  # computed from the episodes


# ---------------------------------------------------------------- frames npz


def test_truncated_npz_is_refused(ds):
    path = frames_file(ds)
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    one_line_error(lambda: DatasetReader(ds).load_frames(0), "ep_000000.npz", "corrupt frames")


def test_corrupted_deflate_stream_is_refused(ds):
    # Damage the compressed bytes of the frames member (zlib.error used to escape).
    path = frames_file(ds)
    with zipfile.ZipFile(path) as z:
        info = z.getinfo("frames.npy")
    raw = bytearray(path.read_bytes())
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 64
    raw[start : start + 200] = os.urandom(200)
    path.write_bytes(bytes(raw))
    one_line_error(lambda: DatasetReader(ds).load_frames(0), "ep_000000.npz", "corrupt frames")


@pytest.mark.parametrize("dtype", [np.float32, np.int16, np.bool_])
def test_frames_of_another_dtype_are_refused(ds, dtype):
    frames = DatasetReader(ds).load_frames(0)
    rewrite_frames(ds, frames.astype(dtype))
    one_line_error(lambda: DatasetReader(ds).load_frames(0), "ep_000000.npz", "'frames'", "uint8")


@pytest.mark.parametrize(
    "shape", [(150, 96, 96, 4), (150, 96, 96, 1), (150, 64, 96, 3), (150, 96, 96)]
)
def test_frames_of_another_shape_are_refused(ds, shape):
    rewrite_frames(ds, np.zeros(shape, np.uint8))
    one_line_error(lambda: DatasetReader(ds).load_episode(0), "ep_000000.npz", "'frames'")


def test_frame_count_must_match_the_table(ds):
    frames = DatasetReader(ds).load_frames(0)
    rewrite_frames(ds, frames[:-1])
    one_line_error(lambda: DatasetReader(ds).load_episode(0), "149 frames", "150 rows")


def test_npy_in_place_of_npz_is_refused(ds):
    path = frames_file(ds)
    with open(path, "wb") as f:
        np.save(f, np.zeros((2, 2)))
    one_line_error(lambda: DatasetReader(ds).load_frames(0), "ep_000000.npz")


# ---------------------------------------------------------------- gazedrive check


def test_check_clean_dataset_exits_0(ds, capsys):
    assert main(["check", str(ds)]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out == [f"{ds}: checked 5 episode(s): no problems"]


def test_check_damaged_dataset_names_each_file(ds, capsys):
    path = frames_file(ds, 1)
    path.write_bytes(path.read_bytes()[:1000])
    values = pq.read_table(data_file(ds, 3)).column("brake").to_numpy().copy()
    values[5] = np.nan
    rewrite_column(ds, "brake", values, i=3)
    (ds / constants.META_DIR / constants.EPISODES_FILE).write_bytes(b"junk")
    assert main(["check", str(ds)]) == 2
    lines = capsys.readouterr().out.strip().splitlines()
    assert any(str(path) in line for line in lines)
    assert any(str(data_file(ds, 3)) in line and "'brake'" in line for line in lines)
    assert any("episodes.parquet" in line for line in lines)
    assert lines[-1] == f"{ds}: checked 5 episode(s): {len(lines) - 1} problems"


def test_check_reports_a_stale_index_and_bad_info(ds, capsys):
    shutil.copy(data_file(ds, 0), data_file(ds, 7))  # its metadata says episode 0
    assert main(["check", str(ds)]) == 2
    out = capsys.readouterr().out
    assert "ep_000007.parquet" in out
    (ds / constants.META_DIR / constants.INFO_FILE).write_text("[]")
    assert main(["check", str(ds)]) == 2
    lines = capsys.readouterr().out.strip().splitlines()
    assert "info.json" in lines[0] and len(lines) == 2


def test_check_gaze_sync_salmaps(tiny_dataset, tmp_path, capsys):
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    for i in (1, 2, 3, 4):  # one episode keeps the test quick
        data_file(root, i).unlink()
        frames_file(root, i).unlink()
    (root / constants.META_DIR / constants.EPISODES_FILE).unlink()
    assert main(["check", str(root), "--gaze"]) == 2  # none yet: asked for, so a problem
    assert "no gaze streams" in capsys.readouterr().out
    assert main(["gaze", "synth", str(root), "--no-progress"]) == 0
    assert main(["sync", str(root), "--no-progress"]) == 0
    assert main(["salmaps", str(root), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["check", str(root), "--gaze", "--sync", "--salmaps"]) == 2
    assert "episodes.parquet: missing" in capsys.readouterr().out  # the only problem
    from gazedrive.data.writer import rebuild_index

    rebuild_index(root)
    assert main(["check", str(root), "--gaze", "--sync", "--salmaps"]) == 0
    capsys.readouterr()
    maps = next((root / constants.SALMAPS_DIR).glob("*/ep_000000.npz"))
    with zipfile.ZipFile(maps) as z:
        member = z.getinfo("maps.npy")
    raw = bytearray(maps.read_bytes())  # damage the compressed maps (zlib.error inside)
    start = member.header_offset + 30 + len(member.filename) + len(member.extra) + 64
    raw[start : start + 100] = os.urandom(100)
    maps.write_bytes(bytes(raw))
    sync = next((root / constants.SYNC_DIR).glob("*/ep_000000.parquet"))
    sync.write_bytes(b"broken")
    gaze = root / constants.GAZE_DIR / "ep_000000.parquet"
    gaze.write_bytes(gaze.read_bytes()[:-30])
    assert main(["check", str(root), "--gaze", "--sync", "--salmaps"]) == 2
    out = capsys.readouterr().out
    for path in (maps, sync, gaze):
        assert str(path) in out


# ---------------------------------------------------------------- collect --seed


@pytest.mark.parametrize(
    ("seed", "episodes"), [(-1, 1), (-(2**40), 3), (2**31, 1), (214748, 3649), (10**30, 2)]
)
def test_collect_seed_out_of_range_leaves_nothing(tmp_path, capsys, seed, episodes):
    out = tmp_path / "out"
    args = ["collect", "--out", str(out), "--seed", str(seed), "--episodes", str(episodes)]
    assert main([*args, "--max-steps", "5", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "seed" in err[0]
    assert not out.exists()
    with pytest.raises(ValueError, match="seed"):
        CollectConfig(seed=seed, episodes=episodes)


def test_largest_seed_is_accepted():
    CollectConfig(seed=214748, episodes=3648)  # last track seed 2**31 - 1
    CollectConfig(seed=0, episodes=1)
    with pytest.raises(ValueError, match="whole number"):
        CollectConfig(seed=1.5)


@pytest.mark.parametrize("existing", [False, True])
def test_collect_failing_before_an_episode_leaves_nothing(tmp_path, monkeypatch, existing):
    def broken(config, episode):
        raise GazedriveError("simulated failure before the first frame")

    monkeypatch.setattr(collect_module, "record_episode", broken)
    out = tmp_path / "out"
    if existing:
        out.mkdir()  # an empty folder stays, empty
    with pytest.raises(GazedriveError, match="simulated"):
        collect(CollectConfig(episodes=2, max_steps=5), out, progress=False)
    assert out.exists() == existing
    if existing:
        assert list(out.iterdir()) == []


# ---------------------------------------------------------------- property-based


def _small_dataset(root: Path) -> None:
    rng = np.random.default_rng(0)
    n = 6
    table = pd.DataFrame(
        {
            constants.FRAME_INDEX: np.arange(n, dtype=np.int32),
            constants.TIMESTAMP: np.arange(n) / 50.0,
            "steer": rng.uniform(-1, 1, n).astype(np.float32),
            "gas": rng.uniform(0, 1, n).astype(np.float32),
            "brake": rng.uniform(0, 1, n).astype(np.float32),
        }
    )
    frames = rng.integers(0, 256, size=(n, 8, 8, 3), dtype=np.uint8)
    ep = Episode(frames, table, rng.normal(size=(5, 4)), {"seed": 0, "return": 1.0})
    info = DatasetInfo("test", 50.0, (8, 8, 3), "hood", {"kind": "hood"}, 0)
    writer = DatasetWriter(root, info)
    writer.write_episode(0, ep)
    writer.rebuild_index()


@pytest.fixture(scope="module")
def template(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("prop") / "ds"
    _small_dataset(root)
    return root


_FILES = [
    f"{constants.DATA_DIR}/ep_000000.parquet",
    f"{constants.FRAMES_DIR}/ep_000000.npz",
    f"{constants.META_DIR}/{constants.INFO_FILE}",
    f"{constants.META_DIR}/{constants.EPISODES_FILE}",
]

_byte_mutation = st.tuples(
    st.sampled_from(["flip", "truncate", "overwrite", "insert", "zero"]),
    st.floats(0, 1),  # where, as a fraction of the file
    st.binary(min_size=1, max_size=16),
)


def _mutate(raw: bytes, mutation) -> bytes:
    kind, where, junk = mutation
    pos = min(int(where * len(raw)), max(len(raw) - 1, 0))
    if kind == "flip" and raw:
        return raw[:pos] + bytes([raw[pos] ^ (junk[0] or 1)]) + raw[pos + 1 :]
    if kind == "truncate":
        return raw[:pos]
    if kind == "overwrite":
        return raw[:pos] + junk + raw[pos + len(junk) :]
    if kind == "insert":
        return raw[:pos] + junk + raw[pos:]
    return raw[:pos] + b"\x00" * len(junk) + raw[pos + len(junk) :]


def _read_everything(root: Path) -> None:
    """Read like a consumer; assert that whatever reads fine satisfies the format."""
    reader = DatasetReader(root)
    for i in reader.episode_indices():
        ep = reader.load_episode(i)
        assert ep.frames.dtype == np.uint8 and ep.frames.shape[1:] == (8, 8, 3)
        assert len(ep.frames) == len(ep.table)
        t = ep.timestamps
        assert np.isfinite(t).all() and (np.diff(t) >= 0).all()
        actions = ep.actions.astype(np.float64)
        assert np.isfinite(actions).all()
        for j, name in enumerate(constants.ACTION_COLUMNS):
            low, high = ACTION_RANGES[name]
            assert (actions[:, j] >= low - ACTION_TOLERANCE).all()
            assert (actions[:, j] <= high + ACTION_TOLERANCE).all()
        assert ep.track.shape[1] == 4 and np.isfinite(ep.track).all()


def _check_mutations(template: Path, mutations) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "ds"
        shutil.copytree(template, root)
        for index, mutation in mutations:
            path = root / _FILES[index]
            path.write_bytes(_mutate(path.read_bytes(), mutation))
        try:
            _read_everything(root)
        except GazedriveError as exc:
            assert "\n" not in str(exc) and str(root) in str(exc)


_mutations = st.lists(
    st.tuples(st.integers(0, len(_FILES) - 1), _byte_mutation), min_size=1, max_size=3
)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_mutations)
def test_random_mutations_read_fine_or_raise_gazedrive_error(template, mutations):
    _check_mutations(template, mutations)


@pytest.mark.slow
@settings(max_examples=10_000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_mutations)
def test_random_mutations_many(template, mutations):
    _check_mutations(template, mutations)


_values = st.floats(allow_nan=True, allow_infinity=True, width=32)


@settings(max_examples=150, deadline=None)
@given(
    column=st.sampled_from([constants.TIMESTAMP, *constants.ACTION_COLUMNS]),
    values=st.lists(_values, min_size=6, max_size=6),
    dtype=st.sampled_from([np.uint8, np.int16, np.float32, np.float64, np.bool_]),
    shape=st.sampled_from([(6, 8, 8, 3), (6, 8, 8, 4), (6, 8, 8), (6, 9, 8, 3), (5, 8, 8, 3)]),
    which=st.sampled_from(["table", "frames"]),
)
def test_random_values_and_frames_read_fine_or_raise_gazedrive_error(
    template, column, values, dtype, shape, which
):
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "ds"
        shutil.copytree(template, root)
        if which == "table":
            rewrite_column(root, column, np.asarray(values, np.float32))
        else:
            rewrite_frames(root, np.ones(shape, dtype))
        try:
            _read_everything(root)
        except GazedriveError as exc:
            assert "\n" not in str(exc) and str(root) in str(exc)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_mutations)
def test_check_verb_on_random_mutations_never_raises(template, mutations):
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "ds"
        shutil.copytree(template, root)
        for index, mutation in mutations:
            path = root / _FILES[index]
            path.write_bytes(_mutate(path.read_bytes(), mutation))
        with contextlib.redirect_stdout(io.StringIO()) as out:
            code = main(["check", str(root)])
        lines = out.getvalue().strip().splitlines()
        assert code in (0, 2) and lines[-1].startswith(f"{root}: checked")
        assert (code == 2) == (len(lines) > 1)


@pytest.mark.slow
@settings(max_examples=3_000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_mutations)
def test_check_verb_on_many_random_mutations(template, mutations):
    test_check_verb_on_random_mutations_never_raises.hypothesis.inner_test(template, mutations)
