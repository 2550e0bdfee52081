"""SIGTERM (a scheduler's stop, `kill`) is Ctrl-C: each long verb, in a process of its own,
is sent SIGTERM at a few points of its work and must end with exit status 143 and one line
(no traceback), leave none of its worker processes alive, leave no half-written file (no
temporary, every JSON, safetensors, npz and parquet file whole) nor its folder's lock, and a
rerun must finish — with the results of a run that was never stopped, where that is cheap to
compare (under ``-m slow``, with the full reproduction the other verbs start from).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from safetensors.numpy import load_file

from fixtures.processes import descendants, running
from gazedrive.io import TMP_PREFIX
from gazedrive.locks import SUFFIX as LOCK_SUFFIX

TERMINATED = "terminated (SIGTERM); finished outputs are kept"


class Verb:
    """``gazedrive ARGV`` in a session of its own, stdout and stderr kept in files."""

    def __init__(self, logs: Path, *argv: str | Path) -> None:
        self.verb = str(argv[0])
        self.argv = [str(a) for a in argv]
        logs.mkdir(parents=True, exist_ok=True)
        count = len(list(logs.glob("*.err")))
        self.err_path = logs / f"{count}-{self.verb}.err"
        env = {**os.environ, "SDL_VIDEODRIVER": "dummy"}
        with open(self.err_path, "w") as err, open(self.err_path.with_suffix(".out"), "w") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "gazedrive.cli", *self.argv],
                stdout=out,
                stderr=err,
                env=env,
                start_new_session=True,  # its own process group: the test's clean-up ends it all
            )

    @property
    def stderr(self) -> str:
        return self.err_path.read_text()

    def wait_for(self, seen: Callable[[], bool], what: str, timeout: float = 120) -> None:
        """Wait until ``seen()``; fail, with the verb's stderr, if it ends or times out first."""
        deadline = time.monotonic() + timeout
        while not seen():
            if self.proc.poll() is not None:
                pytest.fail(
                    f"{self.argv} ended ({self.proc.returncode}) before {what}:\n"
                    f"{self.stderr[-3000:]}"
                )
            if time.monotonic() > deadline:
                pytest.fail(f"{self.argv}: no {what} after {timeout} s:\n{self.stderr[-3000:]}")
            time.sleep(0.05)

    def terminate(self) -> None:
        """SIGTERM to the verb alone (as `kill PID` sends it), then the checks every stop must
        pass: 143, one line, no traceback, no process of its left within a few seconds."""
        below = set(descendants(self.proc.pid))
        os.kill(self.proc.pid, signal.SIGTERM)
        code = self.proc.wait(120)
        err = self.stderr
        assert code == 143, err[-3000:]
        assert "Traceback" not in err, err[-3000:]
        last = err.replace("\r", "\n").strip().splitlines()[-1]
        assert last.startswith(f"gazedrive {self.verb}: {TERMINATED}"), err[-3000:]
        deadline = time.monotonic() + 10
        while any(running(pid) for pid in below) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [pid for pid in below if running(pid)], "worker processes left running"

    def finish(self, timeout: float = 600) -> str:
        """Wait for the verb to end on its own; it must succeed. Its stdout."""
        code = self.proc.wait(timeout)
        assert code == 0, self.stderr[-3000:]
        return self.err_path.with_suffix(".out").read_text()

    def end(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()


@pytest.fixture
def verbs(tmp_path) -> Iterator[Callable[..., Verb]]:
    """Start verbs (``verbs(*argv)``); any still running at the end is killed with its group."""
    started: list[Verb] = []

    def start(*argv: str | Path) -> Verb:
        started.append(Verb(tmp_path / "logs", *argv))
        return started[-1]

    yield start
    for verb in started:
        verb.end()


def assert_whole(folder: Path) -> None:
    """No temporary file, no lock, and every file of a kind we can read reads whole."""
    assert not list(folder.rglob(f"{TMP_PREFIX}*")), "a temporary file was left behind"
    assert not list(folder.parent.glob(f"*{LOCK_SUFFIX}")), "the folder's lock was left behind"
    for path in folder.rglob("*"):
        if not path.is_file():
            continue
        if path.suffix == ".json":
            json.loads(path.read_text())
        elif path.suffix == ".jsonl":
            for line in path.read_text().splitlines():
                json.loads(line)
        elif path.suffix == ".safetensors":
            load_file(path)
        elif path.suffix == ".npz":
            with np.load(path) as npz:
                for key in npz.files:
                    npz[key]
        elif path.suffix == ".parquet":
            pq.read_table(path)


def files_exist(folder: Path, pattern: str) -> Callable[[], bool]:
    return lambda: bool(list(folder.glob(pattern)))


def assert_not_reached(point: Callable[[], bool]) -> None:
    """A stop point the previous stop already passed would send SIGTERM to a verb still
    importing, before its handler is installed (exit -15, no line): say so instead."""
    assert not point(), "the previous stop passed this stop point; the points overlap"


def workers_started(verb: Verb, count: int) -> Callable[[], bool]:
    """At least ``count`` processes under the verb (spawned simulator workers)."""
    return lambda: len(descendants(verb.proc.pid)) >= count


# --- reproduce -----------------------------------------------------------------------------


@pytest.mark.slow  # long end-to-end work (the default suite's 10 minutes)
def test_sigterm_during_reproduce_collect_and_salmaps_then_a_rerun_goes_on(verbs, tmp_path):
    out = tmp_path / "repro"
    argv = ("reproduce", "--scale", "test", "--out", out, "--workers", "2")
    # 1. While the two simulator workers record episodes: the first is on disk.
    first = verbs(*argv)
    first.wait_for(workers_started(first, 2), "simulator workers")
    first.wait_for(files_exist(out / "data" / "data", "ep_*.parquet"), "a recorded episode")
    first.terminate()
    assert_whole(out)
    assert not (out / "stages" / "collect.json").exists()
    # 2. The rerun finishes collect (keeping what was recorded), gaze and sync, and is
    # stopped in the salmaps stage.
    second = verbs(*argv)
    second.wait_for(files_exist(out / "stages", "sync.json"), "the salmaps stage")
    second.terminate()
    assert_whole(out)
    assert re.search(r"collect +running", second.stderr)
    assert json.loads((out / "stages" / "collect.json").read_text())["attempts"] == 2
    from gazedrive.data.reader import DatasetReader

    assert DatasetReader(out / "data").episode_indices() == [0, 1, 2, 3, 4]


@pytest.mark.slow
def test_reproduce_stopped_at_every_kind_of_stage_ends_as_an_unstopped_one(
    reproduction, verbs, tmp_path
):
    out = tmp_path / "repro"
    argv = ("reproduce", "--scale", "test", "--out", out, "--workers", "2")
    points = [
        files_exist(out / "data" / "data", "ep_*.parquet"),  # collect
        files_exist(out / "data" / "salmaps", "*"),  # salmaps
        files_exist(out / "runs" / "seed_0" / "model1" / "checkpoint", "*.safetensors"),
        files_exist(out / "runs" / "seed_0" / "model1_dagger", "dagger.json"),  # DAgger
        files_exist(out / "stages", "report.partial.json"),  # the last stage
    ]
    for point in points:
        verb = verbs(*argv)
        verb.wait_for(point, "the next stop")
        verb.terminate()
        assert_whole(out)
    verbs(*argv).finish()
    assert_whole(out)
    ours = json.loads((out / "eval" / "results.json").read_text())
    theirs = json.loads((reproduction / "eval" / "results.json").read_text())
    assert same_results(ours, theirs)


def same_results(ours: dict, theirs: dict) -> bool:
    """Table 1 and the closed loop agree (timings and paths aside)."""
    table = {k: v["ci"]["mean"]["mean"] for k, v in ours["offline"]["table"].items()}
    other = {k: v["ci"]["mean"]["mean"] for k, v in theirs["offline"]["table"].items()}
    assert table == pytest.approx(other, rel=1e-6)
    for name, entry in theirs["closed_loop"]["drivers"].items():
        mine = ours["closed_loop"]["drivers"][name]["per_seed"]
        assert [r["reward"] for r in mine] == pytest.approx(
            [r["reward"] for r in entry["per_seed"]], abs=1e-6
        ), name
    return True


# --- what the slow tests start from: one unstopped reproduction ------------------------------


@pytest.fixture(scope="module")
def reproduction(tmp_path_factory) -> Path:
    """``reproduce --scale test`` never stopped (about 90 s on 2 cores): the reference."""
    out = tmp_path_factory.mktemp("reference") / "repro"
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "gazedrive.cli",
            "reproduce",
            "--scale",
            "test",
            "--out",
            str(out),
            "--workers",
            "2",
        ],
        capture_output=True,
        text=True,
        env={**os.environ, "SDL_VIDEODRIVER": "dummy"},
        timeout=900,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return out


