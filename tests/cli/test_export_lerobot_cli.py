"""``gazedrive export-lerobot`` through gazedrive.cli.main: what it prints, writes and refuses."""

from __future__ import annotations

import json

import pytest

from fixtures.datasets import copy_dataset
from fixtures.synced import write_ideal_gaze
from gazedrive.cli import build_parser, main


@pytest.fixture(scope="module")
def synced(tiny_dataset, tmp_path_factory):
    root = copy_dataset(tiny_dataset, tmp_path_factory.mktemp("cli-lerobot") / "ds")
    return root, write_ideal_gaze(root, [0, 4]).name


def test_export_with_the_newest_sync(synced, tmp_path, capsys):
    root, sync_hash = synced
    out = tmp_path / "lerobot"
    argv = ["export-lerobot", str(root), str(out), "--images", "--episodes", "4,0", "--no-progress"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert printed == (
        f"{out}: LeRobot dataset v3.0, 2 episodes (train 0:1, test 1:2), 300 frames at 50 fps, "
        f"observation.images.top as PNG images, gaze from sync/{sync_hash}\n"
    )
    info = json.loads((out / "meta/info.json").read_text())
    assert {"gaze.point", "gaze.valid"} <= set(info["features"])
    assert json.loads((out / "meta/gazedrive.json").read_text())["gaze"] == f"sync/{sync_hash}"
    assert [p.name for p in tmp_path.iterdir()] == ["lerobot"]  # no lock or temporary left
    # Again into the same folder: refused in one line, exit 2, the export untouched.
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err == (
        f"gazedrive export-lerobot: error: {out}: exists and is not empty; export into a new "
        "folder (or remove this one)\n"
    )
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before


def test_no_gaze_unsynced_and_unknown_sync(synced, tiny_dataset, tmp_path, capsys):
    root, _ = synced
    quick = ["--episodes", "0", "--fps", "10", "--no-progress"]
    assert main(["export-lerobot", str(root), str(tmp_path / "a"), "--no-gaze", *quick]) == 0
    assert "30 frames at 10 fps" in capsys.readouterr().out
    assert "gaze.point" not in (tmp_path / "a/meta/info.json").read_text()
    assert main(["export-lerobot", str(tiny_dataset.root), str(tmp_path / "b"), *quick]) == 0
    printed = capsys.readouterr().out
    assert "as MP4 (libsvtav1), no gaze (the dataset has no sync/ output" in printed
    assert main(["export-lerobot", str(root), str(tmp_path / "c"), "--sync", "nohash", *quick]) == 2
    err = capsys.readouterr().err
    assert "no sync folder matches 'nohash'; have " in err and err.count("\n") == 1
    assert not (tmp_path / "c").exists()
    with pytest.raises(SystemExit) as usage:  # argparse's own refusal: usage and exit 2
        main(["export-lerobot", str(root), str(tmp_path / "d"), "--fps", "0"])
    assert usage.value.code == 2 and "--fps: expected a number > 0" in capsys.readouterr().err


def test_help_teaches_the_layout(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["export-lerobot", "--help"])
    text = capsys.readouterr().out
    for part in (
        "gazedrive export-lerobot runs/demo runs/demo-lerobot",
        "--images",
        "v3.0",
        "meta/info.json",
        "gaze.point",
        "hud_rows",
        "LeRobotDataset",
    ):
        assert part in text
