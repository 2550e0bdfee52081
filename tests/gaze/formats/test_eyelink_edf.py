"""EyeLink EDF import, on the three real recordings eyelinkio's wheel ships (tests/data).

No ASC of these recordings can be made here (edf2asc is SR Research's, not installed), so the
EDF path is checked against eyelinkio's own reader, ``eyelinkio.read_edf``, on the same
file: its sample arrays (gaze x, y per eye, NaN where missing), its messages, blink counts,
rate, eye and screen size. Its times are sample index / rate over all recordings joined, so
within one recording our tracker-clock times minus the first must equal its times minus
theirs; the first and last tracker times are the RECORDING_INFO times the EDF library
reports (what edf2asc writes as START and the last sample line).
"""

from __future__ import annotations

import importlib.resources
import importlib.util
import warnings
from pathlib import Path

import numpy as np
import pytest

from fixtures.datasets import copy_dataset
from gazedrive.cli import main
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.gaze.formats.eyelink import EyeLinkImportConfig, read_edf, read_eyelink
from gazedrive.gaze.formats.eyelink import edf as edf_module
from gazedrive.gaze.formats.screen import looks_like, to_stream
from gazedrive.gaze.stream import read_stream
from gazedrive.gaze.sync.dataset import SyncConfig, load_sync

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("eyelinkio") is None,
    reason="eyelinkio is not installed (pip install 'gazedrive[eyelink]')",
)
RECT = (0.0, 0.0, 1920.0, 1080.0)


def data(name: str) -> Path:
    return Path(str(importlib.resources.files("eyelinkio") / "tests" / "data" / name))


@pytest.fixture(scope="module")
def recordings():
    """(file, eye) → our recordings; each read is a child process, so read each once."""
    cache: dict = {}

    def get(name: str, eye: str = "mean"):
        if (name, eye) not in cache:
            cache[name, eye] = read_edf(data(name), EyeLinkImportConfig(eye=eye))
        return cache[name, eye]

    return get


@pytest.fixture(scope="module")
def theirs():
    import eyelinkio

    cache: dict = {}

    def get(name: str):
        if name not in cache:
            cache[name] = eyelinkio.read_edf(data(name))
        return cache[name]

    return get


@pytest.mark.parametrize(
    ("name", "first", "last", "rate", "eyes"),
    [
        ("test_raw.edf", [(415.839, 415.974), (464.321, 531.011)], None, 1000.0, ["left"]),
        ("test_2_raw.edf", [(975.866, 1100.605)], None, 1000.0, ["left"]),
        ("test_raw_binocular.edf", [(2742.140, 2753.170)], 15, 500.0, ["left", "right"]),
    ],
)
def test_samples_times_rate_eye_and_screen_agree_with_eyelinkio(
    recordings, theirs, name, first, last, rate, eyes
):
    ours, ref = recordings(name), theirs(name)
    assert len(ours) == (last or len(first))
    assert [r.key for r in ours] == [str(i) for i in range(1, len(ours) + 1)]
    for rec, (t0, t1) in zip(ours, first, strict=False):
        assert (rec.t[0], rec.t[-1]) == (pytest.approx(t0), pytest.approx(t1))
    assert sum(len(r.t) for r in ours) == len(ref["times"])  # every sample, none twice
    fields = ref["info"]["sample_fields"]
    offset = 0
    for rec in ours:
        n = len(rec.t)
        assert np.all(np.diff(rec.t) > 0) and rec.rate_hz == rate == ref["info"]["sfreq"]
        assert rec.extra["eyes"] == eyes and rec.screen_size == tuple(ref["info"]["screen_coords"])
        np.testing.assert_allclose(
            rec.t - rec.t[0], ref["times"][offset : offset + n] - ref["times"][offset], atol=1e-9
        )
        raw = {f: ref["samples"][fields.index(f), offset : offset + n] for f in fields}
        if eyes == ["left"]:
            x, y = raw["xpos"], raw["ypos"]
        else:
            both = (
                np.stack([raw["xpos_left"], raw["xpos_right"]]),
                np.stack([raw["ypos_left"], raw["ypos_right"]]),
            )
            with warnings.catch_warnings():  # nanmean of two missing eyes: NaN, and a warning
                warnings.simplefilter("ignore", RuntimeWarning)
                x, y = np.nanmean(both[0], 0), np.nanmean(both[1], 0)
        missing = np.isnan(x) | np.isnan(y)
        assert not rec.valid[missing].any()  # a missing sample is invalid
        if eyes == ["left"]:  # invalid: missing, or inside one of eyelinkio's blinks
            blink = np.zeros(len(ref["times"]), bool)
            for b in ref["discrete"]["blinks"]:
                blink[round(b["stime"] * rate) : round(b["etime"] * rate) + 1] = True
            np.testing.assert_array_equal(~rec.valid, missing | blink[offset : offset + n])
            np.testing.assert_array_equal(rec.gaze[rec.valid], np.c_[x, y][rec.valid])
        else:
            both_ok = rec.valid & np.isfinite(both[0]).all(0)
            np.testing.assert_allclose(rec.gaze[both_ok], np.c_[x, y][both_ok])
        offset += n
    blinks = sum(r.extra.get("blinks", 0) for r in ours)
    assert blinks == len(ref["discrete"]["blinks"])


