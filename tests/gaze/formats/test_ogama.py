"""OGAMA import: text exports (tab and ;), the real SQLite template, and malformed input."""

from __future__ import annotations

import shutil
import sqlite3
from pathlib import Path

import numpy as np
import pytest

from fixtures.datasets import copy_dataset
from fixtures.ogama import (
    COLUMNS,
    GAZE_FRAME,
    RECT,
    T0,
    TEMPLATE,
    trial_data,
    write_db,
    write_text,
)
from gazedrive.cli import main
from gazedrive.data.salmaps import SalmapsReader
from gazedrive.errors import GazedriveError
from gazedrive.gaze.formats.ogama import OgamaImportConfig, import_ogama, read_recordings, to_stream
from gazedrive.gaze.maps.saliency import SaliencyConfig, salmaps_dataset
from gazedrive.gaze.stream import read_stream
from gazedrive.gaze.sync.dataset import SyncConfig, load_sync, sync_dataset

CONFIG = OgamaImportConfig(frame_rect=RECT)


def test_tab_and_semicolon_exports_give_the_same_stream(tmp_path):
    tab = write_text(tmp_path / "tab.txt", [trial_data()])
    semi = write_text(tmp_path / "semi.txt", [trial_data()], sep=";", comma=True)
    streams = []
    for path in (tab, semi):
        recordings, source = read_recordings(path)
        assert source == "ogama-text" and len(recordings) == 1
        streams.append(to_stream(recordings[0], CONFIG, (96, 96), source))
    a, b = streams
    np.testing.assert_array_equal(a.t, b.t)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.valid, b.valid)
    # Event rows are not samples: 240 samples at 60 Hz over 4 s; 12 blink samples invalid.
    assert len(a) == 240 and int((~a.valid).sum()) == 12
    assert np.allclose(a.x[a.valid], 40.0) and np.allclose(a.y[a.valid], 30.0)
    # Markers: TrialStartTime + EventTime, in seconds; the mouse click is not a marker.
    assert a.markers == {"start": 500.5, "end": 503.48}
    assert a.t[0] == 500.0 and a.rate_hz == pytest.approx(60.0, rel=0.05)


def _roundtrip(tiny_dataset, tmp_path, source: Path) -> Path:
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    written = import_ogama(source, root, OgamaImportConfig(frame_rect=RECT, episode_map={1: 2}))
    assert list(written) == [2]
    sync = SyncConfig()
    sync_dataset(root, sync, progress=False)
    points = load_sync(root, sync.config_hash(), 2)
    # Blink at sim 1.0–1.2 s: frames whose latest valid sample is older than 100 ms lose gaze.
    blind = points["frame_index"].between(56, 59)
    assert not points["valid"][blind].any()
    seen = points["frame_index"].between(0, 50) | points["frame_index"].between(66, 149)
    assert points["valid"][seen].all()
    np.testing.assert_allclose(points.loc[seen, ["x", "y"]], np.tile(GAZE_FRAME, (seen.sum(), 1)))
    salmaps_dataset(root, SaliencyConfig(sync_hash=sync.config_hash()), progress=False)
    maps = SalmapsReader(root).load(2).maps
    # (40, 30) is the corner shared by pixels [29..30, 39..40]: the four share the peak.
    assert maps[10, 29:31, 39:41].min() == maps[10].max()
    assert not maps[57].any()
    return root


def test_text_export_round_trips_through_sync_and_maps(tiny_dataset, tmp_path):
    _roundtrip(tiny_dataset, tmp_path, write_text(tmp_path / "s.txt", [trial_data()]))


def test_sqlite_project_round_trips_and_matches_the_text_export(tiny_dataset, tmp_path):
    db = write_db(tmp_path / "project.db", [trial_data()])
    root = _roundtrip(tiny_dataset, tmp_path, db)
    from_db = read_stream(root, 2)
    assert from_db.source == "ogama-db" and from_db.extra["trial_name"] == "drive1"
    recordings, _ = read_recordings(write_text(tmp_path / "s.txt", [trial_data()]))
    from_text = to_stream(recordings[0], CONFIG, (96, 96), "ogama-text")
    np.testing.assert_array_equal(from_db.t, from_text.t)
    np.testing.assert_array_equal(from_db.x, from_text.x)
    assert from_db.markers == from_text.markers


def _no_output(root: Path) -> bool:
    return not list((root / "gaze").glob("*.parquet")) if (root / "gaze").exists() else True


