"""A user's own dataset as a reproduction's data: checked, linked in, its gaze and split chosen.

``gazedrive reproduce --data DS`` runs every stage after collection on a dataset the user
recorded (``drive --human``, ``collect``, DAgger's episodes, any mix) with gaze from any source
(an import, a live recorder, or the synthetic model). The dataset is not written to: the
reproduction's ``OUT/data/`` is a copy of it in which every large file (frames, episode tables,
gaze streams) is a hard link to the user's file where the filesystem allows one, a copy
otherwise. Linking is safe because gazedrive never writes a file in place: sync, salmaps and
a changed split write new files and rename them over the old names, which leaves the user's
inode untouched. The dataset's own ``sync/`` and ``salmaps/`` are not taken over: the stages
make them again with the reproduction's settings.

What the data lacks is said before any work, in one line naming the episodes: gaze on only
some episodes (the saliency stages would train on holes), or no test episode (Table 1 has
nothing to score).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

from gazedrive import constants
from gazedrive.data.folders import episode_name
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.gaze.stream import stream_episodes

GAZE_CHOICES = ("auto", "dataset", "synthetic")
# Folders of a dataset that a reproduction remakes with its own settings, never links.
REMADE = (constants.SYNC_DIR, constants.SALMAPS_DIR)
LINK_MIN_BYTES = 64 * 1024  # smaller files (JSON, the index) are copied: cheap and private


@dataclass(frozen=True)
class UserData:
    """Where a reproduction's data comes from, resolved: what ``reproduce.json`` records."""

    source: str  # the dataset folder, absolute
    gaze: str  # "dataset": its own streams; "synthetic": the model makes them
    test_episodes: tuple[int, ...] | None  # None: the dataset's own split
    fingerprint: str  # of the dataset's files: a changed dataset is a new reproduction

    def to_dict(self) -> dict[str, Any]:
        record = asdict(self)
        record["test_episodes"] = None if self.test_episodes is None else list(self.test_episodes)
        return record


def plan_user_data(
    source: str | Path, gaze: str = "auto", test_episodes: list[int] | None = None
) -> UserData:
    """Check ``source`` can be reproduced from and resolve the choices, before any work."""
    root = Path(source).resolve()
    if not (root / constants.META_DIR / constants.INFO_FILE).is_file():
        raise GazedriveError(
            f"{source}: not a gazedrive dataset (no {constants.META_DIR}/{constants.INFO_FILE}); "
            "--data takes the folder of `collect`, `drive --human` or an import"
        )
    if gaze not in GAZE_CHOICES:
        raise GazedriveError(f"--gaze {gaze}: expected one of {', '.join(GAZE_CHOICES)}")
    reader = DatasetReader(root)
    episodes = reader.episode_indices()
    if not episodes:
        raise GazedriveError(f"{root}: holds no complete episode")
    have = set(stream_episodes(root))
    lacking = [i for i in episodes if i not in have]
    if gaze == "auto":
        gaze = "synthetic" if not have else "dataset"
    if gaze == "dataset" and lacking:
        raise GazedriveError(
            f"{root}: episode(s) {_listed(lacking)} have no gaze stream, so the gaze stages "
            "(sync, salmaps, RoadSal, SalFCN, saliency metrics) would train on holes; import "
            "their gaze, or give --gaze synthetic to model every episode's gaze"
        )
    if test_episodes is not None:
        unknown = sorted(set(test_episodes) - set(episodes))
        if unknown:
            raise GazedriveError(
                f"--test-episodes: {root} has no episode(s) {_listed(unknown)} "
                f"(it has {_listed(episodes)})"
            )
        test = sorted(set(test_episodes))
    else:
        test = reader.episode_indices(constants.SPLIT_TEST)
    if not test:
        raise GazedriveError(
            f"{root}: no test episode (every fifth episode is one, and this dataset has "
            f"{len(episodes)}); name the held-out ones with --test-episodes I[,J...]"
        )
    if len(test) == len(episodes):
        raise GazedriveError(
            f"--test-episodes: every episode of {root} would be held out; training needs one"
        )
    return UserData(
        str(root),
        gaze,
        None if test_episodes is None else tuple(test),
        fingerprint(root),
    )


