"""The gaze verbs through gazedrive.cli.main, on a copy of what collect wrote."""

from __future__ import annotations

import numpy as np
import pytest

from fixtures.datasets import copy_dataset
from fixtures.ogama import RECT, trial_data, write_text
from gazedrive.cli import build_parser, main
from gazedrive.data.salmaps import SalmapsReader
from gazedrive.gaze.stream import stream_episodes


def test_synth_sync_salmaps_on_collected_data(tiny_dataset, tmp_path, capsys):
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    assert main(["gaze", "synth", str(root), "--no-progress"]) == 0
    assert stream_episodes(root) == tiny_dataset.episode_indices()
    assert main(["sync", str(root), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "weights 1, 0.8, 0.64, 0.512, 0.41" in out and "frames with gaze" in out
    figure = tmp_path / "check.png"
    assert main(["salmaps", str(root), "--figure", str(figure), "--no-progress"]) == 0
    assert figure.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    maps = SalmapsReader(root)
    assert (maps.folder / "overview.png").is_file()
    assert maps.episode_indices() == tiny_dataset.episode_indices()
    arrays = maps.load(0)
    assert arrays.maps.shape == (150, 96, 96) and arrays.valid.mean() > 0.9
    # Synthetic gaze lands on the road ahead: the maps peak where the gaze is.
    i = int(np.flatnonzero(arrays.valid)[0])
    peak = np.unravel_index(arrays.maps[i].argmax(), (96, 96))
    assert (
        abs(peak[1] + 0.5 - arrays.gaze[i, 0]) <= 0.5
        and abs(peak[0] + 0.5 - arrays.gaze[i, 1]) <= 0.5
    )
    # Running synth again without --overwrite is refused with a one-line error, exit 2.
    assert main(["gaze", "synth", str(root), "--no-progress"]) == 2
    assert "--overwrite" in capsys.readouterr().err
    # A damaged sync file stops salmaps in one line naming it and the column, as check does.
    import pyarrow as pa
    import pyarrow.parquet as pq

    synced = next((root / "sync").glob("*/ep_000002.parquet"))
    table = pq.read_table(synced)
    bad = table.set_column(table.schema.get_field_index("x"), "x", pa.array(["None"] * 150))
    pq.write_table(bad, synced)
    assert main(["salmaps", str(root), "--no-progress", "--sigma", "0.1"]) == 2
    err = capsys.readouterr().err
    assert f"{synced}: column 'x' is str; expected float32" in err and err.count("\n") == 1
    pq.write_table(table.drop(["valid"]), synced)
    assert main(["salmaps", str(root), "--no-progress", "--sigma", "0.1"]) == 2
    assert f"{synced}: missing column(s) valid" in capsys.readouterr().err


def test_import_ogama_verb(tiny_dataset, tmp_path, capsys):
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    export = write_text(tmp_path / "export.txt", [trial_data(1), trial_data(2)], sep=";")
    rect = ",".join(f"{v:g}" for v in RECT)
    argv = [
        "gaze",
        "import-ogama",
        str(export),
        "--episodes",
        str(root),
        "--frame-rect",
        rect,
        "--marker-key",
        "start=F5",
        "--marker-key",
        "end=F6",
        "--map",
        "1=3",
        "--map",
        "2=4",
    ]
    assert main(argv) == 0
    assert stream_episodes(root) == [3, 4]
    assert (
        main(
            [
                "gaze",
                "import-ogama",
                str(export),
                "--episodes",
                str(root),
                "--frame-rect",
                rect,
                "--subject",
                "nobody",
            ]
        )
        == 2
    )
    assert "no subject 'nobody' (subjects: P01)" in capsys.readouterr().err


def test_drive_has_human_as_one_mode():
    parser = build_parser()
    args = parser.parse_args(["drive", "--human", "--out", "x"])
    assert args.human and args.scale is None  # chosen from the frame size when driving
    from gazedrive.gaze.live.window import default_scale

    assert default_scale(96) == 6  # a 576-px view of 96-px frames
    with pytest.raises(SystemExit):
        parser.parse_args(["drive", "--out", "x"])  # a mode is required


@pytest.mark.parametrize(
    "verb, maps, said",
    [
        ("import-ogama", ["1=0", "1=1"], "--map: trial 1 is mapped twice (0 and 1)"),
        ("import-ogama", ["x=0"], "--map x=0: expected TRIAL=EPISODE with whole numbers"),
        ("import-prolab", ["R1=0", "R1=2"], "--map: recording R1 is mapped twice (0 and 2)"),
        ("import-eyelink", ["1=a"], "--map 1=a: expected BLOCK=EPISODE with a whole episode"),
    ],
)
def test_a_map_key_given_twice_or_malformed_is_refused_before_reading(
    tmp_path, capsys, verb, maps, said
):
    argv = ["gaze", verb, str(tmp_path / "never-read"), "--episodes", str(tmp_path / "ds")]
    argv += ["--frame-rect", "0,0,96,96"] if verb == "import-ogama" else []
    for m in maps:
        argv += ["--map", m]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert said in err and err.count("\n") == 1, err
    assert not any(tmp_path.iterdir())


def test_synth_refuses_to_mix_settings_under_one_gaze_config(tiny_dataset, tmp_path, capsys):
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    assert main(["gaze", "synth", str(root), "--episodes", "0,4", "--no-progress"]) == 0
    config = (root / "gaze" / "config.json").read_text()
    # Other settings for episode 1 would leave config.json describing only some streams.
    argv = ["gaze", "synth", str(root), "--episodes", "1", "--seed", "5", "--no-progress"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "episode(s) 0, 4 hold gaze of another source or settings" in err, err
    assert (root / "gaze" / "config.json").read_text() == config
    assert stream_episodes(root) == [0, 4]
    # The same settings add episode 1; every episode with --overwrite may change them.
    assert main(["gaze", "synth", str(root), "--episodes", "1", "--no-progress"]) == 0
    assert main(["gaze", "synth", str(root), "--seed", "5", "--overwrite", "--no-progress"]) == 0
    assert '"seed": 5' in (root / "gaze" / "config.json").read_text()
