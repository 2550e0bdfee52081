"""A real dataset damaged at random (issue 26, item 8): `check`, `sync`, `salmaps` and
training's loader each either refuse it in one line (check: one line per problem) or give
exactly the undamaged dataset's result, and write nothing outside their own output folder.

The dataset is recorded once per module with the real simulator (2 short episodes, with
synthetic gaze, sync and maps); every example damages a copy of it: truncation of any file,
bit flips in a frames archive (zip's CRC-32 makes them detectable; a flipped digit in a JSON
file or a value in a parquet page without page checksums is a valid file with other data,
which no reader can tell from the real one), a file missing, an array or column of the
wrong dtype, or wrong metadata (info.json, a stage's config.json, a parquet's own metadata).
The default run tries a few dozen examples; ``-m slow`` tries 10,000
(``GAZEDRIVE_DAMAGE_EXAMPLES`` sets another count).
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from fixtures.datasets import make_dataset
from gazedrive.cli import main
from gazedrive.data.datasets import load_driving
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError

VERBS = ("check", "sync", "salmaps", "loader")
OUTPUT = {"check": None, "sync": "sync", "salmaps": "salmaps", "loader": None}
# What each verb's copy of the dataset holds before it runs: its inputs, not its output.
DROPPED = {"check": (), "sync": ("sync", "salmaps"), "salmaps": ("salmaps",), "loader": ()}
CHECK = ["--gaze", "--sync", "--salmaps"]
KINDS = ("truncate", "flip", "missing", "dtype", "metadata")
WRONG_VALUES = ("text", -1, 0, None, [], {}, 1e308, True)


@pytest.fixture(scope="module")
def pristine(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("damage") / "ds"
    make_dataset(root, episodes=2, max_steps=25)
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        for argv in (["gaze", "synth"], ["sync"], ["salmaps"]):
            assert main([*argv, str(root), "--no-progress"]) == 0
    return root


@pytest.fixture(scope="module")
def expected(pristine) -> dict:
    """Each verb's result on an undamaged copy."""
    results = {}
    with tempfile.TemporaryDirectory() as tmp:
        for verb in VERBS:
            outcome, results[verb] = run_verb(verb, prepare(pristine, Path(tmp) / verb, verb))
            assert outcome == "done", results[verb]
    return results


def prepare(pristine: Path, root: Path, verb: str) -> Path:
    shutil.copytree(
        pristine,
        root,
        ignore=lambda d, names: (
            [] if Path(d) != pristine else [n for n in names if n in DROPPED[verb]]
        ),
    )
    return root


def run_verb(verb: str, root: Path) -> tuple[str, object]:
    """("refused", message) or ("done", result): the result in a form compared exactly."""
    if verb == "loader":
        try:
            reader = DatasetReader(root)
            data = load_driving(reader, reader.episode_indices())
        except GazedriveError as exc:
            return "refused", str(exc)
        return "done", {k: v.clone() for k, v in data.items()}
    out, err = io.StringIO(), io.StringIO()
    argv = [verb, str(root), *(CHECK if verb == "check" else ["--no-progress"])]
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    assert "Traceback" not in err.getvalue()
    if code != 0:
        if verb == "check":  # one problem per line, `FILE: what`, then the summary
            lines = out.getvalue().strip().splitlines()
            assert code == 2 and len(lines) >= 2, out.getvalue()
            assert all(line.startswith(str(root)) and ": " in line for line in lines[:-1]), lines
            return "refused", lines[0]
        lines = err.getvalue().strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"gazedrive {verb}: error: "), lines
        return "refused", lines[0]
    if verb == "check":
        return "done", out.getvalue().replace(str(root), "<root>")
    return "done", tree(root / OUTPUT[verb])


def tree(folder: Path, skip: str | None = None) -> dict[str, str]:
    """{path: sha256} of every file under ``folder`` (``skip``: a top-level folder left out)."""
    found = {}
    for path in sorted(folder.rglob("*")):
        rel = path.relative_to(folder)
        if path.is_file() and not (skip and rel.parts[0] == skip):
            found[str(rel)] = hashlib.sha256(path.read_bytes()).hexdigest()
    return found


def same(verb: str, ours: object, theirs: object) -> bool:
    if verb == "loader":
        return ours.keys() == theirs.keys() and all(torch.equal(ours[k], theirs[k]) for k in ours)
    return ours == theirs


# --- the damage ------------------------------------------------------------------------------


def _rewrite_npz(path: Path, draw) -> None:
    with np.load(path) as npz:
        arrays = {k: npz[k] for k in npz.files}
    key = draw(st.sampled_from(sorted(arrays)))
    wrong = [
        t
        for t in ("float32", "float16", "int16", "uint16", "int64", "bool")
        if np.dtype(t) != arrays[key].dtype
    ]
    arrays[key] = arrays[key].astype(draw(st.sampled_from(wrong)))
    np.savez_compressed(path, **arrays)


def _rewrite_parquet_column(path: Path, draw) -> None:
    table = pq.read_table(path)
    name = draw(st.sampled_from(table.column_names))
    column = table[name]
    # Types no reader may take for the column; a float column cast to int (truncated values)
    # is refused by the dataset reader but a valid gaze stream (importers may write integer
    # times), so a numeric-to-numeric cast is no detectable damage.
    kinds = (
        [pa.string(), pa.bool_()]
        if pa.types.is_floating(table[name].type) or pa.types.is_integer(table[name].type)
        else [pa.string(), pa.float64()]
    )
    kind = draw(st.sampled_from([k for k in kinds if k != column.type]))
    try:
        cast = column.cast(kind, safe=False)
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        cast = pa.array([str(v) for v in column.to_pylist()]) if kind != pa.string() else None
        if cast is None:
            return
    index = table.column_names.index(name)
    pq.write_table(table.set_column(index, name, cast), path)


