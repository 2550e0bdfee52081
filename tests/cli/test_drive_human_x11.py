"""``gazedrive drive --human --camera hood`` in a real X window: Xvfb runs the X server,
xdotool moves the pointer and holds keys through it (XTEST: the same events a person's mouse
and keyboard make), and the recorded episode and its gaze stream are checked.

Needs Debian's ``xvfb`` and ``xdotool`` (``.ci/run`` installs them); skipped without them.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import shutil
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

import gazedrive
from gazedrive.data.info import DatasetInfo
from gazedrive.data.reader import DatasetReader
from gazedrive.gaze.live.mouse import ORACLE_COLUMNS
from gazedrive.gaze.live.window import STRIP_PX
from gazedrive.gaze.stream import read_stream
from gazedrive.sim.cameras import CameraView
from gazedrive.sim.env import FPS

pytestmark = pytest.mark.skipif(
    shutil.which("Xvfb") is None or shutil.which("xdotool") is None,
    reason="needs Xvfb and xdotool (apt-get install -y xvfb xdotool)",
)

SIZE, SCALE, SEED = 64, 8, 1  # 64-px frames in a 512-px view: not the defaults
LOOK = (200, 100)  # window pixels the "person" looks at while driving
LATER = (40, 300)


@pytest.fixture
def display():
    """A fresh Xvfb server on a free display number (it writes the number to a pipe);
    ``-noreset``: without it the server resets, pointer included, when its last client
    (an xdotool call) disconnects."""
    read_end, write_end = os.pipe()
    server = subprocess.Popen(
        [
            "Xvfb",
            "-displayfd",
            str(write_end),
            "-screen",
            "0",
            "1024x768x24",
            "-nolisten",
            "tcp",
            "-noreset",
        ],
        pass_fds=(write_end,),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    os.close(write_end)
    try:
        ready, _, _ = select.select([read_end], [], [], 10)
        number = os.read(read_end, 16).decode().strip() if ready else ""
        if not number:
            pytest.skip("Xvfb did not start")
        yield f":{number}"
    finally:
        os.close(read_end)
        server.terminate()
        server.wait(5)


def xdotool(env: dict, *args: str) -> str:
    done = subprocess.run(
        ["xdotool", *args], env=env, capture_output=True, text=True, timeout=10, check=False
    )
    return done.stdout.strip()


def window_of(env: dict, pid: int, drive: subprocess.Popen, timeout: float = 20.0) -> str:
    end = time.monotonic() + timeout
    while time.monotonic() < end and drive.poll() is None:
        found = xdotool(env, "search", "--pid", str(pid))
        if found:
            return found.split()[0]
        time.sleep(0.1)
    out = drive.communicate(timeout=5)[0] if drive.poll() is not None else ""
    pytest.fail(f"the drive window did not appear: {out}")


def wait_until_driving(drive: subprocess.Popen, timeout: float = 60.0) -> None:
    """Read the drive's output up to its "driving" line (the first frame is shown): keys sent
    before it, while a loaded machine still builds the track, would end a drive of no steps."""
    end = time.monotonic() + timeout
    seen = []
    while time.monotonic() < end:
        ready, _, _ = select.select([drive.stdout], [], [], max(0.0, end - time.monotonic()))
        line = drive.stdout.readline().decode() if ready else ""
        if not line and drive.poll() is not None:
            break
        seen.append(line)
        if ": driving — " in line:
            return
    pytest.fail(f"the drive did not start driving within {timeout:.0f} s: {''.join(seen)}")


@contextlib.contextmanager
def drive_window(env: dict, command: list[str]) -> Iterator[tuple[subprocess.Popen, str]]:
    """Start ``drive --human`` with the pointer off its (centred) window until the script
    looks; yield the process and its window; never leave it running."""
    xdotool(env, "mousemove", "--sync", "0", "0")
    drive = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        yield drive, window_of(env, drive.pid, drive)
    finally:
        if drive.poll() is None:
            drive.kill()
            drive.wait()


def test_a_person_drives_the_hood_camera_in_an_x_window(display, tmp_path):
    out = tmp_path / "me"
    src = str(Path(gazedrive.__file__).resolve().parents[1])
    env = {**os.environ, "DISPLAY": display, "SDL_AUDIODRIVER": "dummy"}
    env.pop("SDL_VIDEODRIVER", None)
    env["PYTHONPATH"] = os.pathsep.join([src, env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    command = [sys.executable, "-m", "gazedrive.cli", "drive", "--human", "--camera", "hood"]
    command += ["--frame-size", str(SIZE), "--scale", str(SCALE), "--out", str(out)]
    command += ["--seed", str(SEED), "--max-steps", "1500"]  # 30 s: Esc ends it first
    with drive_window(env, command) as (drive, window):
        wait_until_driving(drive)
        # No window manager: the keyboard goes to the window under the pointer.
        xdotool(env, "mousemove", "--sync", "--window", window, *map(str, LOOK))
        time.sleep(0.3)
        # Held long enough for the counts below at 25 frames a second (a loaded machine).
        xdotool(env, "keydown", "Up")
        time.sleep(1.2)
        xdotool(env, "keydown", "Left")
        time.sleep(0.6)
        xdotool(env, "keyup", "Left")
        xdotool(env, "keyup", "Up")
        xdotool(env, "mousemove", "--sync", "--window", window, *map(str, LATER))
        time.sleep(0.3)
        strip = SIZE * SCALE + STRIP_PX // 2  # over the speed strip: not the road
        xdotool(env, "mousemove", "--sync", "--window", window, "100", str(strip))
        time.sleep(0.3)
        xdotool(env, "key", "Escape")
        output = drive.communicate(timeout=20)[0].decode()
    assert drive.returncode == 0, output
    assert "episode 0 written" in output

    # The dataset is what collect writes, through the hood camera at the asked size.
    info = DatasetInfo.read(out)
    assert info.camera == "hood" and info.frame_shape == (SIZE, SIZE, 3)
    assert info.camera_params["width"] == SIZE and info.hud_rows == 0
    reader = DatasetReader(out)
    table, frames = reader.load_table(0), reader.load_frames(0)
    assert frames.shape == (len(table), SIZE, SIZE, 3) and frames.dtype == np.uint8
    view = CameraView("hood", SIZE)  # frame 0 is the hood camera's view of the reset track
    sim = view.simulator(5)
    try:
        np.testing.assert_array_equal(frames[0], view.frame(sim, sim.reset(SEED)))
    finally:
        sim.close()
    # The held keys are the labels (executed as they are); the oracle's action is beside them.
    gas, steer = table["gas"].to_numpy(), table["steer"].to_numpy()
    assert (gas == 1).sum() >= 25 and (steer == -1).sum() >= 10
    assert (gas == 0).any() and set(np.unique(steer)) <= {-1.0, 0.0}
    assert np.all(gas[steer == -1] == 1)  # Left was held while Up was
    np.testing.assert_array_equal(table["exec_gas"], gas)
    assert set(ORACLE_COLUMNS) <= set(table.columns)
    assert np.isfinite(table[list(ORACLE_COLUMNS)].to_numpy()).all()
    assert table["speed"].max() > 5  # it drove

    # Gaze: window pixel (u, v) is frame pixel ((u + 0.5) / 8, (v + 0.5) / 8).
    stream = read_stream(out, 0)
    assert stream.source == "mouse" and len(stream) > len(table)
    assert np.all(np.diff(stream.t) > 0)
    assert stream.t[-1] <= stream.markers["end"] < stream.t[-1] + 1.0
    valid = stream.valid
    points = np.c_[stream.x[valid], stream.y[valid]]
    changes = points[np.r_[True, np.any(np.diff(points, axis=0) != 0, axis=1)]]
    expected = [[(u + 0.5) / SCALE, (v + 0.5) / SCALE] for u, v in (LOOK, LATER)]
    np.testing.assert_array_equal(changes, np.array(expected, np.float32))
    assert not valid[-3:].any()  # over the strip at the end
    # One sample per frame while looking there. The stream's clock is re-timed to the
    # frames' (simulated, 50 a second), so its span there counts the frames shown then: on
    # a loaded machine fewer frames come per wall second, and no fewer samples per frame.
    look_t = stream.t[valid & (stream.x == expected[0][0])]
    frames_looking = (look_t[-1] - look_t[0]) * FPS
    assert frames_looking >= 20  # ~1.5 s of wall time looking there
    assert len(look_t) >= 0.8 * frames_looking


def drive_briefly(env: dict, out: Path, seed: int, look: tuple[int, int]) -> str:
    """One short scripted drive into ``out`` (gas, a left turn, Esc), looking at ``look``."""
    command = [sys.executable, "-m", "gazedrive.cli", "drive", "--human", "--camera", "hood"]
    command += ["--frame-size", "96", "--scale", "4", "--out", str(out), "--seed", str(seed)]
    with drive_window(env, command) as (drive, window):
        wait_until_driving(drive)
        xdotool(env, "mousemove", "--sync", "--window", window, *map(str, look))
        xdotool(env, "keydown", "Up")
        time.sleep(1.5)
        xdotool(env, "keydown", "Left")
        time.sleep(0.3)
        xdotool(env, "keyup", "Left")
        time.sleep(0.7)
        xdotool(env, "keyup", "Up")
        xdotool(env, "key", "Escape")
        output = drive.communicate(timeout=20)[0].decode()
    assert drive.returncode == 0, output
    return output


@pytest.mark.slow
def test_two_human_drives_reproduce_to_a_report(display, tmp_path, capsys):
    """A person's two drives (mouse gaze) into one dataset, then `reproduce --data` on them
    at the test scale: every stage runs on the person's data, to a report that says so."""
    from gazedrive.cli import main

    out = tmp_path / "me"
    src = str(Path(gazedrive.__file__).resolve().parents[1])
    env = {**os.environ, "DISPLAY": display, "SDL_AUDIODRIVER": "dummy"}
    env.pop("SDL_VIDEODRIVER", None)
    env["PYTHONPATH"] = os.pathsep.join([src, env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    assert "episode 0 written" in drive_briefly(env, out, 3, (200, 150))
    assert "episode 1 written" in drive_briefly(env, out, 8, (120, 180))  # appended
    assert DatasetReader(out).episode_indices() == [0, 1]

    repro = tmp_path / "repro"
    argv = ["reproduce", "--scale", "test", "--data", str(out), "--out", str(repro)]
    assert main(argv) == 2  # two episodes, neither is every fifth: no test episode
    assert "no test episode" in capsys.readouterr().err
    assert main([*argv, "--test-episodes", "1"]) == 0
    report = (repro / "report" / "report.md").read_text()
    summary = report.split("## Summary")[1].split("##")[0]
    assert "2 episodes driven by a person through the hood camera" in summary
    assert "the mouse pointer (a gaze proxy) on episode(s) 0, 1" in summary
    assert "test episodes 1" in summary
    # The labels are the person's: Table 1 also scores the models against the oracle.
    assert "vs oracle: mean" in report
    results = json.loads((repro / "eval" / "results.json").read_text())
    model1 = results["offline"]["table"]["Model1"]["per_seed"][0]
    assert model1["oracle_mean"] != model1["mean"]
    run = json.loads((repro / "runs" / "seed_0" / "model1" / "config.json").read_text())
    assert run["episodes"] == {"fit": [0], "val": [0]}  # one training episode validates too