# A closed loop long enough to be stopped in: at the reproduction's own scale (5 drives of
# at most 40 steps) it ends a fraction of a second after its workers start, and a SIGTERM
# sent then finds the verb done and the interpreter exiting.
EVALUATE = ("--workers", "2", "--tracks", "4", "--driving-tracks", "4", "--max-steps", "200")


def drives_done(verb: Verb) -> Callable[[], bool]:
    """The closed loop's bar shows some drives done and some not."""
    bar = re.compile(r"closed loop:.*\| *(\d+)/(\d+) ")
    return lambda: any(0 < int(k) < int(n) for k, n in bar.findall(verb.stderr))


@pytest.mark.slow
def test_sigterm_during_evaluate_closed_loop_then_a_rerun_gives_the_same_results(
    reproduction, verbs, tmp_path
):
    run_dir, reference = tmp_path / "repro", tmp_path / "reference"
    for folder in (run_dir, reference):
        shutil.copytree(reproduction, folder, symlinks=True)
        shutil.rmtree(folder / "eval")
    verbs("evaluate", reference, *EVALUATE).finish()
    argv = ("evaluate", run_dir, *EVALUATE)
    for stop in ("closed loop", "drives"):  # as its workers start; then with drives done
        verb = verbs(*argv)
        if stop == "closed loop":
            verb.wait_for(lambda v=verb: "closed loop:" in v.stderr, "the closed loop")
            verb.wait_for(workers_started(verb, 2), "closed-loop workers")
        else:
            verb.wait_for(drives_done(verb), "closed-loop drives done")
        verb.terminate()
        assert_whole(run_dir)
        assert not (run_dir / "eval" / "results.json").exists()
    verbs(*argv).finish()
    assert_whole(run_dir)
    ours = json.loads((run_dir / "eval" / "results.json").read_text())
    assert same_results(ours, json.loads((reference / "eval" / "results.json").read_text()))


