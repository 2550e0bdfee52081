"""`gazedrive reproduce --data DS`: every stage after collection on a user's own dataset."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from fixtures.datasets import copy_dataset
from fixtures.ogama import RECT, trial_data, write_text
from gazedrive import constants
from gazedrive.cli import main
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.gaze.stream import stream_path
from gazedrive.reproduce.pipeline import reproduce
from gazedrive.reproduce.scales import SCALES
from gazedrive.reproduce.user_data import plan_user_data


def tree_digest(root: Path) -> dict[str, str]:
    """Every file under ``root`` → its SHA-256: what "not written to" is checked against."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def import_ogama(root: Path, tmp: Path, episodes: list[int]) -> None:
    """OGAMA trials 1.. as the gaze of ``episodes``, through the CLI a lab would type."""
    trials = [trial_data(k + 1) for k in range(len(episodes))]
    export = write_text(tmp / "export.txt", trials, sep=";")
    argv = ["gaze", "import-ogama", str(export), "--episodes", str(root)]
    argv += ["--frame-rect", ",".join(f"{v:g}" for v in RECT)]
    argv += ["--marker-key", "start=F5", "--marker-key", "end=F6"]
    for k, episode in enumerate(episodes):
        argv += ["--map", f"{k + 1}={episode}"]
    assert main(argv) == 0


@pytest.mark.slow  # long end-to-end work (the default suite's 10 minutes)
def test_reproduce_data_on_ogama_gaze_runs_to_a_report_naming_ogama(tiny_dataset, tmp_path):
    user = copy_dataset(tiny_dataset, tmp_path / "lab")
    episodes = DatasetReader(user).episode_indices()
    import_ogama(user, tmp_path, episodes)
    before = tree_digest(user)

    plan = plan_user_data(user)  # every episode has OGAMA gaze: the dataset's gaze is used
    assert plan.gaze == "dataset" and plan.test_episodes is None
    # The test scale less what adds nothing here (SalFCN, the driving section): the same
    # stages as `reproduce --data` runs, each on a user's data.
    scale = dataclasses.replace(SCALES["test"], salfcn_seeds=0, driving_seeds=0)
    out = tmp_path / "repro"
    timings = reproduce(scale, out, user=plan)
    assert list(timings)[:3] == ["dataset", "sync", "salmaps"]  # no collect, no gaze synth
    assert "gaze synth" not in timings and "collect" not in timings

    # The user's dataset is untouched; OUT/data links its large files.
    assert tree_digest(user) == before
    frames = "frames/ep_000000.npz"
    assert (out / "data" / frames).stat().st_ino == (user / frames).stat().st_ino
    assert not (user / constants.SYNC_DIR).exists()  # sync wrote into OUT/data only
    assert stream_path(out / "data", 0).is_file()
    record = json.loads((out / "reproduce.json").read_text())
    assert record["data"]["source"] == str(user.resolve()) and record["data"]["gaze"] == "dataset"

    # The report's summary names the source and counts the frames with valid gaze.
    report = (out / "report" / "report.md").read_text()
    summary = report.split("## Summary")[1].split("##")[0]
    synced = next((out / "data" / "sync").glob("*/"))
    valid = sum(
        int(np.asarray(pq.read_table(p, columns=["valid"])["valid"]).sum())
        for p in synced.glob("ep_*.parquet")
    )
    total = sum(len(DatasetReader(user).load_table(i)) for i in episodes)
    assert 0 < valid < total  # the fixture's blink leaves frames without gaze
    assert "OGAMA (text export) on episode(s) 0, 1, 2, 3, 4" in summary
    assert "subject P01" in summary and f"{valid} of {total} frames" in summary
    assert "driven by the oracle (collect)" in summary and "test episodes 4" in summary
    results = json.loads((out / "eval" / "results.json").read_text())
    assert set(results["offline"]["table"]) == {"Model1", "Model2", "Model3"}

    # A rerun resumes (nothing redone); another dataset into the same OUT is refused.
    again = reproduce(scale, out, user=plan_user_data(user))
    assert all(t["skipped"] for t in again.values())
    with pytest.raises(
        GazedriveError, match=r"a reproduction of --data .*continued with no --data"
    ):
        reproduce(scale, out)


def test_reproduce_data_refuses_what_the_data_lacks(tiny_dataset, tmp_path, capsys):
    user = copy_dataset(tiny_dataset, tmp_path / "lab")
    import_ogama(user, tmp_path, [0, 2])  # gaze on two of five episodes
    out = str(tmp_path / "repro")
    argv = ["reproduce", "--scale", "test", "--data", str(user), "--out", out]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "episode(s) 1, 3, 4 have no gaze stream" in err and "--gaze synthetic" in err
    assert err.count("\n") == 1 and not (tmp_path / "repro").exists()

    # The synthetic model may stand in for every episode; the split can be named.
    plan = plan_user_data(user, gaze="synthetic", test_episodes=[1, 3])
    assert plan.gaze == "synthetic" and plan.test_episodes == (1, 3)
    with pytest.raises(GazedriveError, match="has no episode\\(s\\) 7 \\(it has 0, 1, 2, 3, 4\\)"):
        plan_user_data(user, gaze="synthetic", test_episodes=[7])
    with pytest.raises(GazedriveError, match=r"every episode .* would be held out"):
        plan_user_data(user, gaze="synthetic", test_episodes=[0, 1, 2, 3, 4])
    assert main([*argv[:-2], "--gaze", "dataset", "--camera", "top", "--out", out]) == 2
    assert "no gaze stream" in capsys.readouterr().err  # the data is checked first
    assert main(["reproduce", "--gaze", "synthetic", "--out", out]) == 2
    assert "--gaze is for --data DS" in capsys.readouterr().err
    assert main(["reproduce", "--data", str(tmp_path), "--out", out]) == 2
    assert "not a gazedrive dataset" in capsys.readouterr().err


def test_a_named_split_is_written_into_the_copy_only(tiny_dataset, tmp_path):
    from gazedrive.reproduce.user_data import link_dataset

    user = copy_dataset(tiny_dataset, tmp_path / "lab")
    before = tree_digest(user)
    plan = plan_user_data(user, gaze="synthetic", test_episodes=[0, 1])
    link_dataset(plan, tmp_path / "data")
    assert DatasetReader(tmp_path / "data").episode_indices(constants.SPLIT_TEST) == [0, 1]
    assert DatasetReader(user).episode_indices(constants.SPLIT_TEST) == [4]
    assert tree_digest(user) == before
    # The copy's episode tables differ only in their split metadata.
    mine = pq.read_table(tmp_path / "data" / "data" / "ep_000000.parquet")
    theirs = pq.read_table(user / "data" / "ep_000000.parquet")
    assert mine.equals(theirs)
    meta = json.loads(mine.schema.metadata[constants.PARQUET_META_KEY])
    assert meta["split"] == constants.SPLIT_TEST