def _malformed(tmp_path: Path, lines_edit) -> Path:
    path = write_text(tmp_path / "bad.txt", [trial_data(1), trial_data(2)])
    lines = path.read_text().splitlines()
    lines_edit(lines)
    path.write_text("\n".join(lines) + "\n")
    return path


def set_field(lines: list[str], index: int, column: str, value: str) -> None:
    fields = lines[index].split("\t")
    fields[COLUMNS.index(column)] = value
    lines[index] = "\t".join(fields)


# Lines: 1-2 comments, 3 header, 4-246 trial 1 (240 samples, 3 events), 247- trial 2.
@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda ls: ls.__setitem__(2, ls[2].replace("GazePosY", "GazeY")),
            r"bad.txt, line 3: missing column\(s\) GazePosY",
        ),
        (
            lambda ls: set_field(ls, 9, "GazePosX", "far left"),
            r"bad.txt, line 10: column GazePosX: 'far left' is not a number",
        ),
        (
            lambda ls: set_field(ls, 9, "Time", "12:00:01"),
            r"bad.txt, line 10: column Time: '12:00:01' is not a number",
        ),
        # In trial 2, after trial 1 parsed fine: a sample earlier than the one before it.
        (lambda ls: set_field(ls, 300, "Time", str(T0)), r"bad.txt, line 301: Time goes backwards"),
        (
            lambda ls: ls.__setitem__(5, ls[5] + "\textra\tfields"),
            r"bad.txt, line 6: 30 fields, the header has 27",
        ),
    ],
)
def test_malformed_text_names_file_and_line_and_writes_nothing(
    tiny_dataset, tmp_path, edit, message
):
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    path = _malformed(tmp_path, edit)
    with pytest.raises(GazedriveError, match=message):
        import_ogama(path, root, CONFIG)
    assert _no_output(root)


def test_empty_file_and_missing_markers_and_subjects(tiny_dataset, tmp_path):
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    empty = tmp_path / "empty.txt"
    empty.write_text("# only a comment\n\n")
    with pytest.raises(GazedriveError, match=r"empty\.txt: empty file"):
        import_ogama(empty, root, CONFIG)
    no_keys = tmp_path / "nokeys.txt"
    write_text(no_keys, [trial_data()])
    with pytest.raises(GazedriveError, match=r"no event 'F9' \(start\).*--marker-key"):
        import_ogama(no_keys, root, OgamaImportConfig(frame_rect=RECT, markers={"start": "F9"}))
    both = tmp_path / "both.txt"
    write_text(both, [trial_data()])
    with both.open("a") as fh:
        fh.write(
            write_text(tmp_path / "p2.txt", [trial_data()], subject="P02")
            .read_text()
            .split("\n", 3)[3]
        )
    with pytest.raises(GazedriveError, match=r"2 subjects .*--subject"):
        import_ogama(both, root, CONFIG)
    assert _no_output(root)
    written = import_ogama(both, root, OgamaImportConfig(frame_rect=RECT, subject="p02"))
    assert list(written) == [0] and read_stream(root, 0).extra["subject"] == "P02"


def test_database_without_the_subject_table_or_with_text_in_numbers(tiny_dataset, tmp_path):
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    db = write_db(tmp_path / "p.db", [trial_data()], subject="P02", table="SomeoneRawdata")
    with pytest.raises(
        GazedriveError,
        match=r"p.db: table 'P02Rawdata' does not exist \(subject "
        r"tables: SomeoneRawdata\)",
    ):
        import_ogama(db, root, CONFIG)
    db = write_db(tmp_path / "q.db", [trial_data()])
    con = sqlite3.connect(db)
    con.execute("update P01Rawdata set GazePosX = 'n/a' where ID = 3")
    con.commit()
    con.close()
    with pytest.raises(
        GazedriveError, match=r"q\.db, table P01Rawdata, row ID 3: column GazePosX: 'n/a'"
    ):
        import_ogama(db, root, CONFIG)
    not_db = tmp_path / "x.db"
    not_db.write_bytes(b"SQLite format 3\x00" + b"\x00" * 100)
    with pytest.raises(GazedriveError, match=r"x\.db"):
        import_ogama(not_db, root, CONFIG)
    assert _no_output(root)


def n4(value: float, culture: str = "en-US", decimals: int = 4) -> str:
    """.NET's N4 (or N<decimals>) in en-US or de-DE: group separators and fixed decimals."""
    text = f"{value:,.{decimals}f}"
    return text.translate(str.maketrans(",.", ".,")) if culture == "de-DE" else text


BIG_RECT = (1000.0, 600.0, 768.0, 768.0)  # a frame shown right of x = 1000 on a wide screen


