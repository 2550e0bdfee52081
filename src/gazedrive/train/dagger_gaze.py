"""The gaze of DAgger's drives, for drivers that train on the true gaze maps (``input: gaze``).

A driver trained on gaze maps (the training-only fusions coverage-loss, gaze-dropout and
gaze-reg, and the perfect-gaze bound) needs a map for every frame it trains on, so DAgger's
drives need gaze too. They get the synthetic driver's: :func:`check_gaze` first makes sure
that the base dataset's gaze is that model's (a person's gaze cannot be had for a drive
nobody watched), :func:`link_gaze` puts the base dataset's streams, the sync folder and the
salmaps folder the base run trained with into the aggregated dataset, and :func:`add_gaze`
writes each round's new episodes into the same three places with the settings saved there:
``synthesize`` on the recorded drive, then sync, then the maps. See
:mod:`gazedrive.train.dagger` for why the offline model, not the env's online gaze.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from pathlib import Path

from gazedrive import constants
from gazedrive.data.folders import CONFIG_FILE, episode_name
from gazedrive.data.salmaps import SalmapsReader
from gazedrive.errors import GazedriveError
from gazedrive.gaze.maps.saliency import SaliencyConfig, salmaps_dataset
from gazedrive.gaze.stream import read_stream, stream_episodes, stream_path
from gazedrive.gaze.sync.config import SyncConfig
from gazedrive.gaze.sync.dataset import sync_dataset, sync_folder
from gazedrive.gaze.synth.config import SynthGazeConfig
from gazedrive.gaze.synth.episodes import synth_dataset
from gazedrive.io import TMP_PREFIX, atomic_write, read_json
from gazedrive.models.run_info import RunInfo

SYNTHETIC = "synthetic"  # the stream source synthesize writes (gazedrive.gaze.stream.SOURCES)
GAZE_CONFIG = Path(constants.GAZE_DIR) / CONFIG_FILE


@dataclass(frozen=True)
class GazeFolders:
    """The folders (relative to a dataset root) a gaze-map driver's maps come from."""

    sync: Path  # sync/<hash>: the synced gaze its maps were made from
    salmaps: Path  # salmaps/<hash>: the maps it trained on (its config's ``salmaps``)


def check_gaze(base_run: Path, base: RunInfo) -> GazeFolders | None:
    """None for a driver that does not train on gaze maps (its DAgger needs no gaze);
    otherwise the folders its maps come from, once the base dataset is known to hold only
    the synthetic model's gaze, with settings that rebuild those folders' hashes. Reads
    only: it runs before anything is written to DAgger's folder."""
    if base.input != "gaze":
        return None
    data, where = Path(base.data), base_run / CONFIG_FILE
    person = _person_gaze(data)
    if person is not None:
        raise GazedriveError(
            f"{where}: DAgger's drives can get the synthetic driver's gaze only; this "
            f"dataset's gaze is {person}: its DAgger episodes would have no maps; DAgger a "
            "driver that does not train on gaze maps (input raw, roadsal or autotasksal)"
        )
    salmaps = SalmapsReader(data, base.config.get("salmaps"))
    sync = sync_folder(data, salmaps.config.get("sync_hash") or None)
    for folder, kind, verb in (
        (sync, SyncConfig, "sync"),
        (salmaps.folder, SaliencyConfig, "salmaps"),
    ):
        # A round writes with the config saved there; it must land in that same folder.
        rebuilt = kind.load(folder / CONFIG_FILE).config_hash()
        if rebuilt != folder.name:
            raise GazedriveError(
                f"{folder / CONFIG_FILE}: its settings hash to {rebuilt}, not to the folder's "
                f"name {folder.name}; DAgger could not add its drives' gaze to that folder "
                f"(rerun `gazedrive {verb}` on {data})"
            )
    return GazeFolders(sync=sync.relative_to(data), salmaps=salmaps.folder.relative_to(data))


def _person_gaze(data: Path) -> str | None:
    """What the dataset's gaze is when not the synthetic model's (a stream's source, or what
    its gaze/config.json says), None when every stream and the config are synthetic."""
    for i in stream_episodes(data):
        source = read_stream(data, i).source
        if source != SYNTHETIC:
            return f"{source!r} (episode {i}'s stream)"
    path = data / GAZE_CONFIG
    if not path.is_file():
        return f"unknown ({path} is missing)"
    saved = read_json(path, "the gaze stage's config").get("config")
    if saved != SynthGazeConfig.__name__:
        return f"{saved!r} (its {GAZE_CONFIG})"
    return None


def link_gaze(source: Path, target: Path, folders: GazeFolders) -> None:
    """The base dataset's gaze streams and ``gaze/config.json``, and its sync and salmaps
    folders ``folders``, into ``target`` at the same paths: hard links (copies across
    devices). Nothing is ever written through these links: every later write (a new
    episode's files, a merged clock.json, a config saved again) is a temporary file renamed
    over the name, which replaces the link and leaves the base dataset's file as it was."""
    for sub in (Path(constants.GAZE_DIR), folders.sync, folders.salmaps):
        files = sorted(p for p in (source / sub).iterdir() if p.is_file())
        files = [p for p in files if not p.name.startswith(TMP_PREFIX)]  # a killed write's
        # config.json last: it marks a sync or salmaps folder complete (pick_config_folder).
        for path in sorted(files, key=lambda p: p.name == CONFIG_FILE):
            link_file(path, target / sub / path.name)


def link_file(path: Path, dest: Path) -> None:
    """``dest`` as a hard link to ``path`` (a copy across devices); an existing one is kept."""
    if dest.exists():
        return
    dest.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(path, dest)
    except OSError:  # a copy is written whole or not at all: a rerun skips what exists
        atomic_write(dest, lambda tmp: shutil.copy2(path, tmp))


def gaze_files(data: Path, index: int) -> list[Path]:
    """What :func:`add_gaze` derives from episode ``index``, in the order it writes them:
    the stream, then the synced gaze and the maps in every sync and salmaps folder."""
    name = episode_name(index)
    return [
        stream_path(data, index),
        *sorted((data / constants.SYNC_DIR).glob(f"*/{name}.parquet")),
        *sorted((data / constants.SALMAPS_DIR).glob(f"*/{name}.npz")),
    ]


def add_gaze(data: Path, folders: GazeFolders, episodes: list[int], progress: bool) -> None:
    """The gaze of DAgger's new ``episodes`` (those whose drive was written): the synthetic
    stream, exactly as ``gazedrive gaze synth`` makes it, then its sync and its maps, each
    with the settings saved in the folder it joins."""
    written = [
        i for i in episodes if (data / constants.DATA_DIR / f"{episode_name(i)}.parquet").is_file()
    ]
    if not written:
        return
    synth_dataset(
        data, SynthGazeConfig.load(data / GAZE_CONFIG), episodes=written, progress=progress
    )
    sync = SyncConfig.load(data / folders.sync / CONFIG_FILE)
    sync_dataset(data, sync, progress=progress, episodes=written)
    saliency = SaliencyConfig.load(data / folders.salmaps / CONFIG_FILE)
    salmaps_dataset(data, saliency, progress=progress, episodes=written)