def _listed(indices: list[int], most: int = 8) -> str:
    shown = ", ".join(map(str, indices[:most]))
    return shown + (f", ... ({len(indices)} in all)" if len(indices) > most else "")


def _dataset_files(root: Path) -> list[Path]:
    """The dataset's files a reproduction takes, relative to ``root``: not sync/salmaps,
    temporaries or lock files."""
    files = []
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root)
        if not path.is_file() or rel.parts[0] in REMADE:
            continue
        if any(part.startswith(".") for part in rel.parts):  # .tmp-* leftovers, locks
            continue
        files.append(rel)
    return files


def fingerprint(root: Path) -> str:
    """A hash of every taken file's name, size and modification time (not its bytes: a
    paper-sized dataset is gigabytes, and a rewrite changes the time)."""
    digest = hashlib.sha256()
    for rel in _dataset_files(root):
        stat = (root / rel).stat()
        digest.update(f"{rel.as_posix()}\0{stat.st_size}\0{stat.st_mtime_ns}\n".encode())
    return digest.hexdigest()[:16]


def link_dataset(plan: UserData, dest: Path) -> None:
    """Make ``dest`` the reproduction's copy of the dataset (hard links for large files),
    with the planned split; built beside ``dest`` and renamed into place, so a killed stage
    leaves either no ``dest`` or a whole one."""
    source = Path(plan.source)
    if fingerprint(source) != plan.fingerprint:
        raise GazedriveError(f"{source}: changed while the reproduction was being set up")
    building = dest.with_name(f".{dest.name}.building")
    if building.exists():
        shutil.rmtree(building)
    for rel in _dataset_files(source):
        src, dst = source / rel, building / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        if src.stat().st_size >= LINK_MIN_BYTES:
            try:
                os.link(src, dst)
                continue
            except OSError:  # another filesystem, or linking not allowed: copy
                pass
        shutil.copy2(src, dst)
    if plan.test_episodes is not None:
        _set_split(building, set(plan.test_episodes))
    if dest.exists():
        shutil.rmtree(dest)
    building.rename(dest)


def _set_split(root: Path, test: set[int]) -> None:
    """Rewrite each episode's split metadata (a new file renamed over the link, so the
    user's file keeps its own), then the index."""
    from gazedrive.data.writer import rebuild_index
    from gazedrive.io import atomic_path

    for index in DatasetReader(root).episode_indices():
        path = root / constants.DATA_DIR / f"{episode_name(index)}.parquet"
        table = pq.read_table(path)
        meta = json.loads(table.schema.metadata[constants.PARQUET_META_KEY])
        split = constants.SPLIT_TEST if index in test else constants.SPLIT_TRAIN
        if meta.get("split") == split:
            continue
        meta["split"] = split
        table = table.replace_schema_metadata({constants.PARQUET_META_KEY: json.dumps(meta)})
        with atomic_path(path) as tmp:
            pq.write_table(table, tmp)
    rebuild_index(root)


def held_out_tracks_driven(plan: UserData) -> list[int]:
    """Episodes of the dataset that drove a track the closed loop holds out (seeds from
    :data:`gazedrive.eval.closed_loop.HELD_OUT_SEED_BASE`): their closed-loop scores would
    not be on unseen tracks."""
    from gazedrive.eval.closed_loop import HELD_OUT_SEED_BASE

    index = DatasetReader(plan.source).episodes
    if "seed" not in index:
        return []
    driven = index[index["seed"] >= HELD_OUT_SEED_BASE]
    return sorted(int(i) for i in driven[constants.EPISODE_INDEX])