@pytest.mark.parametrize("culture", ["en-US", "de-DE"])
@pytest.mark.parametrize("sep", ["\t", ";"])
def test_n4_numbers_with_group_separators_are_read_in_both_cultures(tmp_path, culture, sep):
    # Gaze at frame (40, 30) → screen (1320, 840): written 1,320.0000 or 1.320,0000.
    trial, samples, events = trial_data()
    samples = [(t, p, x + 900.0 if x else x, y + 550.0 if y else y) for t, p, x, y in samples]
    path = write_text(
        tmp_path / "n4.txt", [(trial, samples, events)], sep=sep, number=lambda v: n4(v, culture)
    )
    text = path.read_text()
    assert ("1,320.0000" if culture == "en-US" else "1.320,0000") in text
    (rec,), source = read_recordings(path)
    assert rec.gaze[0].tolist() == [1320.0, 840.0] and rec.pupil[0].tolist() == [3.25, 3.25]
    stream = to_stream(rec, OgamaImportConfig(frame_rect=BIG_RECT), (96, 96), source)
    assert np.allclose(stream.x[stream.valid], 40.0) and np.allclose(stream.y[stream.valid], 30.0)
    assert int((~stream.valid).sum()) == 12  # the blink (0,0) is still a blink


def test_a_culture_the_file_does_not_settle_or_two_cultures_are_refused(tmp_path):
    trial, samples, events = trial_data()
    whole = [(t, 3.0, 1234.0, 1500.0) for t, _, _, _ in samples]  # every number like 1,234
    ambiguous = write_text(
        tmp_path / "amb.txt", [(trial, whole, events)], number=lambda v: n4(v, decimals=0)
    )
    with pytest.raises(
        GazedriveError,
        match=r"amb\.txt, line 4: column GazePosX: '1,234' is 1234 in en-US but 1\.234 in "
        r"de-DE, and no number in the file tells which culture exported it; expected",
    ):
        read_recordings(ambiguous)
    # The same file with one pupil written with decimals (3.25) settles it: en-US.
    settled = [*whole[:5], (whole[5][0], 3.25, 1234.0, 1500.0), *whole[6:]]
    path = write_text(
        tmp_path / "settled.txt",
        [(trial, settled, events)],
        number=lambda v: n4(v, decimals=0 if v != 3.25 else 2),
    )
    (rec,), _ = read_recordings(path)
    assert rec.gaze[0].tolist() == [1234.0, 1500.0] and rec.pupil[5].tolist() == [3.25, 3.25]
    mixed = iter([n4(1234.5, "en-US"), n4(1234.5, "de-DE")] * 1000)
    path = write_text(tmp_path / "mixed.txt", [trial_data()], number=lambda v: next(mixed))
    with pytest.raises(
        GazedriveError,
        match=r"mixed\.txt: numbers in two cultures: line 4, column PupilDiaX: '1,234\.5000' is "
        r"en-US \(1,234\.5\) but line 4, column PupilDiaY: '1\.234,5000' is de-DE .*expected "
        r"one culture in the whole file",
    ):
        read_recordings(path)


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("TrialSequence", "inf", r"column TrialSequence: 'inf' is not a number"),
        ("TrialSequence", "1e20", r"column TrialSequence: '1e20' is outside the valid range \(expected a whole trial"),
        ("TrialSequence", "1.5", r"column TrialSequence: '1.5' is not a whole number \(expected a whole trial"),
        ("TrialSequence", "-1", r"column TrialSequence: '-1' is outside the valid range"),
        ("TrialSequence", " ", r"empty TrialSequence"),
        ("GazePosX", "1e30", r"column GazePosX: '1e30' is outside the valid range \(expected "
         r"screen pixels within ±100000\)"),
        ("GazePosY", "-Infinity", r"column GazePosY: '-Infinity' is not a number"),
        ("Time", "1e300", r"column Time: '1e300' is outside the valid range \(expected a time"),
        ("Time", "nan", r"column Time: 'nan' is not a number"),
        ("PupilDiaX", "1e999", r"column PupilDiaX: '1e999' is outside the valid range"),
    ],
)  # fmt: skip
def test_non_finite_and_absurd_numbers_are_refused_by_line_and_column(
    tmp_path, column, value, message
):
    path = _malformed(tmp_path, lambda ls: set_field(ls, 9, column, value))
    with pytest.raises(GazedriveError, match=r"bad\.txt, line 10: " + message) as info:
        read_recordings(path)
    assert "\n" not in str(info.value)


