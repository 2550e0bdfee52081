"""DAgger for drivers that train on the true gaze maps (issue 28): each drive gets the
synthetic driver's gaze of its recorded states, synced and mapped into the base run's
folders; a person's gaze is refused; the base dataset is never written."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from fixtures.datasets import copy_dataset
from gazedrive import constants
from gazedrive.data.folders import episode_name
from gazedrive.data.reader import DatasetReader
from gazedrive.data.salmaps import SalmapsReader
from gazedrive.errors import GazedriveError
from gazedrive.gaze.live.mouse import MouseGazeConfig, mouse_stream
from gazedrive.gaze.maps.saliency import SaliencyConfig, salmaps_dataset
from gazedrive.gaze.stream import read_stream, stream_path, write_stream
from gazedrive.gaze.sync.dataset import SyncConfig, load_sync, sync_dataset
from gazedrive.gaze.synth.episodes import SynthGazeConfig, synth_dataset, synthesize
from gazedrive.sim.cameras import camera_for
from gazedrive.train.config import resolve_config
from gazedrive.train.dagger import DaggerConfig, dagger, dagger_episodes, drop_episodes
from gazedrive.train.loop import fit
from gazedrive.train.policy import PerfectGazePolicy, policy_for

ONE_ROUND = DaggerConfig(
    rounds=1, drives_per_round=1, max_steps=40, epochs_per_round=1, curve_tracks=0, workers=1
)
GAZE_PARTS = (constants.GAZE_DIR, constants.SYNC_DIR, constants.SALMAPS_DIR)


@pytest.fixture(scope="module")
def gaze_data(tiny_dataset, tmp_path_factory) -> Path:
    """The tiny dataset with the synthetic driver's gaze, synced and mapped (as reproduce)."""
    root = copy_dataset(tiny_dataset, tmp_path_factory.mktemp("dagger_gaze") / "ds")
    synth_dataset(root, SynthGazeConfig(), progress=False)
    sync_dataset(root, SyncConfig(), progress=False)
    salmaps_dataset(root, SaliencyConfig(), progress=False)
    return root


def train_driver(data: Path, run: Path, **options) -> Path:
    fit(
        resolve_config("driver", str(data), epochs=1, batch_size=64, **options), run, progress=False
    )
    return run