def _wrong_json(value: object, draw) -> object:
    """``value`` (a JSON object) with one field, at any depth, wrong or gone."""
    if not isinstance(value, dict) or not value:
        return draw(st.sampled_from(WRONG_VALUES))
    key = draw(st.sampled_from(sorted(value)))
    changed = dict(value)
    if draw(st.booleans()) and isinstance(value[key], dict) and value[key]:
        changed[key] = _wrong_json(value[key], draw)
    elif draw(st.booleans()):
        del changed[key]
    else:
        changed[key] = draw(st.sampled_from(WRONG_VALUES))
    return changed


def _wrong_metadata(path: Path, draw) -> None:
    if path.suffix == ".json":
        path.write_text(json.dumps(_wrong_json(json.loads(path.read_text()), draw)))
        return
    table = pq.read_table(path)
    meta = dict(table.schema.metadata or {})
    ours = [k for k in meta if k != b"pandas"]
    if not ours:
        return
    key = draw(st.sampled_from(ours))
    meta[key] = json.dumps(_wrong_json(json.loads(meta[key]), draw)).encode()
    pq.write_table(table.replace_schema_metadata(meta), path)


def damage(root: Path, draw) -> tuple[str, Path]:
    """Damage one file of ``root`` at random; the kind of damage and the file."""
    files = sorted(p for p in root.rglob("*") if p.is_file() and p.suffix != ".png")
    path = draw(st.sampled_from(files))
    kinds = ["truncate", "missing"]
    if path.suffix == ".npz":
        kinds += ["flip", "dtype"]
    if path.suffix == ".parquet":
        kinds += ["dtype", "metadata"]
    if path.suffix == ".json":
        kinds += ["metadata"]
    kind = draw(st.sampled_from(kinds))
    data = path.read_bytes()
    if kind == "truncate":
        path.write_bytes(data[: draw(st.integers(0, max(0, len(data) - 1)))])
    elif kind == "missing":
        path.unlink()
    elif kind == "flip":
        flipped = bytearray(data)
        for _ in range(draw(st.integers(1, 3))):
            bit = draw(st.integers(0, 8 * len(data) - 1))
            flipped[bit // 8] ^= 1 << (bit % 8)
        path.write_bytes(bytes(flipped))
    elif kind == "dtype":
        (_rewrite_npz if path.suffix == ".npz" else _rewrite_parquet_column)(path, draw)
    else:
        _wrong_metadata(path, draw)
    event(f"{kind} {path.suffix}")
    return kind, path.relative_to(root)


def optional_stream(verb: str, kind: str, rel: Path) -> bool:
    """An episode's gaze stream (sync's input) or sync points (salmaps') gone: by design the
    verb does the episodes that have them, so its result is the undamaged one without it."""
    parts = rel.parts
    return (kind == "missing" and rel.name.startswith("ep_")) and (
        (verb == "sync" and parts[0] == "gaze") or (verb == "salmaps" and parts[0] == "sync")
    )


def episode_files(result: dict[str, str], but: str = "") -> dict[str, str]:
    """The per-episode files of an output tree (hash folder / ep_NNNNNN.*), less ``but``'s."""
    return {
        k: v for k, v in result.items() if Path(k).name.startswith("ep_") and not (but and but in k)
    }


# --- the property ----------------------------------------------------------------------------


def _check_damaged(pristine: Path, expected: dict, data) -> None:
    verb = data.draw(st.sampled_from(VERBS), label="verb")
    with tempfile.TemporaryDirectory() as tmp:
        root = prepare(pristine, Path(tmp) / "ds", verb)
        kind, rel = damage(root, data.draw)
        before = tree(root, skip=OUTPUT[verb])
        outcome, result = run_verb(verb, root)
        event(f"{verb} {outcome}")
        assert tree(root, skip=OUTPUT[verb]) == before, f"{verb} wrote outside its output"
        if outcome == "done" and optional_stream(verb, kind, rel):
            gone = rel.stem  # ep_NNNNNN
            assert episode_files(result) == episode_files(expected[verb], but=gone)
        elif outcome == "done":
            differ = (
                []
                if verb == "loader" or isinstance(result, str)
                else sorted(
                    k
                    for k in set(result) | set(expected[verb])
                    if result.get(k) != expected[verb].get(k)
                )
            )
            assert same(verb, result, expected[verb]), (
                f"{verb}: another result after {kind} {rel}: {differ or result}"
            )


EXAMPLES = int(os.environ.get("GAZEDRIVE_DAMAGE_EXAMPLES", "10000"))
QUICK = settings(
    max_examples=25,
    deadline=None,
    derandomize=True,  # the default run tries the same examples every time
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@QUICK
@given(data=st.data())
def test_damaged_dataset_is_refused_in_one_line_or_read_as_the_undamaged_one(
    pristine, expected, data
):
    _check_damaged(pristine, expected, data)


@pytest.mark.slow
@pytest.mark.timeout(6 * 3600)  # 10,000 examples at ~0.2-0.5 s each: past the suite's 600 s
@settings(QUICK, max_examples=EXAMPLES, derandomize=False)
@given(data=st.data())
def test_damaged_dataset_property_at_length(pristine, expected, data):
    _check_damaged(pristine, expected, data)