def test_nan_gaze_is_a_lost_sample_and_a_marker_without_time_is_named(tmp_path):
    path = _malformed(tmp_path, lambda ls: set_field(ls, 9, "GazePosX", "NaN"))
    recordings, source = read_recordings(path)
    stream = to_stream(recordings[0], CONFIG, (96, 96), source)
    assert not stream.valid[6] and stream.valid[5]  # line 10 is sample 6 of trial 1
    # Line 244 is trial 1's F5 key press; with its EventTime emptied the marker has no time.
    path = _malformed(tmp_path, lambda ls: set_field(ls, 243, "EventTime", ""))
    recordings, source = read_recordings(path)
    with pytest.raises(GazedriveError, match=r"line 244: key F5 has no EventTime"):
        to_stream(recordings[0], CONFIG, (96, 96), source)


def test_database_numbers_are_range_checked_too(tmp_path):
    db = write_db(tmp_path / "r.db", [trial_data()])
    con = sqlite3.connect(db)
    con.execute("update P01Rawdata set GazePosY = 1e30 where ID = 4")
    con.commit()
    con.close()
    with pytest.raises(
        GazedriveError,
        match=r"r\.db, table P01Rawdata, row ID 4: column GazePosY: '1e\+30' is outside",
    ):
        read_recordings(db)


@pytest.mark.parametrize("rect", [(0, 0, float("nan"), 96), (0, float("inf"), 96, 96)])
def test_frame_rect_must_be_finite(rect):
    with pytest.raises(ValueError, match="frame_rect"):
        OgamaImportConfig(frame_rect=rect)


@pytest.mark.parametrize(
    ("sql", "message"),
    [
        ("update P01Rawdata set TrialSequence = '' where ID = 5", r"row ID 5: empty TrialSequence"),
        ("update P01Rawdata set Time = '' where ID = 6", r"row ID 6: sample without a Time"),
        ("update Trials set TrialStartTime = 'soon' where ID = 1",
         r"table Trials, row ID 1: column TrialStartTime: 'soon' is not a number"),
        ("update TrialEvents set EventTime = 1e300 where ID = 1",
         r"TrialEvents row ID 1: column EventTime: '1e\+300' is outside the valid range"),
    ],
)  # fmt: skip
def test_database_values_of_the_wrong_kind_are_named(tmp_path, sql, message):
    db = write_db(tmp_path / "k.db", [trial_data()])
    con = sqlite3.connect(db)
    con.execute(sql)
    con.commit()
    con.close()
    with pytest.raises(GazedriveError, match=message):
        read_recordings(db)


def test_database_text_fields_stored_as_blobs_or_numbers_are_read_as_text(tmp_path):
    db = write_db(tmp_path / "b.db", [trial_data()])
    con = sqlite3.connect(db)
    con.execute("update TrialEvents set EventParam = ? where EventParam = 'Left'", (b"\xffL",))
    con.execute("update Trials set TrialName = 42")
    con.commit()
    con.close()
    (rec,), source = read_recordings(db)
    assert rec.trial_name == "42" and "\ufffdL" in rec.events["param"].tolist()
    assert to_stream(rec, CONFIG, (96, 96), source).markers == {"start": 500.5, "end": 503.48}


def test_two_trials_mapped_to_one_episode_are_refused(tiny_dataset, tmp_path, capsys):
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    export = write_text(tmp_path / "s.txt", [trial_data(1), trial_data(2)])
    rect = ",".join(f"{v:g}" for v in RECT)
    argv = ["gaze", "import-ogama", str(export), "--episodes", str(root), "--frame-rect", rect]
    assert main([*argv, "--map", "1=0", "--map", "2=0"]) == 2
    assert (
        f"{export}: --map: trials '1' and '2' both map to episode 0; expected one trial per episode"
        in capsys.readouterr().err
    )
    assert _no_output(root)
    # The same trial under two spellings would be one key with two episodes.
    with pytest.raises(ValueError, match="names a trial twice"):
        OgamaImportConfig(frame_rect=RECT, episode_map={1: 0, "01": 1})


def test_an_empty_project_database_says_it_holds_no_recordings(tiny_dataset, tmp_path):
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    empty = tmp_path / "og_empty.db"
    shutil.copyfile(TEMPLATE, empty)  # OGAMA's own template: nobody recorded yet
    for subject in ("", "P01"):
        with pytest.raises(GazedriveError) as info:
            import_ogama(empty, root, OgamaImportConfig(frame_rect=RECT, subject=subject))
        assert str(info.value) == (
            f"{empty}: the database holds no recordings (table Subjects is empty); expected an "
            "OGAMA project with at least one recorded or imported subject"
        )
    assert _no_output(root)