def test_one_eye_of_binocular_samples_and_a_missing_eye(recordings, theirs):
    ref = theirs("test_raw_binocular.edf")
    fields = ref["info"]["sample_fields"]
    left = recordings("test_raw_binocular.edf", "left")
    right = recordings("test_raw_binocular.edf", "right")
    n = len(left[0].t)
    for recs, eye in ((left, "left"), (right, "right")):
        raw = np.c_[
            ref["samples"][fields.index(f"xpos_{eye}"), :n],
            ref["samples"][fields.index(f"ypos_{eye}"), :n],
        ]
        ok = recs[0].valid
        assert not ok[np.isnan(raw).any(1)].any()
        np.testing.assert_array_equal(recs[0].gaze[ok], raw[ok])
    with pytest.raises(GazedriveError, match=r"recorded LEFT only; --eye right is not there"):
        read_edf(data("test_2_raw.edf"), EyeLinkImportConfig(eye="right"))


def test_messages_become_events_on_the_tracker_clock(recordings, theirs):
    ours, ref = recordings("test_raw.edf"), theirs("test_raw.edf")
    texts = [e[1][0] for r in ours for e in r.events if not e[1][0].startswith(("BUTTON", "INPUT"))]
    theirs_texts = [m.decode("ascii").strip() for m in ref["discrete"]["messages"]["msg"]]
    assert texts == theirs_texts  # every message, in order (none has an offset here)
    block2 = ours[1]
    assert block2.extra["trial"] == "20"  # the last TRIALID inside it, as in ASC
    start = len(ours[0].t)
    msgs = ref["discrete"]["messages"]
    for time, (text,), _ in block2.events:
        if text.startswith("SYNCTIME"):
            i = next(k for k, m in enumerate(msgs) if m["msg"] == b"SYNCTIME")
            # their message time and ours, both from the recording's first sample
            assert time - block2.t[0] == pytest.approx(
                msgs[i]["stime"] - ref["times"][start], abs=1e-3
            )
            break
    else:
        pytest.fail("no SYNCTIME message in block 2")
    config = EyeLinkImportConfig(
        markers={"start": "SYNCTIME", "end": "TRIALID 20"}, frame_rect=RECT
    )
    stream = to_stream(block2, config, (96, 96), "eyelink")
    assert stream.markers["start"] == pytest.approx(
        467.998
    )  # the first SYNCTIME, tracker ms / 1000
    assert stream.markers["start"] < stream.markers["end"] < block2.t[-1]
    # --frame-rect: the whole 1920 x 1080 screen onto a 96 x 96 frame
    ok = stream.valid
    np.testing.assert_allclose(stream.x[ok], block2.gaze[ok, 0] * 96 / 1920)
    np.testing.assert_allclose(stream.y[ok], block2.gaze[ok, 1] * 96 / 1080)
    binocular = recordings("test_raw_binocular.edf")
    assert any(e[1] == ("Frame to be displayed 1",) for e in binocular[0].events)


def test_import_and_sync_through_the_cli(tiny_dataset, tmp_path, capsys):
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    argv = ["gaze", "import-eyelink", str(data("test_raw.edf")), "--episodes", str(root)]
    assert main([*argv, "--marker", "start=SYNCTIME", "--map", "2=1"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("episode 1: ") and "loadEvents" not in out
    stream = read_stream(root, 1)
    assert stream.source == "eyelink" and stream.extra["block"] == 2 and stream.rate_hz == 1000
    assert stream.extra["frame_rect_on_screen"]  # the player's rectangle on 1920 x 1080
    assert main(["sync", str(root)]) == 0
    points = load_sync(root, SyncConfig().config_hash(), 1)
    frames = DatasetReader(root).dataset_info
    assert len(points) > 0 and points["valid"].mean() > 0.5
    seen = points[points["valid"]]
    assert seen["x"].between(-frames.width, 2 * frames.width).all()
    # Block 1 (136 samples of set-up) has no SYNCTIME: refused, naming the file and block.
    assert main([*argv, "--marker", "start=SYNCTIME", "--map", "1=2"]) == 2
    err = capsys.readouterr().err
    assert "test_raw.edf (block 1, tracker time 415839 ms): no event 'SYNCTIME'" in err


def test_damaged_edf_files_give_one_line_naming_the_file(tmp_path, monkeypatch):
    whole = data("test_raw.edf").read_bytes()
    cut = tmp_path / "cut.edf"
    cut.write_bytes(whole[: len(whole) // 2])
    garbage = tmp_path / "garbage.edf"  # a real header, then noise: the library crashes
    garbage.write_bytes(whole[:100] + np.random.default_rng(0).bytes(5000))
    text = tmp_path / "notes.edf"
    text.write_text("not an EDF file\n")
    for path in (cut, garbage, text):
        with pytest.raises(GazedriveError, match="not a readable EyeLink EDF file") as info:
            read_eyelink(path, EyeLinkImportConfig())
        assert str(path) in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(GazedriveError, match=r"missing\.edf: no such file"):
        read_eyelink(tmp_path / "missing.edf", EyeLinkImportConfig())
    # An EDF by its first bytes whatever its name; named by looks_like in other importers.
    renamed = tmp_path / "drive.dat"
    renamed.write_bytes(whole)
    assert edf_module.is_edf(renamed) and "EyeLink EDF" in looks_like(renamed)
    monkeypatch.setattr(edf_module, "have_eyelinkio", lambda: False)
    with pytest.raises(GazedriveError, match=r"pip install 'gazedrive\[eyelink\]'") as info:
        read_eyelink(renamed, EyeLinkImportConfig())
    assert "\n" not in str(info.value)
