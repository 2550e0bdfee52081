"""Bad values at the command line: one line, exit 2, and nothing written (issue 12's cases)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from fixtures.datasets import copy_dataset
from gazedrive.cli import main


def test_absurd_collect_noise_is_refused_before_anything_is_written(tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["collect", "--episodes", "1", "--noise", "1e308", "--out", str(out)]) == 2
    assert "--noise 1e+308: expected a number in [0, 10]" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("seed", ["-1", "2147483648"])
def test_drive_refuses_a_seed_outside_the_track_range(tmp_path, capsys, seed):
    assert main(["drive", "--model", str(tmp_path), "--seed", seed, "--max-steps", "5"]) == 2
    err = capsys.readouterr().err
    assert "--seed must be a track seed" in err and err.count("\n") == 1


def test_train_on_a_missing_dataset_creates_no_run_folder(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["train", "driver", "--data", str(tmp_path / "nope"), "--out", str(out)]) == 2
    assert "not a gazedrive dataset" in capsys.readouterr().err
    assert not out.exists()


def test_train_resume_of_a_folder_without_a_run_says_so(tmp_path, capsys):
    out = tmp_path / "no_run"
    assert main(["train", "driver", "--out", str(out), "--resume"]) == 2
    assert f"{out / 'config.json'}: no run to resume there" in capsys.readouterr().err
    assert not out.exists()


def test_a_run_config_that_is_not_an_object_is_named(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps([1, 2]))
    assert main(["train", "driver", "--out", str(run), "--resume"]) == 2
    assert "must be a JSON object, got list" in capsys.readouterr().err
    assert main(["export", str(run), "--out", str(tmp_path / "m.onnx")]) == 2
    assert "must be a JSON object, got list" in capsys.readouterr().err


def test_export_writes_nothing_when_its_check_fails(
    tiny_dataset, tmp_path_factory, tmp_path, capsys
):
    from fixtures.training import salmaps_dataset, trained

    run = trained("model1", salmaps_dataset(tiny_dataset, tmp_path_factory), tmp_path_factory)
    out = tmp_path / "m.onnx"
    assert main(["export", str(run), "--out", str(out), "--tolerance", "-1"]) == 2
    assert "--tolerance must be a finite number" in capsys.readouterr().err
    assert main(["export", str(run), "--out", str(out), "--tolerance", "0"]) == 2
    assert "nothing written" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob(".tmp-*"))


def _cli(*argv: str) -> subprocess.CompletedProcess:
    """The installed command as a user runs it: a fresh process, its exit code and stderr."""
    env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
    return subprocess.run(
        [sys.executable, "-m", "gazedrive.cli", *argv],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )


# Numbers each verb refuses at the command line, before it reads or writes anything: every
# one is a single line naming the option, and exit status 2 (never a traceback).
BOUNDARY_CASES = [
    (["gaze", "synth", "{ds}", "--px-per-degree", "inf"], "--px-per-degree inf"),
    (["gaze", "synth", "{ds}", "--px-per-degree", "1e308"], "--px-per-degree 1e+308"),
    (["gaze", "synth", "{ds}", "--px-per-degree", "1e-308"], "expected a number in [0.1, 1000]"),
    (
        ["gaze", "synth", "{ds}", "--rate", "1e-308"],
        "--rate 1e-308: expected a number in [1, 2000]",
    ),
    (["gaze", "synth", "{ds}", "--rate", "nan"], "--rate nan"),
    (["gaze", "synth", "{ds}", "--rate", "1000"], "at most 400 Hz"),
    (["gaze", "synth", "{ds}", "--seed", "-1"], "--seed -1: expected a whole number ≥ 0"),
    (["gaze", "synth", "{ds}", "--seed", "9" * 25], "must fit in 64 bits"),
    (["gaze", "synth", "{ds}", "--episodes", "0,-1"], "expected episode numbers ≥ 0"),
    (
        ["train", "driver", "--data", "{ds}", "--out", "{tmp}/r", "--split-seed", "-1"],
        "--split-seed -1",
    ),
    (["train", "driver", "--data", "{ds}", "--out", "{tmp}/r", "--lr", "1e308"], "--lr 1e+308"),
    (
        ["train", "driver", "--data", "{ds}", "--out", "{tmp}/r", "--speed-loss-weight", "1e30"],
        "[0, 1000]",
    ),
    (
        ["sync", "{ds}", "--max-drift-ppm", "1e308"],
        "--max-drift-ppm 1e+308: expected a number in (0, 1e+06]",
    ),
    (
        ["sync", "{ds}", "--outlier-radius", "1e308"],
        "--outlier-radius 1e+308: expected a number in (0, 2]",
    ),
    (["salmaps", "{ds}", "--sigma", "1e308"], "--sigma 1e+308: expected a number in (0, 1]"),
    (
        ["dagger", "{ds}", "--out", "{tmp}/d", "--stop-off-road", "1e308"],
        "--stop-off-road 1e+308: expected a number in (0, 1000]",
    ),
    (["export", "{ds}", "--out", "{tmp}/m.onnx", "--opset", "7"], "expected a whole number ≥ 11"),
    (["export", "{ds}", "--out", "{tmp}/m.onnx", "--tolerance", "1e308"], "in [0, 1]"),
    (["export", "{ds}", "--out", "{tmp}/m1.txt"], "--out must name an .onnx file, got '.txt'"),
    (["view", "{ds}", "--episode", "-1"], "expected a whole number ≥ 0"),
    (["view", "{ds}", "--out", "{tmp}"], "is a folder; --out names the file to write"),
    (["view", "{ds}", "--video", "{tmp}"], "is a folder; --video names the file to write"),
    (["drive", "--model", "{ds}", "--episode", "-3"], "expected a whole number ≥ 0"),
    (["drive", "--human", "--out", "{tmp}/h", "--scale", "100000"], "at most 4096"),
    # drive --model: what it would ignore or only refuse after timing backends, refused first
    (["drive", "--model", "{ds}", "--out", "{tmp}/o"], "--out is for --human"),
    (["drive", "--model", "{ds}", "--video", "{tmp}/v.avi"], "must be named .mp4 (H.264) or .gif"),
    (["drive", "--model", "{ds}", "--video-every", "4"], "--video-every needs --video FILE"),
    # a flag of the other mode is refused, not silently ignored
    (["drive", "--model", "{ds}", "--episode", "3"], "--episode is for --human"),
    (["drive", "--human", "--out", "{tmp}/h", "--backend", "torch"], "--backend is for --model"),
    (["drive", "--human", "--out", "{tmp}/h", "--video-every", "3"], "--video-every is for"),
    (
        ["gaze", "import-ogama", "{ds}", "--episodes", "{ds}", "--frame-rect", "0,0,1e-308,96"],
        "in [1, 100000]",
    ),
    (
        ["gaze", "import-prolab", "{ds}", "--episodes", "{ds}", "--frame-rect", "0,0,1e308,96"],
        "in [1, 100000]",
    ),
]


def _fill(argv: list[str], tmp_path) -> list[str]:
    ds = tmp_path / "not-read"  # never opened: the option is refused first
    return [a.replace("{ds}", str(ds)).replace("{tmp}", str(tmp_path)) for a in argv]


def _assert_one_line_refusal(code: int, stderr: str, message: str, tmp_path) -> None:
    lines = stderr.strip().splitlines()
    assert code == 2, stderr
    assert lines[-1].startswith("gazedrive ") and message in lines[-1], stderr
    # one error line; argparse's own refusals print the verb's usage above it
    assert all(line.startswith(("usage:", " ")) for line in lines[:-1]), stderr
    assert "Traceback" not in stderr and not any(tmp_path.iterdir())


@pytest.mark.parametrize("argv, message", BOUNDARY_CASES)
def test_numbers_out_of_range_are_refused_at_the_command_line(tmp_path, capsys, argv, message):
    # The CLI's own entry in this process (a fresh interpreter costs ~4 s of imports a case;
    # the three cases below run as a user runs them, in a process of their own).
    try:
        code = main(_fill(argv, tmp_path))
    except SystemExit as exc:  # argparse's refusals exit from the parser
        code = exc.code
    _assert_one_line_refusal(code, capsys.readouterr().err, message, tmp_path)


@pytest.mark.parametrize("case", [0, 7, 24], ids=["bounds", "64-bit", "mode"])
def test_a_refusal_in_a_fresh_process_is_one_line_and_exit_2(tmp_path, case):
    argv, message = BOUNDARY_CASES[case]
    result = _cli(*_fill(argv, tmp_path))
    _assert_one_line_refusal(result.returncode, result.stderr, message, tmp_path)


@pytest.mark.parametrize(
    "figure, message",
    [
        ("{tmp}", "is a folder"),
        ("{tmp}/a-file/fig.png", "cannot create its folder"),
        ("{tmp}/fig.txt", "expected a file name ending .png"),
    ],
)
def test_salmaps_figure_must_be_a_png_file_that_can_be_written(tmp_path, figure, message):
    (tmp_path / "a-file").write_text("x")
    result = _cli(
        "salmaps", str(tmp_path / "ds"), "--figure", figure.replace("{tmp}", str(tmp_path))
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]  # nothing written


def test_a_closed_pipe_ends_a_verb_quietly(tiny_dataset):
    # `gazedrive info DS | head -1`: the reader is gone before the writer writes (a pipe whose
    # read end is closed), which is a BrokenPipeError in Python: no traceback, exit 141.
    read, write = os.pipe()
    os.close(read)
    try:
        done = subprocess.run(
            [sys.executable, "-m", "gazedrive.cli", "info", str(tiny_dataset.root)],
            stdout=write,
            stderr=subprocess.PIPE,
            text=True,
            timeout=120,
        )
    finally:
        os.close(write)
    assert done.returncode == 141, done.stderr[-2000:]
    assert "Traceback" not in done.stderr and "Exception ignored" not in done.stderr


STARTUP = """
import sys
from gazedrive.cli import main
code = main(sys.argv[1:])
print(code, sorted(m for m in ("torch", "scipy.stats") if m in sys.modules), file=sys.stderr)
"""


def test_a_verb_builds_only_its_own_command_line(tmp_path):
    # `gazedrive collect` neither imports torch nor scipy.stats (a second a start): only the
    # verb named is registered, and the simulator's modules do without torch. --help and a
    # misspelt verb still see every verb.
    def run(*argv: str) -> subprocess.CompletedProcess:
        env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
        command = [sys.executable, "-c", STARTUP, *argv]
        return subprocess.run(command, capture_output=True, text=True, env=env, timeout=120)

    done = run("collect", "--out", str(tmp_path / "ds"), "--episodes", "0")
    assert done.stderr.splitlines()[-2:] == [
        "gazedrive collect: error: --episodes 0: expected a number > 0",
        "2 []",
    ], done.stderr
    assert run("train", "--help").stdout.startswith("usage: gazedrive train")
    listing = run("--help").stdout
    for verb in ("collect", "gaze", "train", "dagger", "study", "export", "export-lerobot"):
        assert f"\n    {verb}" in listing, listing
    misspelt = subprocess.run(
        [sys.executable, "-m", "gazedrive.cli", "colect"], capture_output=True, text=True
    )
    assert misspelt.returncode == 2 and "invalid choice: 'colect'" in misspelt.stderr
    assert "'collect'" in misspelt.stderr and "'export-lerobot'" in misspelt.stderr


def test_an_unknown_option_is_reported_with_the_verbs_usage(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["collect", "--out", "x", "--bogus", "1"])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "usage: gazedrive collect" in err and "unrecognized arguments: --bogus 1" in err
    with pytest.raises(SystemExit):
        main(["train", "driver", "--out", "x", "--bogus"])
    assert (
        "gazedrive train driver: error: unrecognized arguments: --bogus" in capsys.readouterr().err
    )


def test_evaluate_and_report_say_what_they_were_handed_instead_of_a_reproduction(
    tiny_dataset, tmp_path, capsys
):
    dataset = tiny_dataset.root
    run = tmp_path / "run"
    run.mkdir()
    (run / "weights.safetensors").write_bytes(b"")
    (tmp_path / "half" / "data").mkdir(parents=True)
    cases = [
        ("evaluate", dataset, "a dataset, not a reproduction folder"),
        ("report", dataset, "a dataset, not a reproduction folder"),
        ("evaluate", run, "a training run, not a reproduction folder"),
        ("evaluate", tmp_path / "nope", "no such folder"),
        ("evaluate", tmp_path / "half", "not a reproduction folder (no runs/)"),
        ("report", run / "weights.safetensors", "a file, not a folder"),
    ]
    for verb, folder, said in cases:
        assert main([verb, str(folder)]) == 2
        err = capsys.readouterr().err
        assert f"{folder}: {said}" in err and "runs/seed_<n>/<model>/" in err, err
        assert err.count("\n") == 1
    assert not (dataset / "eval").exists() and not (dataset / "report").exists()


@pytest.mark.parametrize(
    "damage, seen",
    [
        ("index", "meta/episodes.parquet: corrupt episode index"),
        ("frames", "frames/ep_000001.npz: empty (0 bytes)"),
        ("data", "data/ep_000002.parquet: missing"),
        ("gaze", "gaze/ep_000000.parquet: empty (0 bytes)"),
    ],
)
def test_info_says_what_it_sees_damaged_and_points_to_check(
    tiny_dataset, tmp_path, capsys, damage, seen
):
    root = copy_dataset(tiny_dataset, tmp_path / "ds")
    if damage == "gaze":
        assert main(["gaze", "synth", str(root), "--no-progress"]) == 0
    assert main(["info", str(root)]) == 0
    assert "damaged" not in capsys.readouterr().out
    if damage == "index":
        (root / "meta" / "episodes.parquet").write_bytes(os.urandom(300))
    elif damage == "frames":
        (root / "frames" / "ep_000001.npz").write_bytes(b"")
    elif damage == "data":
        (root / "data" / "ep_000002.parquet").unlink()
    else:
        (root / "gaze" / "ep_000000.parquet").write_bytes(b"")
    assert main(["info", str(root)]) == 1
    printed = capsys.readouterr().out
    assert "episodes     " in printed  # the summary is still given
    assert "damaged      1 problem seen:" in printed and seen in printed
    assert f"run `gazedrive check {root}` to read every file" in printed
