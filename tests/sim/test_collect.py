"""`gazedrive collect` and `gazedrive info` from the command line, as a user runs them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from gazedrive.cli import main
from gazedrive.data.reader import DatasetReader


def run_cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "gazedrive.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_collect_in_parallel_then_info(tmp_path, capsys):
    out = tmp_path / "demo"
    code = main(
        [
            "collect",
            "--episodes",
            "3",
            "--workers",
            "2",
            "--max-steps",
            "60",
            "--out",
            str(out),
            "--no-progress",
        ]
    )
    assert code == 0
    reader = DatasetReader(out)
    assert reader.episode_indices() == [0, 1, 2]
    assert (reader.episodes["length"] == 60).all()
    assert main(["info", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "episodes     3" in printed and "frames       180" in printed


def test_parallel_collection_matches_serial(tmp_path):
    for name, workers in (("serial", "1"), ("parallel", "2")):
        assert (
            main(
                [
                    "collect",
                    "--episodes",
                    "2",
                    "--workers",
                    workers,
                    "--max-steps",
                    "40",
                    "--noise",
                    "0.3",
                    "--out",
                    str(tmp_path / name),
                    "--no-progress",
                ]
            )
            == 0
        )
    a, b = DatasetReader(tmp_path / "serial"), DatasetReader(tmp_path / "parallel")
    for i in (0, 1):
        assert np.array_equal(a.load_frames(i), b.load_frames(i))
        assert a.load_table(i).equals(b.load_table(i))


def test_noise_perturbs_execution_but_not_labels(tmp_path):
    assert (
        main(
            [
                "collect",
                "--episodes",
                "1",
                "--max-steps",
                "80",
                "--noise",
                "0.3",
                "--out",
                str(tmp_path / "n"),
                "--no-progress",
            ]
        )
        == 0
    )
    t = DatasetReader(tmp_path / "n").load_table(0)
    assert not np.allclose(t.steer, t.exec_steer)
    assert np.array_equal(t.gas, t.exec_gas)


def test_bad_input_gives_one_line_errors(tmp_path):
    for args, expected in (
        (["--episodes", "0"], "expected a number > 0"),
        (["--episodes", "-3"], "expected a number > 0"),
        (["--noise", "-1"], "--noise -1: expected a number in [0, 10]"),
    ):
        r = run_cli("collect", "--out", str(tmp_path / "x"), *args)
        assert r.returncode != 0 and expected in r.stderr, r.stderr
        assert "Traceback" not in r.stderr
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    if os.geteuid() == 0:  # root ignores permission bits: use a path under a file instead
        target = tmp_path / "file"
        target.write_text("")
        out = target / "sub"
    else:
        out = locked / "sub"
    r = run_cli("collect", "--episodes", "1", "--max-steps", "5", "--out", str(out))
    assert r.returncode == 2 and "error:" in r.stderr and str(out) in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_existing_output_is_refused_and_kept(tmp_path):
    out = tmp_path / "ds"
    assert (
        main(
            ["collect", "--episodes", "1", "--max-steps", "20", "--out", str(out), "--no-progress"]
        )
        == 0
    )
    before = (out / "frames" / "ep_000000.npz").read_bytes()
    r = run_cli("collect", "--episodes", "1", "--max-steps", "20", "--out", str(out))
    assert r.returncode == 2 and "--resume" in r.stderr and "--overwrite" in r.stderr
    assert (out / "frames" / "ep_000000.npz").read_bytes() == before
    r = run_cli("collect", "--episodes", "1", "--max-steps", "30", "--out", str(out), "--resume")
    assert r.returncode == 2 and "--max-steps 20 → 30" in r.stderr
    other = tmp_path / "notes"
    other.mkdir()
    (other / "thesis.txt").write_text("precious")
    r = run_cli("collect", "--episodes", "1", "--out", str(other), "--overwrite")
    assert r.returncode == 2 and (other / "thesis.txt").read_text() == "precious"


def test_killed_collection_keeps_whole_episodes_and_resumes(tmp_path):
    out = tmp_path / "ds"
    args = [
        sys.executable,
        "-m",
        "gazedrive.cli",
        "collect",
        "--episodes",
        "6",
        "--max-steps",
        "120",
        "--out",
        str(out),
        "--no-progress",
    ]
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and len(list((out / "data").glob("ep_*.parquet"))) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    written = sorted(p.stem for p in (out / "data").glob("ep_*.parquet"))
    assert 2 <= len(written) < 6, written
    reader = DatasetReader(out)
    for name in written:
        ep = reader.load_episode(int(name[3:]))
        assert len(ep.frames) == len(ep.table) == 120
    assert (
        main(
            [
                "collect",
                "--episodes",
                "6",
                "--max-steps",
                "120",
                "--out",
                str(out),
                "--resume",
                "--no-progress",
            ]
        )
        == 0
    )
    reader = DatasetReader(out)
    assert reader.episode_indices() == list(range(6))
    assert not list(Path(out).rglob(".tmp-*"))
    # An episode whose frames file is gone is recorded again on resume, the same as before.
    kept = reader.load_episode(1).frames
    (out / "frames" / "ep_000001.npz").unlink()
    argv = ["collect", "--episodes", "6", "--max-steps", "120", "--out", str(out), "--resume"]
    assert main([*argv, "--no-progress"]) == 0
    assert np.array_equal(DatasetReader(out).load_episode(1).frames, kept)
    # A resume asking for fewer episodes keeps the six, and info.json still counts them.
    argv[2] = "3"
    assert main([*argv, "--no-progress"]) == 0
    assert DatasetReader(out).dataset_info.collect["episodes"] == 6


def test_hood_camera_collection(tmp_path):
    out = tmp_path / "hood"
    assert (
        main(
            [
                "collect",
                "--episodes",
                "1",
                "--max-steps",
                "30",
                "--camera",
                "hood",
                "--frame-size",
                "64",
                "--out",
                str(out),
                "--no-progress",
            ]
        )
        == 0
    )
    reader = DatasetReader(out)
    frames = reader.load_frames(0)
    assert frames.shape == (30, 64, 64, 3)
    assert reader.dataset_info.hud_rows == 0 and reader.dataset_info.camera_params["kind"] == "hood"
    # Sky at the top, road at the bottom centre of a first-person view.
    assert frames[:, 0, :, 2].mean() > frames[:, 0, :, 0].mean() + 40
    bottom = frames[:, -4:, 28:36].reshape(-1, 3).astype(int)
    assert np.all(np.abs(bottom[:, 0] - bottom[:, 1]) < 15)