# --- dagger ----------------------------------------------------------------------------------

DAGGER = ("--rounds", "1", "--drives-per-round", "2", "--max-steps", "30", "--curve-tracks", "2")
DAGGER += ("--epochs-per-round", "1", "--workers", "2", "--no-progress")


@pytest.fixture(scope="module")
def driver_run(tiny_dataset, tmp_path_factory) -> Path:
    """A Model1 trained one epoch on the tiny dataset: DAgger's round 0."""
    from gazedrive.train.config import resolve_config
    from gazedrive.train.loop import fit

    run = tmp_path_factory.mktemp("driver") / "model1"
    fit(
        resolve_config("driver", str(tiny_dataset.root), epochs=1, batch_size=32),
        run,
        progress=False,
    )
    return run


def test_sigterm_in_dagger_round_0_then_a_rerun_resumes_into_round_1(driver_run, verbs, tmp_path):
    out = tmp_path / "dagger"
    argv = ("dagger", driver_run, "--out", out, *DAGGER)
    first = verbs(*argv)
    # The base run is copied and its curve tracks are being driven by the two workers.
    first.wait_for(files_exist(out / "rounds" / "round_00", "weights.safetensors"), "round 0")
    first.wait_for(workers_started(first, 2), "the curve's workers")
    first.terminate()
    assert_whole(out)
    # Before the fix this rerun was refused ("exists and is not a DAgger run"); it redoes
    # round 0's curve and goes on into round 1's drives, where it is stopped again.
    second = verbs(*argv)
    second.wait_for(files_exist(out / "data" / "data", "ep_101000.parquet"), "round 1's drives")
    second.terminate()
    assert_whole(out)
    state = json.loads((out / "dagger.json").read_text())
    assert [r["round"] for r in state["rounds"]] == [0]  # round 0 committed, round 1 not