def file_hashes(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def run_config(run: Path) -> dict:
    return json.loads((run / "config.json").read_text())


@pytest.fixture(scope="module")
def coverage(gaze_data, tmp_path_factory) -> SimpleNamespace:
    """A coverage-loss driver on the true gaze maps, and its one-round DAgger."""
    folder = tmp_path_factory.mktemp("dagger_coverage")
    base = train_driver(gaze_data, folder / "base", input="gaze", fusion="coverage-loss")
    before = file_hashes(gaze_data)
    state = dagger(base, folder / "dagger", ONE_ROUND, progress=False)
    return SimpleNamespace(base=base, out=folder / "dagger", state=state, before=before)


def assert_same_stream(got, expected) -> None:
    for name in ("t", "x", "y", "valid"):
        np.testing.assert_array_equal(getattr(got, name), getattr(expected, name))
    assert (got.source, got.rate_hz, got.markers) == (
        expected.source,
        expected.rate_hz,
        expected.markers,
    )


def test_a_dagger_drive_records_the_synthetic_gaze_of_its_states(coverage, gaze_data):
    data = coverage.out / "data"
    reader = DatasetReader(data)
    [index] = dagger_episodes(reader)
    config = SynthGazeConfig.load(gaze_data / "gaze" / "config.json")  # the dataset's model
    args = (
        reader.load_table(index),
        reader.load_track(index),
        reader.load_meta(index),
        camera_for(reader.dataset_info),
        config,
    )
    expected, _ = synthesize(*args, episode=index)
    assert_same_stream(read_stream(data, index), expected)
    assert expected.source == "synthetic" and expected.valid.mean() > 0.8
    # The episode's index seeds it: another index is another eye (the match is not a given).
    other, _ = synthesize(*args, episode=index + 1)
    assert not np.array_equal(other.x, expected.x)


def test_every_training_frame_has_its_map_and_the_round_trains_on_the_base_maps(coverage):
    data = coverage.out / "data"
    reader = DatasetReader(data)
    base_config = run_config(coverage.base)
    round_config = run_config(coverage.out / "rounds" / "round_01")
    assert round_config["salmaps"] == base_config["salmaps"]
    assert round_config["input"] == "gaze" and round_config["fusion"] == "coverage-loss"
    salmaps = SalmapsReader(data, base_config["salmaps"])
    train = reader.episode_indices(constants.SPLIT_TRAIN)
    [added] = dagger_episodes(reader)
    assert added in train
    for i in train:
        length = len(reader.load_table(i))
        maps = salmaps.load(i, frame_shape=tuple(reader.frame_shape[:2]), length=length)
        assert maps.valid.mean() > 0.5, i
    # Round 1 trained on every train frame, the DAgger drive's included.
    frames = sum(len(reader.load_table(i)) for i in train)
    assert round_config["fit_samples"] + round_config["val_samples"] == frames
    # The drive joined the base run's sync folder: its clock fit sits beside the others'.
    sync_hash = salmaps.config["sync_hash"]
    clocks = json.loads((data / "sync" / sync_hash / "clock.json").read_text())
    assert sorted(clocks) == sorted(episode_name(i) for i in reader.episode_indices())
    assert len(load_sync(data, sync_hash, added)) == len(reader.load_table(added))


def test_the_base_dataset_is_never_written(coverage, gaze_data):
    assert file_hashes(gaze_data) == coverage.before
    data = coverage.out / "data"
    sync_hash = SalmapsReader(gaze_data, run_config(coverage.base)["salmaps"]).config["sync_hash"]
    # The merged clock.json replaced OUT's link; the base's file is the base's.
    ours, theirs = (root / "sync" / sync_hash / "clock.json" for root in (data, gaze_data))
    assert ours.stat().st_ino != theirs.stat().st_ino
    assert len(json.loads(ours.read_text())) == len(json.loads(theirs.read_text())) + 1
    # The base episodes' gaze files are links to the base's (nothing copied).
    base_stream = stream_path(gaze_data, 0)
    assert stream_path(data, 0).stat().st_ino == base_stream.stat().st_ino


def mouse_dataset(gaze_data: Path, root: Path) -> Path:
    """``gaze_data`` (without frames) whose gaze is the mouse proxy's, as `drive --mouse`
    writes it: one mouse stream per episode and a MouseGazeConfig."""
    shutil.copytree(gaze_data, root, ignore=shutil.ignore_patterns("frames"))
    reader = DatasetReader(root)
    for i in reader.episode_indices():
        display = 100.0 + reader.load_table(i)[constants.TIMESTAMP].to_numpy()
        samples = [(t + 0.004, 48.0, 40.0, True) for t in display]
        write_stream(root, i, mouse_stream(samples, list(display), 50.0, 8.0))
    MouseGazeConfig().save(root / "gaze" / "config.json")
    return root


def test_a_persons_gaze_is_refused_in_one_line_before_out_is_written(coverage, gaze_data, tmp_path):
    data = mouse_dataset(gaze_data, tmp_path / "mouse_ds")
    base = tmp_path / "base"
    shutil.copytree(coverage.base, base)
    config = run_config(base)
    (base / "config.json").write_text(json.dumps({**config, "data": str(data)}))
    out = tmp_path / "dagger"
    for _ in range(2):  # a retry is refused for the same reason, not for a half-made out
        with pytest.raises(GazedriveError) as refused:
            dagger(base, out, ONE_ROUND, progress=False)
        message = str(refused.value)
        assert "\n" not in message and message.startswith(str(base / "config.json"))
        assert "synthetic driver's gaze only; this dataset's gaze is 'mouse'" in message
        assert "does not train on gaze maps" in message
        assert not out.exists()


def test_a_driver_without_gaze_maps_daggers_without_gaze(gaze_data, tmp_path):
    # The dataset has gaze, but a raw driver never reads it: OUT/data stays meta, data and
    # frames, as before gaze-map drivers could be DAgger'd.
    base = train_driver(gaze_data, tmp_path / "raw")
    state = dagger(base, tmp_path / "dagger", ONE_ROUND, progress=False)
    data = tmp_path / "dagger" / "data"
    assert sorted(p.name for p in data.iterdir()) == ["data", "frames", "meta"]
    [added] = state["rounds"][1]["episodes"]
    assert added in DatasetReader(data).episode_indices()


def saved_gaze(data: Path, index: int) -> dict[str, object]:
    """The stream, synced gaze and maps of episode ``index`` (all of ``add_gaze``'s files)."""
    [sync] = (data / "sync").iterdir()
    [maps] = (data / "salmaps").iterdir()
    with np.load(maps / f"{episode_name(index)}.npz") as npz:
        arrays = {k: npz[k] for k in npz.files}
    return {
        "stream": read_stream(data, index),
        "sync": pd.read_parquet(sync / f"{episode_name(index)}.parquet"),
        "maps": arrays,
    }


def test_a_killed_round_is_dropped_whole_and_resumes_to_the_same_gaze(coverage, tmp_path):
    out = tmp_path / "dagger"
    shutil.copytree(coverage.out, out)
    data = out / "data"
    [index] = coverage.state["rounds"][1]["episodes"]
    assert set(coverage.state["rounds"][1]["seconds"]) == {"drive", "gaze", "train", "curve"}
    finished = saved_gaze(data, index)
    # Killed during round 1's maps: the drive, its stream and its sync written, no maps yet,
    # nothing trained, round 1 not committed to dagger.json.
    name = episode_name(index)
    [maps_folder] = (data / "salmaps").iterdir()
    (maps_folder / f"{name}.npz").unlink()
    shutil.rmtree(out / "rounds" / "round_01")
    state = json.loads((out / "dagger.json").read_text())
    (out / "dagger.json").write_text(json.dumps({**state, "rounds": state["rounds"][:1]}))

    # What the resumed round first drops: every file of the half-done episode, no other.
    others = file_hashes(data)
    drop_episodes(data, [index])
    left = [p for p in data.rglob(f"{name}.*")]
    assert left == []
    gone = {k for k in others if name in k}
    assert len(gone) == 4  # data, frames, stream, sync (its maps were never written)
    assert file_hashes(data) == {k: v for k, v in others.items() if k not in gone}

    resumed = dagger(coverage.base, out, ONE_ROUND, progress=False)
    assert resumed["rounds"][1]["episodes"] == [index]
    assert resumed["rounds"][1]["frames"] == coverage.state["rounds"][1]["frames"]
    again = saved_gaze(data, index)
    assert_same_stream(again["stream"], finished["stream"])
    pd.testing.assert_frame_equal(again["sync"], finished["sync"])
    assert again["maps"].keys() == finished["maps"].keys()
    for key, value in finished["maps"].items():
        np.testing.assert_array_equal(again["maps"][key], value)


def test_sync_and_salmaps_of_some_episodes_add_to_their_folders(gaze_data, tmp_path):
    root = copy_dataset(gaze_data, tmp_path / "ds")
    [sync] = (root / "sync").iterdir()
    [maps] = (root / "salmaps").iterdir()
    full_clocks = json.loads((sync / "clock.json").read_text())
    name = episode_name(2)
    full_sync = pd.read_parquet(sync / f"{name}.parquet")
    with np.load(maps / f"{name}.npz") as npz:
        full_maps = {k: npz[k] for k in npz.files}
    (sync / f"{name}.parquet").unlink()
    (maps / f"{name}.npz").unlink()
    (sync / "clock.json").write_text(
        json.dumps({k: v for k, v in full_clocks.items() if k != name})
    )
    overview = (maps / "overview.png").stat().st_mtime_ns
    others = {k: v for k, v in file_hashes(root).items() if name not in k and "clock" not in k}

    summary = sync_dataset(root, SyncConfig.load(sync / "config.json"), False, episodes=[2])
    assert list(summary[constants.EPISODE_INDEX]) == [2]
    assert (
        salmaps_dataset(root, SaliencyConfig.load(maps / "config.json"), None, False, [2]) == maps
    )
    # The same files as syncing and mapping everything, and every other episode kept.
    pd.testing.assert_frame_equal(pd.read_parquet(sync / f"{name}.parquet"), full_sync)
    with np.load(maps / f"{name}.npz") as npz:
        for key, value in full_maps.items():
            np.testing.assert_array_equal(npz[key], value)
    assert json.loads((sync / "clock.json").read_text()) == full_clocks
    assert (maps / "overview.png").stat().st_mtime_ns == overview  # not redrawn for a subset
    now = file_hashes(root)
    assert {k: now[k] for k in others} == others
    # An episode that has no stream (or is not synced) is named, before anything is written.
    stream_path(root, 3).unlink()
    with pytest.raises(GazedriveError, match=r"no gaze stream for episode\(s\) 3; sync needs"):
        sync_dataset(root, SyncConfig.load(sync / "config.json"), False, episodes=[3])
    (sync / f"{episode_name(3)}.parquet").unlink()
    with pytest.raises(GazedriveError, match=r"no synced gaze for episode\(s\) 3 of"):
        salmaps_dataset(root, SaliencyConfig.load(maps / "config.json"), None, False, [3])


@pytest.mark.slow  # ~7-11 s here; the coverage-loss driver runs the same gaze path by default
def test_a_perfect_gaze_driver_daggers_on_its_drives_synthetic_maps(gaze_data, tmp_path):
    base = train_driver(gaze_data, tmp_path / "pg", input="gaze", fusion="multiply")
    out = tmp_path / "dagger"
    state = dagger(base, out, ONE_ROUND, progress=False)  # its drives: PerfectGazePolicy's
    assert [r["round"] for r in state["rounds"]] == [0, 1]
    assert isinstance(policy_for(out), PerfectGazePolicy)  # OUT drives with the true map
    data = out / "data"
    reader = DatasetReader(data)
    [index] = dagger_episodes(reader)
    salmaps = SalmapsReader(data, run_config(base)["salmaps"])
    maps = salmaps.load(index, length=len(reader.load_table(index)))
    assert maps.valid.mean() > 0.5
    assert run_config(out)["salmaps"] == salmaps.hash
