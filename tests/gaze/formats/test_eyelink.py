"""EyeLink ASC import: hand-made files in the layout SR Research documents for EDF2ASC output,
through import, sync and saliency maps; malformed files stop with one line naming the line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fixtures.datasets import copy_dataset
from fixtures.properties import check_damaged, read_or_refused, stream_or_refused
from gazedrive.cli import main
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.gaze.formats.eyelink import EyeLinkImportConfig, import_eyelink, read_asc
from gazedrive.gaze.formats.screen import to_stream
from gazedrive.gaze.stream import read_stream, stream_episodes
from gazedrive.gaze.sync.dataset import SyncConfig, load_sync, sync_dataset

GAZE_FRAME = (40.0, 30.0)
GAZE_SCREEN = (432 + 40 * 11, 12 + 30 * 11)  # a 96-px frame shown 11x centred on 1920 x 1080
RECT = (432.0, 12.0, 1056.0, 1056.0)
PREAMBLE = """\
** CONVERTED FROM D:\\drives\\P01.edf using edf2asc 4.2.1 on Thu Mar 13 10:42:11 2025
** DATE: Wed Mar 12 10:31:07 2025
** TYPE: EDF_FILE BINARY EVENT SAMPLE TAGGED
** VERSION: EYELINK II 1
** SOURCE: EYELINK CL
** EYELINK II CL v6.12 Feb  1 2018 (EyeLink Portable Duo)
** CAMERA: EyeLink USBCAM Version 1.01
** SERIAL NUMBER: CLU-DAB50
** CAMERA_CONFIG: DAB50200.SCD
**
"""


def block(
    t0: int = 2_095_867,
    eyes: str = "LEFT",
    rate: int = 500,
    seconds: float = 4.0,
    start_msg: str = "start",
    offset: int | None = None,
) -> list[str]:
    """One START ... END block: samples from t0 with a blink 1.5-1.7 s in, the message
    ``start`` 500 ms in (sim 0) and ``end`` 3480 ms in (sim 2.98, the last frame)."""
    both = eyes == "LEFT RIGHT"
    lines = [
        f"MSG\t{t0 - 2} TRIALID 1",
        f"START\t{t0} \t{eyes.replace(' ', chr(9))}\tSAMPLES\tEVENTS",
        "PRESCALER\t1",
        "VPRESCALER\t1",
        "PUPIL\tAREA",
        f"EVENTS\tGAZE\t{eyes.replace(' ', chr(9))}\tRATE\t{rate:8.2f}\tTRACKING\tCR\tFILTER\t2",
        f"SAMPLES\tGAZE\t{eyes.replace(' ', chr(9))}\tRATE\t{rate:8.2f}\tTRACKING\tCR\tFILTER\t2",
        f"SFIX L   {t0}",
    ]
    x, y = GAZE_SCREEN
    step = 1000 / rate
    times = [t0 + int(k * step) for k in range(int(seconds * rate))]  # 2000 Hz: pairs
    in_blink = False
    for t in times:
        ms = t - t0
        if ms == 1500 and not in_blink:
            lines += [f"EFIX L   {t0}\t{t - 2}\t{t - 2 - t0}\t  {x}.0\t  {y}.0\t   1234",
                      f"SSACC L  {t}", f"SBLINK L {t}"]  # fmt: skip
            in_blink = True
        if ms == 1700 and in_blink:
            lines += [f"EBLINK L {t0 + 1500}\t{t - 2}\t198", f"ESACC L  {t0 + 1500}\t{t}\t200"
                      f"\t  {x}.0\t  {y}.0\t  {x}.0\t  {y}.0\t   0.00\t     0", f"SFIX L   {t}"]  # fmt: skip
            in_blink = False
        if ms == 500:
            lines.append(f"MSG\t{t + (offset or 0)} {'' if offset is None else offset} {start_msg}")
        if ms == 3480:
            lines.append(f"MSG\t{t} end")
        if 1500 <= ms < 1700:
            eye = "\t   .\t   .\t    0.0"
        else:
            eye = f"\t  {x - 1}.0\t  {y}.0\t 1234.0" if both else f"\t  {x}.0\t  {y}.0\t 1234.0"
        right = f"\t  {x + 1}.0\t  {y}.0\t 1250.0" if both and not 1500 <= ms < 1700 else ""
        if both and 1500 <= ms < 1700:
            right = "\t   .\t   .\t    0.0"
        lines.append(f"{t}{eye}{right}\t{'.....' if both else '...'}")
    last, fix = times[-1], t0 + 1700 if seconds > 1.7 else t0
    lines += [f"EFIX L   {fix}\t{last}\t{last - fix}\t  {x}.0\t  {y}.0\t   1234",
              f"END\t{last + 1} \tSAMPLES\tEVENTS\tRES\t  38.54\t  31.12"]  # fmt: skip
    return lines


def write_asc(path: Path, *blocks: list[str], coords: bool = True) -> Path:
    head = [
        "MSG\t2095000 DISPLAY_COORDS 0 0 1919 1079",
        "MSG\t2095001 RECCFG CR 500 2 1 L",
        "MSG\t2095001 GAZE_COORDS 0.00 0.00 1919.00 1079.00",
    ]
    lines = PREAMBLE.splitlines() + (head if coords else [])
    for b in blocks:
        lines += b
    path.write_text("\n".join(lines) + "\n")
    return path


CONFIG = EyeLinkImportConfig()


def test_asc_reads_samples_blinks_messages_and_screen(tmp_path):
    (rec,) = read_asc(write_asc(tmp_path / "d.asc", block()), CONFIG)
    assert rec.key == "1" and rec.screen_size == (1920, 1080) and rec.rate_hz == 500.0
    assert len(rec.t) == 2000 and int((~rec.valid).sum()) == 100  # 200 ms at 500 Hz
    assert rec.extra["trial"] == "1" and rec.extra["blinks"] == 1 and rec.extra["fixs"] == 2
    stream = to_stream(rec, CONFIG, (96, 96), "eyelink")
    assert stream.markers == {"start": pytest.approx(2096.367), "end": pytest.approx(2099.347)}
    assert np.allclose(stream.x[stream.valid], 40.0) and np.allclose(stream.y[stream.valid], 30.0)


def test_binocular_eyes_offsets_and_2000_hz(tmp_path):
    path = write_asc(tmp_path / "b.asc", block(eyes="LEFT RIGHT", offset=-7))
    (mean,) = read_asc(path, CONFIG)
    assert np.all(mean.gaze[mean.valid] == GAZE_SCREEN)  # (x-1 + x+1) / 2
    (left,) = read_asc(path, EyeLinkImportConfig(eye="left"))
    assert np.all(left.gaze[left.valid, 0] == GAZE_SCREEN[0] - 1)
    # MSG <time> -7 start: the event happened at time + 7 (Data Viewer's offset rule).
    assert to_stream(mean, CONFIG, (96, 96), "eyelink").markers["start"] == pytest.approx(2096.367)
    with pytest.raises(GazedriveError, match=r"recorded LEFT only; --eye right is not there"):
        read_asc(write_asc(tmp_path / "m.asc", block()), EyeLinkImportConfig(eye="right"))
    (fast,) = read_asc(write_asc(tmp_path / "f.asc", block(rate=2000, seconds=2.0)), CONFIG)
    assert len(fast.t) == 4000 and np.all(np.diff(fast.t) == pytest.approx(0.0005, abs=1e-9))


def _dataset(tiny_dataset, tmp_path) -> Path:
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    return root


def test_import_sync_gives_the_gaze_per_frame(tiny_dataset, tmp_path):
    root = _dataset(tiny_dataset, tmp_path)
    path = write_asc(tmp_path / "d.asc", block(), block(t0=2_200_000, start_msg="SYNC_START"))
    config = EyeLinkImportConfig(
        markers={"start": "sync_start", "end": "END"}, episode_map={"2": 3}
    )
    assert list(import_eyelink(path, root, config)) == [3]
    stream = read_stream(root, 3)
    assert stream.source == "eyelink" and stream.extra["block"] == 2
    sync = SyncConfig()
    sync_dataset(root, sync, progress=False)
    points = load_sync(root, sync.config_hash(), 3)
    assert not points["valid"][points["frame_index"].between(56, 59)].any()
    seen = points["frame_index"].between(0, 50) | points["frame_index"].between(66, 149)
    assert points["valid"][seen].all()
    np.testing.assert_allclose(points.loc[seen, ["x", "y"]], np.tile(GAZE_FRAME, (seen.sum(), 1)))
    assert len(DatasetReader(root).episode_indices()) == 5


def test_import_eyelink_verb(tiny_dataset, tmp_path, capsys):
    root = _dataset(tiny_dataset, tmp_path)
    path = write_asc(tmp_path / "d.asc", block(), block(t0=2_200_000), coords=False)
    argv = ["gaze", "import-eyelink", str(path), "--episodes", str(root)]
    assert main(argv) == 2  # no DISPLAY_COORDS / GAZE_COORDS: where was the frame?
    assert "does not say the screen size" in capsys.readouterr().err
    assert main([*argv, "--frame-rect", ",".join(f"{v:g}" for v in RECT), "--eye", "left"]) == 0
    assert stream_episodes(root) == [0, 1]
    assert main([*argv, "--map", "7=1", "--overwrite"]) == 2
    assert "no block(s) '7' to map (blocks: '1', '2')" in capsys.readouterr().err


def test_two_blocks_mapped_to_one_episode_are_refused(tiny_dataset, tmp_path, capsys):
    root = _dataset(tiny_dataset, tmp_path)
    path = write_asc(tmp_path / "d.asc", block(), block(t0=2_200_000))
    argv = ["gaze", "import-eyelink", str(path), "--episodes", str(root)]
    assert main([*argv, "--map", "1=1", "--map", "2=1"]) == 2
    assert (
        f"{path}: --map: blocks '1' and '2' both map to episode 1; expected one block per episode"
    ) in capsys.readouterr().err
    assert not (root / "gaze").exists()
    # Block 1 given as 1 and as "1": one block, two episodes; refused before any reading.
    with pytest.raises(ValueError, match="names a recording twice"):
        EyeLinkImportConfig(episode_map={1: 0, "1": 1})


def _edit(tmp_path: Path, edit) -> Path:
    path = write_asc(tmp_path / "bad.asc", block())
    lines = path.read_text().splitlines()
    edit(lines)
    path.write_text("\n".join(lines) + "\n")
    return path


def _find(lines: list[str], prefix: str) -> int:
    return next(i for i, line in enumerate(lines) if line.startswith(prefix))


def _replace(prefix: str, new: str):
    def edit(lines: list[str]) -> None:
        lines[_find(lines, prefix)] = new

    return edit


# Lines 1-10 are the preamble, 11-13 header messages, 14 TRIALID, 15 START, 20 SAMPLES,
# 21 SFIX, 22 the first sample.
@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (_replace("2095867\t", "2095867\t  far\t  342.0\t 1234.0\t..."),
         r"bad\.asc, line 22: left x 'far' is not a number"),
        (_replace("2095869\t", "2095869\t  872.0\t  1e30\t 1234.0\t..."),
         r"line 23: left y '1e30' is not a number"),
        (_replace("2095869\t", "2095869\t  872.0\t  -200000\t 1234.0\t..."),
         r"line 23: left y -200000 is outside ±100000 px"),
        (_replace("2095869\t", "2095869\t  872.0"),
         r"line 23: 2 fields, expected at least 4 for SAMPLES LEFT"),
        (_replace("2095871\t", "2095865\t  872.0\t  342.0\t 1234.0\t..."),
         r"line 24: time goes backwards \(2095869 ms then 2095865 ms\)"),
        (_replace("2095871\t", "9999999999\t  872.0\t  342.0\t 1234.0\t..."),
         r"line 24: time 9999999999 is outside 0\.\.4294967295 ms"),
        (_replace("SAMPLES", "SAMPLES\tHREF\tLEFT\tRATE\t 500.00"),
         r"line 20: samples hold HREF, not GAZE screen positions"),
        (_replace("SAMPLES", "SAMPLES\tGAZE\tRATE\t 500.00"), r"line 20: SAMPLES line names no eye"),
        (_replace("SAMPLES", "SAMPLES\tGAZE\tLEFT\tRATE\t0"), r"line 20: RATE 0 is outside"),
        (_replace("SAMPLES", "EVENTS\tGAZE\tLEFT"), r"line 22: sample before the block's SAMPLES"),
        (_replace("START", "MSG\t2095867 no start"), r"line 20: SAMPLES outside a START \.\.\. END"),
        (_replace("END", "MSG 1 no end"), r"line 15: the block begun here has no END"),
        (_replace("MSG\t2095001 GAZE_COORDS", "MSG\t2095001 GAZE_COORDS 0 0 wide"),
         r"line 13: GAZE_COORDS: expected <left> <top> <right> <bottom>"),
        (_replace("MSG\t2095001 GAZE_COORDS", "MSG\t2095001 GAZE_COORDS 0 0 -5 1079"),
         r"line 13: GAZE_COORDS: a screen of -4 x 1080 px is not a screen"),
        (_replace("SFIX", "SFIX X 2095867"), r"line 21: SFIX: expected the eye \(L or R\)"),
        (_replace("EBLINK", "EBLINK L 2097367"), r"EBLINK line without a end time"),
        (_replace("EBLINK", "EBLINK L 2097567 2097367 10"), r"EBLINK: ends \(2097367 ms\) before"),
        (_replace("MSG\t2096367", "MSG\tsoon start"), r"time 'soon' is not a number"),
        (_replace("2095867\t", "x2095867 872.0 342.0 1234.0 ..."),
         r"line 22: 'x2095867' is neither a sample time nor an EyeLink keyword"),
        (_replace("2095867\t", "2095867 inf 342.0 1234.0 ..."), r"left x 'inf' is not a number"),
    ],
)  # fmt: skip
def test_malformed_files_name_the_line(tiny_dataset, tmp_path, edit, message):
    root = _dataset(tiny_dataset, tmp_path)
    path = _edit(tmp_path, edit)
    with pytest.raises(GazedriveError, match=message) as info:
        import_eyelink(path, root, CONFIG)
    assert "\n" not in str(info.value) and str(path) in str(info.value)
    assert not (root / "gaze").exists() or not list((root / "gaze").glob("*.parquet"))


def test_empty_files_missing_markers_and_other_formats(tmp_path):
    empty = tmp_path / "empty.asc"
    empty.write_text(PREAMBLE)
    with pytest.raises(
        GazedriveError, match=r"empty\.asc: no recording block \(START \.\.\. END\)"
    ):
        read_asc(empty, CONFIG)
    tsv = tmp_path / "export.asc"
    tsv.write_text("Recording timestamp [μs]\tGaze point X [DACS px]\n")
    with pytest.raises(GazedriveError, match=r"line 1: 'Recording' is neither .*"):
        read_asc(tsv, CONFIG)
    tsv.write_text("Recording timestamp [μs]\tGaze point X [DACS px]\n# comment only\n")
    (rec,) = read_asc(write_asc(tmp_path / "d.asc", block()), CONFIG)
    with pytest.raises(GazedriveError, match=r"no event 'F9' \(start\).*'TRIALID 1', 'start'"):
        to_stream(rec, EyeLinkImportConfig(markers={"start": "F9"}), (96, 96), "eyelink")
    events_only = [line for line in block() if not line[:1].isdigit()]
    with pytest.raises(GazedriveError, match=r"\(block 1, line 15\): no samples"):
        read_asc(write_asc(tmp_path / "e.asc", events_only), CONFIG)


# Property tests: a well-formed file, damaged by Hypothesis, parses to well-formed data or
# stops with a one-line GazedriveError; never another exception, never garbage accepted. The
# default run draws a few hundred examples; ``pytest -m slow`` draws 10,000 per property.
FAST = settings(
    max_examples=200,
    deadline=None,
    database=None,  # nothing written into the work tree
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
SLOW = settings(FAST, max_examples=10_000)
PROP_CONFIG = EyeLinkImportConfig(markers={"start": "TRIALID 1"}, frame_rect=RECT)
HOSTILE = [
    ".", "", "nan", "inf", "-inf", "1e30", "1e400", "-32768", "100001", "-1", "4294967296",
    "0x10", "1,5", "١٢٣", "１２３", "L", "R", "X", "START", "END", "MSG", "SAMPLES", "GAZE",
    "HREF", "LEFT", "RIGHT", "RATE", "0", "...", "9" * 40, "\x00", "\u2028", "é",
]  # fmt: skip


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("eyelink_props")


@st.composite
def damaged_asc(draw) -> bytes:
    """A short file (one or two blocks, mono or binocular), then edits to its tokens and
    lines, and now and then byte-level damage."""
    eyes = draw(st.sampled_from(["LEFT", "RIGHT", "LEFT RIGHT"]))
    blocks = [block(eyes=eyes, rate=250, seconds=0.1)]
    if draw(st.integers(0, 4)) == 0:
        blocks.append(block(t0=2_200_000, eyes=eyes, rate=250, seconds=0.1))
    lines = [*PREAMBLE.splitlines(), "MSG\t2095001 GAZE_COORDS 0.00 0.00 1919.00 1079.00"]
    for b in blocks:
        lines += b
    token = st.one_of(st.sampled_from(HOSTILE), st.text(max_size=6))
    for _ in range(draw(st.integers(0, 4))):
        i = draw(st.integers(0, len(lines) - 1))
        parts = lines[i].split()
        if parts:
            parts[draw(st.integers(0, len(parts) - 1))] = draw(token)
        lines[i] = "\t".join(parts)
    for _ in range(draw(st.integers(0, 2))):
        i, j = draw(st.integers(0, len(lines) - 1)), draw(st.integers(0, len(lines) - 1))
        action = draw(st.sampled_from(["delete", "swap", "copy"]))
        if action == "delete":
            del lines[i]
        elif action == "swap":
            lines[i], lines[j] = lines[j], lines[i]
        else:
            lines.insert(j, lines[i])
        if not lines:
            break
    data = bytearray(("\n".join(lines) + "\n").encode())
    if draw(st.integers(0, 4)) == 0:
        for _ in range(draw(st.integers(1, 4))):
            at = draw(st.integers(0, len(data)))
            data[at : at + draw(st.integers(0, 3))] = draw(st.binary(max_size=3))
    return bytes(data)


def check_asc(path: Path) -> None:
    """The property: bounded, ordered recordings and checked streams, or one-line errors."""
    recordings = read_or_refused(lambda: read_asc(path, PROP_CONFIG), path)
    if recordings is None:
        return
    assert recordings
    for rec in recordings:
        assert len(rec.t) and np.isfinite(rec.t).all() and (np.diff(rec.t) >= 0).all()
        assert (rec.t >= 0).all() and (rec.t <= (2**32) / 1000).all()
        assert np.isfinite(rec.gaze[rec.valid]).all()
        assert (np.abs(rec.gaze[rec.valid]) <= 100_000).all()
        assert rec.rate_hz is None or 0 < rec.rate_hz <= 1e5
        stream_or_refused(lambda r=rec: to_stream(r, PROP_CONFIG, (96, 96), "eyelink"))


@FAST
@given(damaged_asc())
def test_damaged_asc_parses_to_valid_data_or_a_gazedrive_error(workdir, data):
    check_damaged(workdir, data, ".asc", check_asc)


@pytest.mark.slow
@SLOW
@given(damaged_asc())
def test_damaged_asc_parses_to_valid_data_or_a_gazedrive_error_10k(workdir, data):
    check_damaged(workdir, data, ".asc", check_asc)


NOT_NUMBERS = st.one_of(
    st.sampled_from(["nan", "inf", "1e5", "0x10", "1,5", "١٢٣", "--1", "+", "-", "x", "1.2.3"]),
    st.text(min_size=1, max_size=6).filter(lambda t: t.split() == [t] and t != "."),
).filter(lambda t: not t.replace(".", "", 1).lstrip("+-").isdigit() or not t.isascii())
# A line whose first character is #, / or ; is a comment and one starting ** is the preamble
# (SR Research's definition): such a token in place of the time is not damage but a comment.
NOT_NUMBERS = NOT_NUMBERS.filter(lambda t: t[0] not in "#/;" and not t.startswith("**"))


def _garbage_refused(workdir: Path, k: int, field: int, token: str) -> None:
    lines = PREAMBLE.splitlines() + block(rate=250, seconds=0.1)
    samples = [i for i, line in enumerate(lines) if line[:1].isdigit()]
    i = samples[k % len(samples)]
    parts = lines[i].split("\t")
    parts[field] = token
    lines[i] = "\t".join(parts)
    path = workdir / "garbage.asc"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(GazedriveError, match=rf"line {i + 1}: ") as info:
        read_asc(path, PROP_CONFIG)
    assert "\n" not in str(info.value)


@FAST
@given(st.integers(0, 99), st.integers(0, 3), NOT_NUMBERS)
def test_a_non_number_in_a_sample_is_always_refused(workdir, k, field, token):
    _garbage_refused(workdir, k, field, token)


@pytest.mark.slow
@SLOW
@given(st.integers(0, 99), st.integers(0, 3), NOT_NUMBERS)
def test_a_non_number_in_a_sample_is_always_refused_10k(workdir, k, field, token):
    _garbage_refused(workdir, k, field, token)
