"""A full disk and read-only data, on real small filesystems (tmpfs mounted by the test).

Mounting needs root and a kernel that lets this container mount tmpfs; where it cannot, the
tests are skipped with the reason. How a full disk is recognised behind a library's own
exception is checked everywhere, on a real ENOSPC from /dev/full.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import subprocess
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from gazedrive.cli import disk_full, disk_full_message, main
from gazedrive.data.reader import DatasetReader


def _mount(point: Path, options: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["mount", "-t", "tmpfs", "-o", options, "none", str(point)], capture_output=True, text=True
    )


@pytest.fixture
def small_fs(tmp_path) -> Iterator[Path]:
    """A fresh tmpfs of 512 KiB at a folder of its own, unmounted afterwards."""
    point = tmp_path / f"fs_{uuid.uuid4().hex[:6]}"
    point.mkdir()
    if shutil.which("mount") is None:
        pytest.skip("no mount command on this machine")
    done = _mount(point, "size=512k")
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip() or done.returncode}")
    try:
        yield point
    finally:
        subprocess.run(["umount", "-l", str(point)], capture_output=True)


def remount(point: Path, options: str) -> None:
    done = subprocess.run(
        ["mount", "-o", f"remount,{options}", str(point)], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr


def test_collect_onto_a_full_disk_says_so_in_one_line_and_resume_finishes(small_fs, capsys):
    out = small_fs / "ds"
    argv = ["collect", "--out", str(out), "--episodes", "6", "--max-steps", "200"]
    argv += ["--no-progress", "--workers", "2"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err  # one line, no traceback
    assert "no space left on the device" in err and "MiB free there now" in err
    assert "run the same command again" in err and "--resume" in err
    # What was complete is complete: every episode that has its data file reads whole.
    remount(small_fs, "size=64m")
    assert main([*argv, "--resume"]) == 0
    assert DatasetReader(out).episode_indices() == list(range(6))
    assert main(["check", str(out)]) == 0


def test_read_only_data_is_refused_by_writers_and_read_by_readers(tiny_dataset, small_fs, capsys):
    root = small_fs / "ds"
    remount(small_fs, "size=64m")
    shutil.copytree(tiny_dataset.root, root)
    remount(small_fs, "ro")
    for argv in (["gaze", "synth", str(root)], ["sync", str(root)], ["salmaps", str(root)]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"{root}: read-only" in err, err
    assert main(["info", str(root)]) == 0
    assert main(["check", str(root)]) == 0
    page = small_fs.parent / "page.html"
    assert main(["view", str(root), "--episode", "0", "--out", str(page)]) == 0
    assert page.is_file()


def test_a_full_disk_is_found_behind_the_exception_a_library_wraps_it_in(tmp_path):
    try:
        try:
            with open("/dev/full", "w") as fh:  # the kernel's always-full device: real ENOSPC
                fh.write("x")
                fh.flush()
        except OSError as inner:
            raise RuntimeError("safetensors: failed to write") from inner
    except RuntimeError as outer:
        found = disk_full(outer)
    assert found is not None and found.errno == 28
    message = disk_full_message(OSError(28, "No space left", str(tmp_path / "a" / "b.npz")), None)
    assert message.startswith(f"{tmp_path / 'a' / 'b.npz'}: no space left on the device (")
    assert disk_full(ValueError("no")) is None


@contextlib.contextmanager
def read_only(*folders: Path) -> Iterator[None]:
    """``folders`` read-only while the block runs: a read-only bind mount of each as root
    (for whom file modes do not count), ``chmod -R a-w`` otherwise; undone afterwards."""
    if os.geteuid() != 0:
        for folder in folders:
            subprocess.run(["chmod", "-R", "a-w", str(folder)], check=True)
        try:
            yield
        finally:
            for folder in folders:
                subprocess.run(["chmod", "-R", "u+w", str(folder)], check=True)
        return
    if shutil.which("mount") is None:
        pytest.skip("no mount command on this machine")
    mounted: list[Path] = []
    try:
        for folder in folders:
            for options in (["--bind"], ["-o", "remount,bind,ro"]):
                done = subprocess.run(
                    ["mount", *options, str(folder), str(folder)], capture_output=True, text=True
                )
                if done.returncode != 0:
                    pytest.skip(f"cannot bind-mount read-only here: {done.stderr.strip()}")
                if options == ["--bind"]:
                    mounted.append(folder)
        yield
    finally:
        for folder in reversed(mounted):
            subprocess.run(["umount", "-l", str(folder)], capture_output=True)


# Six trained runs (shared with the other tests of the process, which train them anyway).
@pytest.mark.timeout(1800)
def test_a_read_only_reproduction_is_read_by_info_check_view_and_evaluate(
    tiny_dataset, tmp_path_factory, tmp_path, capsys
):
    from fixtures.training import salmaps_dataset, trained

    data = salmaps_dataset(tiny_dataset, tmp_path_factory)
    root = tmp_path / "repro"  # the layout evaluate reads: data/ and runs/seed_0/<model>/
    shutil.copytree(data, root / "data")
    for name in ("roadsal", "model1", "net1", "model2", "model3", "salfcn"):
        shutil.copytree(trained(name, data, tmp_path_factory), root / "runs" / "seed_0" / name)
    (root / "eval").mkdir()  # evaluate's output, the one writable folder

    def stamps() -> dict[Path, int]:
        return {p: p.stat().st_mtime_ns for f in ("data", "runs") for p in (root / f).rglob("*")}

    before = stamps()
    with read_only(root / "data", root / "runs"):
        with pytest.raises(OSError):  # the data really is read-only
            (root / "data" / "probe").write_text("x")
        assert main(["info", str(root / "data")]) == 0
        assert main(["check", str(root / "data"), "--gaze", "--sync", "--salmaps"]) == 0
        page = tmp_path / "page.html"
        assert main(["view", str(root / "data"), "--episode", "4", "--out", str(page)]) == 0
        assert page.stat().st_size > 1000
        argv = ["evaluate", str(root), "--tracks", "1", "--driving-tracks", "1"]
        assert main([*argv, "--max-steps", "20", "--workers", "1"]) == 0, capsys.readouterr().err
    results = json.loads((root / "eval" / "results.json").read_text())
    assert set(results["offline"]["table"]) == {"Model1", "Model2", "Model3"}
    assert stamps() == before  # nothing in data/ or runs/ was added or touched
    assert sorted(p.name for p in (root / "eval").iterdir()) == ["results.json", "samples.npz"]