@pytest.mark.slow
def test_dagger_stopped_in_each_round_ends_as_an_unstopped_one(reproduction, verbs, tmp_path):
    base = reproduction / "runs" / "seed_0" / "model1_speed"
    reference = tmp_path / "reference"
    verbs("dagger", base, "--out", reference, *DAGGER).finish()
    out = tmp_path / "dagger"
    points = [
        files_exist(out / "rounds" / "round_00", "weights.safetensors"),  # round 0's curve
        files_exist(out / "data" / "data", "ep_1010*.parquet"),  # round 1's drives
        # Its fine-tuning (after epoch 0: the untrained weights saved as the best so far);
        # then its curve (fine-tuning done: epoch 1 is the last).
        files_exist(out / "rounds" / "round_01" / "checkpoint", "epoch_0000.json"),
        files_exist(out / "rounds" / "round_01" / "checkpoint", "epoch_0001.json"),
    ]
    for point in points:
        assert_not_reached(point)
        verb = verbs("dagger", base, "--out", out, *DAGGER)
        verb.wait_for(point, "the next stop")
        verb.terminate()
        assert_whole(out)
    verbs("dagger", base, "--out", out, *DAGGER).finish()
    assert_whole(out)
    ours = json.loads((out / "dagger.json").read_text())
    theirs = json.loads((reference / "dagger.json").read_text())
    assert [r.get("curve") for r in ours["rounds"]] == [r.get("curve") for r in theirs["rounds"]]
    assert [r.get("drives") for r in ours["rounds"]] == [r.get("drives") for r in theirs["rounds"]]
    assert (
        load_file(out / "weights.safetensors").keys()
        == load_file(reference / "weights.safetensors").keys()
    )


# --- study fusion ----------------------------------------------------------------------------

STUDY = ("--seeds", "1", "--fusions", "floor", "--epochs", "1", "--tracks", "2")
STUDY += ("--max-steps", "30", "--workers", "2", "--no-progress")


@pytest.mark.slow
def test_study_fusion_stopped_in_training_and_driving_ends_as_an_unstopped_one(
    reproduction, verbs, tmp_path
):
    reference = tmp_path / "reference"
    verbs("study", "fusion", reproduction, "--out", reference, *STUDY).finish()
    out = tmp_path / "study"
    model1 = out / "seed_0" / "model1"
    points = [
        # Model1's training after its epoch 0 (weights.safetensors there, not yet trained);
        # then its evaluation (epoch 1 is the last): offline, closed loop.
        files_exist(model1 / "checkpoint", "epoch_0000.json"),
        files_exist(model1 / "checkpoint", "epoch_0001.json"),
        files_exist(out / "seed_0" / "floor_roadsal", "config.json"),  # the variant's training
    ]
    for point in points:
        assert_not_reached(point)
        verb = verbs("study", "fusion", reproduction, "--out", out, *STUDY)
        verb.wait_for(point, "the next stop")
        verb.terminate()
        assert_whole(out)
    verbs("study", "fusion", reproduction, "--out", out, *STUDY).finish()
    assert_whole(out)
    ours = json.loads((out / "study.json").read_text())
    theirs = json.loads((reference / "study.json").read_text())
    assert ours["table"] == theirs["table"]
