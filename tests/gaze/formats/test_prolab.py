"""Tobii Pro Lab TSV import: hand-made exports in Pro Lab's documented column layout, through
import, sync and saliency maps; malformed exports stop with one line naming file and line."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fixtures.datasets import copy_dataset
from fixtures.properties import check_damaged, read_or_refused, stream_or_refused
from gazedrive.cli import main
from gazedrive.errors import GazedriveError
from gazedrive.gaze.formats.prolab import ProLabImportConfig, import_prolab, read_prolab
from gazedrive.gaze.formats.screen import to_stream
from gazedrive.gaze.stream import read_stream, stream_episodes
from gazedrive.gaze.sync.dataset import SyncConfig, load_sync, sync_dataset

# The columns of a Pro Lab "Data export" (.tsv) with units in the header, in Pro Lab's order.
COLUMNS = [
    "Recording timestamp [μs]", "Computer timestamp [μs]", "Sensor", "Project name",
    "Export date", "Participant name", "Recording name", "Recording date",
    "Recording start time", "Recording duration [ms]", "Timeline name",
    "Recording resolution height [px]", "Recording resolution width [px]",
    "Eyetracker timestamp [μs]", "Event", "Event value",
    "Gaze point X [DACS px]", "Gaze point Y [DACS px]",
    "Gaze point left X [DACS px]", "Gaze point left Y [DACS px]",
    "Gaze point right X [DACS px]", "Gaze point right Y [DACS px]",
    "Pupil diameter left [mm]", "Pupil diameter right [mm]", "Validity left", "Validity right",
    "Eye movement type", "Gaze event duration [ms]", "Eye movement type index",
    "Fixation point X [DACS px]", "Fixation point Y [DACS px]",
]  # fmt: skip
SCREEN = (1920, 1080)
# gazedrive's player shows a 96-px frame 11x (1056 px) centred: left 432, top 12.
GAZE_FRAME = (40.0, 30.0)
GAZE_SCREEN = (432 + 40 * 11, 12 + 30 * 11)  # (872, 342)
RECT = (432.0, 12.0, 1056.0, 1056.0)


def recording(name: str = "Recording1", seconds: float = 4.0, rate: float = 60.0):
    """Rows of one recording: samples at ``rate`` from t = 0 with a blink at 1.5-1.7 s,
    F5 pressed at 0.5 s (sim 0) and F6 at 3.48 s (sim 2.98, the last frame), mouse rows."""
    rows = []
    for k, t in enumerate(np.arange(0, seconds, 1 / rate)):
        us = round(t * 1e6)
        blink = 1.5 <= t < 1.7
        eye = {
            "Sensor": "Eye Tracker",
            "Eyetracker timestamp [μs]": str(us + 7_000_000),
            "Validity left": "Invalid" if blink else "Valid",
            "Validity right": "Invalid" if blink else "Valid",
            "Eye movement type": "EyesNotFound" if blink else "Fixation",
            "Eye movement type index": "2" if blink else "1",
        }
        if not blink:
            x, y = GAZE_SCREEN
            eye.update(
                {
                    "Gaze point X [DACS px]": str(x),
                    "Gaze point Y [DACS px]": str(y),
                    "Gaze point left X [DACS px]": str(x - 1),
                    "Gaze point left Y [DACS px]": str(y),
                    "Gaze point right X [DACS px]": str(x + 1),
                    "Gaze point right Y [DACS px]": str(y),
                    "Pupil diameter left [mm]": "3.25",
                    "Pupil diameter right [mm]": "3.31",
                    "Fixation point X [DACS px]": str(x),
                    "Fixation point Y [DACS px]": str(y),
                }
            )
        rows.append((us, eye))
        if k % 6 == 0:
            rows.append((us + 300, {"Sensor": "Mouse"}))
    for at, key in ((500_000, "F5"), (3_480_000, "F6"), (1_000_000, "Space")):
        rows.append((at, {"Event": "KeyboardEvent", "Event value": key}))
    rows.append((0, {"Event": "RecordingStart"}))
    rows.sort(key=lambda r: r[0])
    common = {
        "Project name": "Drive study",
        "Export date": "13.03.2025",
        "Participant name": "P01",
        "Recording name": name,
        "Recording date": "12.03.2025",
        "Recording start time": "10:31:07.250",
        "Recording duration [ms]": str(round(seconds * 1000)),
        "Timeline name": "Timeline1",
        "Recording resolution height [px]": str(SCREEN[1]),
        "Recording resolution width [px]": str(SCREEN[0]),
    }
    return [{**common, **fields, "Recording timestamp [μs]": str(us),
             "Computer timestamp [μs]": str(us + 9_000_000_000)} for us, fields in rows]  # fmt: skip


def write_export(
    path: Path, recordings, columns=COLUMNS, encoding: str = "utf-8", comma: bool = False
) -> Path:
    lines = ["\t".join(columns)]
    for rows in recordings:
        for row in rows:
            fields = [row.get(c, "") for c in columns]
            if comma:  # a machine whose locale writes a decimal comma
                fields = [
                    f.replace(".", ",") if f[:1].isdigit() and "." in f else f for f in fields
                ]
            lines.append("\t".join(fields))
    path.write_bytes(("\r\n".join(lines) + "\r\n").encode(encoding))
    return path


CONFIG = ProLabImportConfig()


def test_export_reads_samples_events_and_screen(tmp_path):
    (rec,) = read_prolab(write_export(tmp_path / "e.tsv", [recording()]), CONFIG)
    assert rec.key == "Recording1" and rec.screen_size == SCREEN
    # 240 eye-tracker rows (mouse rows are not gaze), 12 of them in the blink.
    assert len(rec.t) == 240 and int((~rec.valid).sum()) == 12
    assert rec.t[0] == 0.0 and rec.t[1] == pytest.approx(1 / 60, abs=1e-6)
    assert np.all(rec.gaze[rec.valid] == GAZE_SCREEN)
    stream = to_stream(rec, CONFIG, (96, 96), "tobii-prolab")
    assert stream.markers == {"start": 0.5, "end": 3.48}
    assert np.allclose(stream.x[stream.valid], 40.0) and np.allclose(stream.y[stream.valid], 30.0)
    assert stream.extra["frame_rect_on_screen"] == list(RECT)
    assert stream.rate_hz == pytest.approx(60.0, rel=0.01)


@pytest.mark.parametrize(
    ("encoding", "comma", "unit"),
    [("utf-8-sig", False, "[μs]"), ("utf-16", True, "[μs]"), ("utf-8", True, "[ms]"),
     ("cp1252", False, "[us]")],
)  # fmt: skip
def test_bom_utf16_decimal_comma_and_ms_give_the_same_samples(tmp_path, encoding, comma, unit):
    base = read_prolab(write_export(tmp_path / "a.tsv", [recording()]), CONFIG)[0]
    rows = recording()
    columns = [c.replace("[μs]", unit) for c in COLUMNS]
    for row in rows:  # the same rows under the headers of another unit
        for key in [k for k in row if "[μs]" in k]:
            value = row.pop(key)
            if unit == "[ms]":  # Pro Lab's millisecond export: decimals where µs remain
                value = str(int(value) / 1000)
            row[key.replace("[μs]", unit)] = value
    path = write_export(tmp_path / "b.tsv", [rows], columns, encoding=encoding, comma=comma)
    (rec,) = read_prolab(path, CONFIG)
    np.testing.assert_allclose(rec.t, base.t, atol=1e-9)
    np.testing.assert_array_equal(rec.gaze, base.gaze)
    # Texts exactly, times to float precision (pytest.approx takes flat sequences only).
    assert [e[1] for e in rec.events] == [e[1] for e in base.events]
    assert [e[0] for e in rec.events] == pytest.approx([e[0] for e in base.events])


def _dataset(tiny_dataset, tmp_path) -> Path:
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    return root


def test_import_sync_gives_the_gaze_per_frame(tiny_dataset, tmp_path):
    root = _dataset(tiny_dataset, tmp_path)
    path = write_export(tmp_path / "e.tsv", [recording("Drive A"), recording("Drive B")])
    written = import_prolab(path, root, ProLabImportConfig(episode_map={"Drive B": 2}))
    assert list(written) == [2]
    stream = read_stream(root, 2)
    assert stream.source == "tobii-prolab" and stream.extra["recording"] == "Drive B"
    sync = SyncConfig()
    sync_dataset(root, sync, progress=False)
    points = load_sync(root, sync.config_hash(), 2)
    # Blink at sim 1.0-1.2 s: frames whose latest valid sample is over 100 ms old get none.
    assert not points["valid"][points["frame_index"].between(56, 59)].any()
    seen = points["frame_index"].between(0, 50) | points["frame_index"].between(66, 149)
    assert points["valid"][seen].all()
    np.testing.assert_allclose(points.loc[seen, ["x", "y"]], np.tile(GAZE_FRAME, (seen.sum(), 1)))


def test_import_prolab_verb_in_order_and_with_a_frame_rect(tiny_dataset, tmp_path, capsys):
    root = _dataset(tiny_dataset, tmp_path)
    path = write_export(tmp_path / "e.tsv", [recording("R1"), recording("R2")])
    argv = ["gaze", "import-prolab", str(path), "--episodes", str(root)]
    assert main([*argv, "--frame-rect", ",".join(f"{v:g}" for v in RECT)]) == 0
    assert stream_episodes(root) == [0, 1]
    assert "episode 1:" in capsys.readouterr().out
    assert main(argv) == 2  # again without --overwrite: refused, one line
    assert "--overwrite" in capsys.readouterr().err
    assert main([*argv, "--participant", "P02"]) == 2  # named as the option is: participant
    assert "no participant 'P02' (participants: P01)" in capsys.readouterr().err
    assert main([*argv, "--marker", "start=F9", "--overwrite"]) == 2
    err = capsys.readouterr().err
    assert "no event 'F9' (start)" in err and "'KeyboardEvent:F5'" in err and "--marker" in err


def _edit(tmp_path: Path, edit) -> Path:
    path = write_export(tmp_path / "bad.tsv", [recording()])
    lines = path.read_bytes().decode().split("\r\n")
    edit(lines)
    path.write_bytes("\r\n".join(lines).encode())
    return path


def set_field(lines: list[str], index: int, column: str, value: str) -> None:
    fields = lines[index].split("\t")
    fields[COLUMNS.index(column)] = value
    lines[index] = "\t".join(fields)


# Line 1 is the header; line 2 RecordingStart, line 3 the first sample, line 4 a mouse row.
@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda ls: ls.__setitem__(0, ls[0].replace("Gaze point Y [DACS px]", "Gaze Y")),
         r"bad\.tsv, line 1: missing column 'Gaze point Y'$"),
        (lambda ls: ls.__setitem__(0, ls[0].replace("Gaze point X [DACS px]", "Gaze point X [MCS norm]")),
         r"line 1: column 'Gaze point X \[MCS norm\]' is not in pixels"),
        (lambda ls: ls.__setitem__(0, ls[0].replace("Recording timestamp [μs]", "Recording timestamp")),
         r"line 1: column 'Recording timestamp' does not say its unit; pass --time-unit"),
        (lambda ls: ls.__setitem__(0, ls[0].replace("[μs]", "[s]", 1)),
         r"line 1: column 'Recording timestamp \[s\]' has unit 's'; expected ms or μs"),
        (lambda ls: set_field(ls, 6, "Gaze point X [DACS px]", "far left"),
         r"bad\.tsv, line 7: column Gaze point X \[DACS px\]: 'far left' is not a number"),
        (lambda ls: set_field(ls, 6, "Gaze point X [DACS px]", "1e30"),
         r"line 7: column Gaze point X \[DACS px\]: '1e30' is not a number"),
        (lambda ls: set_field(ls, 6, "Gaze point Y [DACS px]", "1000000"),
         r"line 7: column Gaze point Y \[DACS px\]: 1e\+06 is outside the valid range"),
        (lambda ls: set_field(ls, 6, "Recording timestamp [μs]", ""),
         r"line 7: sample without a Recording timestamp \[μs\]"),
        (lambda ls: set_field(ls, 9, "Recording timestamp [μs]", "0"),
         r"line 10: Recording timestamp \[μs\] goes backwards"),
        (lambda ls: set_field(ls, 6, "Validity left", "2"),
         r"line 7: column Validity left: '2' is not a validity \(expected Valid or Invalid\)"),
        (lambda ls: set_field(ls, 6, "Gaze point X [DACS px]", "871,5") or set_field(
            ls, 7, "Gaze point Y [DACS px]", "342.5"),
         r"bad\.tsv: a decimal point and a decimal comma in one file"),
        (lambda ls: ls.__setitem__(6, ls[6] + "\textra\tfields"),
         r"line 7: 33 fields, the header has 31"),
        # Cut rows: not padded into a sample without gaze, nor a participant named "".
        (lambda ls: ls.__setitem__(6, "\t".join(ls[6].split("\t")[:18])),
         r"bad\.tsv, line 7: 18 fields, the header has 31$"),
        (lambda ls: ls.__setitem__(6, "\t".join(ls[6].split("\t")[:3])),
         r"bad\.tsv, line 7: 3 fields, the header has 31$"),
        # A mouse row whose empty trailing cells were trimmed (Pro Lab writes them all): the
        # same as a row cut short, which fields went missing is unknown.
        (lambda ls: ls.__setitem__(3, ls[3].rstrip("\t")),
         r"bad\.tsv, line 4: 13 fields, the header has 31$"),
        (lambda ls: set_field(ls, 6, "Sensor", ""),
         r"line 7: row is neither a gaze sample nor an event"),
        (lambda ls: set_field(ls, 2, "Recording resolution width [px]", "19.5"),
         r"line 3: column Recording resolution width \[px\]: 19\.5 is not a screen size"),
    ],
)  # fmt: skip
def test_malformed_exports_name_file_line_and_column(tiny_dataset, tmp_path, edit, message):
    root = _dataset(tiny_dataset, tmp_path)
    path = _edit(tmp_path, edit)
    with pytest.raises(GazedriveError, match=message) as info:
        import_prolab(path, root, CONFIG)
    assert "\n" not in str(info.value)
    assert not (root / "gaze").exists() or not list((root / "gaze").glob("*.parquet"))


def test_a_decimal_comma_is_read_and_another_format_is_named(tmp_path):
    # Pro Lab writes no group separators: 871,5 is a decimal comma (a comma-locale export).
    path = _edit(tmp_path, lambda ls: set_field(ls, 6, "Gaze point X [DACS px]", "871,5"))
    (rec,) = read_prolab(path, CONFIG)
    assert rec.gaze[3, 0] == 871.5  # line 7 is the fourth sample
    asc = tmp_path / "drive.asc"
    asc.write_text("** CONVERTED FROM drive.edf\nMSG 1 hello\nSTART 1 LEFT SAMPLES\n")
    with pytest.raises(GazedriveError, match=r"not a Tobii Pro Lab export .*looks like an EyeLink"):
        read_prolab(asc, CONFIG)
    with pytest.raises(GazedriveError, match=r"empty file"):
        read_prolab(_blank(tmp_path), CONFIG)


def _blank(tmp_path: Path) -> Path:
    path = tmp_path / "blank.tsv"
    path.write_text("\n\n")
    return path


def test_time_unit_option_and_units_in_parentheses(tmp_path):
    columns = [
        c.replace("Recording timestamp [μs]", "Recording timestamp").replace(
            "Gaze point X [DACS px]", "Gaze point X (DACSpx)"
        )
        for c in COLUMNS
    ]
    rows = recording()
    for row in rows:
        row["Recording timestamp"] = row.pop("Recording timestamp [μs]")
        row["Gaze point X (DACSpx)"] = row.pop("Gaze point X [DACS px]", "")
    path = write_export(tmp_path / "old.tsv", [rows], columns)
    with pytest.raises(GazedriveError, match="--time-unit"):
        read_prolab(path, CONFIG)
    (rec,) = read_prolab(path, ProLabImportConfig(time_unit="us"))
    assert rec.t[-1] == pytest.approx(239 / 60, abs=1e-6) and rec.gaze[0, 0] == GAZE_SCREEN[0]


def test_several_participants_and_no_screen_size(tmp_path):
    other = [{**r, "Participant name": "P02"} for r in recording("R9")]
    path = write_export(tmp_path / "two.tsv", [recording(), other])
    with pytest.raises(
        GazedriveError, match=r"2 participants \(P01, P02\); choose one with --participant$"
    ):
        read_prolab(path, CONFIG)
    (rec,) = read_prolab(path, ProLabImportConfig(participant="p02"))
    assert rec.key == "R9" and rec.extra["participant"] == "P02"
    columns = [c for c in COLUMNS if not c.startswith("Recording resolution")]
    (rec,) = read_prolab(write_export(tmp_path / "n.tsv", [recording()], columns), CONFIG)
    with pytest.raises(GazedriveError, match=r"does not say the screen size.*--frame-rect"):
        to_stream(rec, CONFIG, (96, 96), "tobii-prolab")
    stream = to_stream(rec, ProLabImportConfig(frame_rect=RECT), (96, 96), "tobii-prolab")
    assert np.allclose(stream.x[stream.valid], 40.0)


# Property tests: a well-formed export, damaged by Hypothesis, parses to well-formed data or
# stops with a one-line GazedriveError; never another exception, never garbage accepted. The
# default run draws a few hundred examples; ``pytest -m slow`` draws 10,000 per property.
FAST = settings(
    max_examples=200,
    deadline=None,
    database=None,  # nothing written into the work tree
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
SLOW = settings(FAST, max_examples=10_000)
PROP_CONFIG = ProLabImportConfig(markers={"start": "RecordingStart"}, frame_rect=RECT)
HOSTILE = [
    "", " ", "nan", "inf", "-inf", "1e30", "1e400", "100001", "-1", "0x10", "1,5", "1.5",
    "1,234.5", "١٢٣", "１２３", "Valid", "Invalid", "valid", "2", "Eye Tracker", "Mouse",
    "KeyboardEvent", "EyesNotFound", "9" * 40, "\x00", "\u2028", "\r", "é", "P02", "R2",
]  # fmt: skip


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("prolab_props")


@st.composite
def damaged_export(draw) -> bytes:
    """A short export (one or two recordings), then hostile fields, cut, moved or copied
    rows, a renamed or dropped column; now and then byte-level damage."""
    recordings = [recording("R1", seconds=0.2)]
    if draw(st.integers(0, 4)) == 0:
        recordings.append(recording("R2", seconds=0.2))
    columns = list(COLUMNS)
    if draw(st.integers(0, 9)) == 0:
        i = draw(st.integers(0, len(columns) - 1))
        columns[i] = draw(st.sampled_from(["", "Gaze point X", "Sensor", columns[i][:5]]))
    rows = [[row.get(c, "") for c in COLUMNS] for rows in recordings for row in rows]
    field_text = st.text(max_size=6).map(lambda t: t.replace("\t", "").replace("\n", ""))
    for _ in range(draw(st.integers(0, 4))):
        r, c = draw(st.integers(0, len(rows) - 1)), draw(st.integers(0, len(COLUMNS) - 1))
        rows[r][c] = draw(st.one_of(st.sampled_from(HOSTILE), field_text))
    for _ in range(draw(st.integers(0, 2))):
        i, j = draw(st.integers(0, len(rows) - 1)), draw(st.integers(0, len(rows) - 1))
        action = draw(st.sampled_from(["cut", "swap", "copy"]))
        if action == "cut":
            rows[i] = rows[i][: draw(st.integers(0, len(COLUMNS) + 2))]
        elif action == "swap":
            rows[i], rows[j] = rows[j], rows[i]
        else:
            rows.insert(j, list(rows[i]))
    text = "\r\n".join("\t".join(r) for r in [columns, *rows]) + "\r\n"
    data = bytearray(text.encode(draw(st.sampled_from(["utf-8", "utf-8-sig", "utf-16"]))))
    if draw(st.integers(0, 4)) == 0:
        for _ in range(draw(st.integers(1, 4))):
            at = draw(st.integers(0, len(data)))
            data[at : at + draw(st.integers(0, 3))] = draw(st.binary(max_size=3))
    return bytes(data)


def check_export(path: Path) -> None:
    """The property: bounded, ordered recordings and checked streams, or one-line errors."""
    recordings = read_or_refused(lambda: read_prolab(path, PROP_CONFIG), path)
    if recordings is None:
        return
    assert recordings
    for rec in recordings:
        assert len(rec.t) and np.isfinite(rec.t).all() and (np.diff(rec.t) >= 0).all()
        assert np.isfinite(rec.gaze[rec.valid]).all()
        assert (np.abs(rec.gaze[rec.valid]) <= 100_000).all()
        assert rec.screen_size is None or all(1 <= v <= 100_000 for v in rec.screen_size)
        stream_or_refused(lambda r=rec: to_stream(r, PROP_CONFIG, (96, 96), "tobii-prolab"))


@FAST
@given(damaged_export())
def test_damaged_exports_parse_to_valid_data_or_a_gazedrive_error(workdir, data):
    check_damaged(workdir, data, ".tsv", check_export)


@pytest.mark.slow
@SLOW
@given(damaged_export())
def test_damaged_exports_parse_to_valid_data_or_a_gazedrive_error_10k(workdir, data):
    check_damaged(workdir, data, ".tsv", check_export)


NUMERIC = ["Recording timestamp [μs]", "Gaze point X [DACS px]", "Gaze point Y [DACS px]"]
NOT_NUMBERS = st.one_of(
    st.sampled_from(["nan", "inf", "1e5", "0x10", "١٢٣", "--1", "+", "-", "x", "1.2.3", "1 2"]),
    # no tab or line break: those would split the field or the row, not damage the number
    st.text(min_size=1, max_size=6).map(lambda t: re.sub(r"[\t\r\n]", "", t).strip()),
).filter(lambda t: t != "" and not re.fullmatch(r"[+-]?(\d+([.,]\d+)?|[.,]\d+)", t))


def _garbage_refused(workdir: Path, k: int, column: str, token: str) -> None:
    rows = recording("R1", seconds=0.2)
    samples = [r for r in rows if r.get("Sensor") == "Eye Tracker" and r.get(column) != ""]
    samples[k % len(samples)][column] = token
    path = write_export(workdir / "garbage.tsv", [rows])
    with pytest.raises(GazedriveError, match=rf"line \d+: column {re.escape(column)}: ") as info:
        read_prolab(path, PROP_CONFIG)
    assert "\n" not in str(info.value)


@FAST
@given(st.integers(0, 99), st.sampled_from(NUMERIC), NOT_NUMBERS)
def test_a_non_number_in_a_sample_is_always_refused(workdir, k, column, token):
    _garbage_refused(workdir, k, column, token)


@pytest.mark.slow
@SLOW
@given(st.integers(0, 99), st.sampled_from(NUMERIC), NOT_NUMBERS)
def test_a_non_number_in_a_sample_is_always_refused_10k(workdir, k, column, token):
    _garbage_refused(workdir, k, column, token)


def test_two_recordings_mapped_to_one_episode_are_refused(tiny_dataset, tmp_path, capsys):
    root = _dataset(tiny_dataset, tmp_path)
    path = write_export(tmp_path / "e.tsv", [recording("Recording1"), recording("Recording2")])
    argv = ["gaze", "import-prolab", str(path), "--episodes", str(root)]
    assert main([*argv, "--map", "Recording1=0", "--map", "Recording2=0"]) == 2
    err = capsys.readouterr().err
    assert (
        f"{path}: --map: recordings 'Recording1' and 'Recording2' both map to episode 0; "
        "expected one recording per episode"
    ) in err
    assert "\n" not in err.strip() and not (root / "gaze").exists()  # nothing written
    assert main([*argv, "--map", "Recording1=0", "--map", "Recording2=3"]) == 0
    assert stream_episodes(root) == [0, 3]


def test_a_blank_participant_name_is_shown_as_empty(tmp_path):
    rows = recording()
    sample = next(r for r in rows if r.get("Sensor") == "Eye Tracker")
    sample["Participant name"] = ""  # a full-width row whose cell is empty
    path = write_export(tmp_path / "blank.tsv", [rows])
    with pytest.raises(GazedriveError, match=r"2 participants \('', P01\); choose one with "):
        read_prolab(path, CONFIG)


@st.composite
def cut_rows(draw) -> tuple[bytes, int, int]:
    """An export with one or more data rows cut to fewer fields than the header; the line
    number and field count of the first cut row."""
    rows = [[row.get(c, "") for c in COLUMNS] for row in recording("R1", seconds=0.2)]
    cuts = draw(st.lists(st.integers(0, len(rows) - 1), min_size=1, max_size=3, unique=True))
    for i in cuts:  # at least the timestamp stays, so the line is not blank
        rows[i] = rows[i][: draw(st.integers(1, len(COLUMNS) - 1))]
    newline = draw(st.sampled_from(["\r\n", "\n"]))
    text = newline.join("\t".join(r) for r in [COLUMNS, *rows]) + newline
    first = min(cuts)
    return text.encode(draw(st.sampled_from(["utf-8", "utf-16"]))), first + 2, len(rows[first])


def _cut_refused(workdir: Path, case: tuple[bytes, int, int]) -> None:
    data, line, fields = case
    path = workdir / "cut.tsv"
    path.write_bytes(data)
    with pytest.raises(GazedriveError) as info:
        read_prolab(path, PROP_CONFIG)
    assert str(info.value) == f"{path}, line {line}: {fields} fields, the header has 31"


@FAST
@given(cut_rows())
def test_any_row_with_fewer_fields_than_the_header_is_refused_by_line(workdir, case):
    _cut_refused(workdir, case)


@pytest.mark.slow
@SLOW
@given(cut_rows())
def test_any_row_with_fewer_fields_than_the_header_is_refused_by_line_10k(workdir, case):
    _cut_refused(workdir, case)
