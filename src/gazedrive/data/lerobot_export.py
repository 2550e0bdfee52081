"""Export a dataset to LeRobot's dataset layout v3.0: parquet frames, MP4 (or PNG) images, meta/.

The layout follows LeRobot's source at huggingface/lerobot 0.6.2, commit 7427f31801f9
(2026-08-23), ``CODEBASE_VERSION = "v3.0"`` (``lerobot/datasets/dataset_metadata.py``,
``utils.py``, ``feature_utils.py``, ``dataset_writer.py``, ``compute_stats.py``,
``video_utils.py``, ``docs/source/lerobot-dataset-v3.mdx``); lerobot 0.4.4, the newest release
for Python 3.11, writes the same v3.0 layout. The code here is ours. What is written::

    OUT/meta/info.json            codebase_version "v3.0", fps, features, totals, path templates,
                                  splits {"train": "0:k", "test": "k:n"}
    OUT/meta/stats.json           per feature: min, max, mean, std, count, q01..q99
    OUT/meta/tasks.parquet        the task text (index "task") → task_index
    OUT/meta/episodes/chunk-000/file-000.parquet
                                  one row per episode: episode_index, tasks, length, where its
                                  rows and video lie, its stats (stats/<feature>/<stat>), and
                                  gazedrive/episode_index, gazedrive/split
    OUT/data/chunk-000/file-000.parquet
                                  one row per frame, one row group per episode
    OUT/videos/observation.images.<camera>/chunk-000/file-000.mp4     (not with images=True)
    OUT/meta/gazedrive.json       where it came from: the dataset, HUD rows, camera, sync folder

Per frame (LeRobot's feature names; a key that starts with ``observation.`` is a policy input):

- ``observation.images.<camera>`` (``top`` or ``hood``): the frame as rendered, HUD included
  (``meta/gazedrive.json`` ``hud_rows`` says how many bottom rows to mask). By default
  ``video``: AV1 MP4 as LeRobot encodes it (:mod:`gazedrive.data.lerobot_video`), many
  episodes per file, found by time. With ``images=True``: ``image``, a lossless PNG in the
  parquet row (``{"bytes", "path"}``, as LeRobot embeds images).
- ``action`` float32 (3,): steer, gas, brake: the dataset's labels.
- ``observation.state`` float32 (1,): the car's measured speed (world units/s), the one
  input gazedrive's drivers take beside the frame. A (1,) feature is a scalar column, as
  LeRobot stores it.
- ``gaze.point`` float32 (2,): the synced gaze point (x, y) divided by the frame's width and
  height (0..1 inside the frame, origin top-left: docs/FORMAT.md "Coordinates"); NaN where
  ``gaze.valid`` is False. ``gaze.valid`` bool (1,). Named outside ``observation.`` so
  LeRobot does not feed gaze to a policy unless asked. Written only when a gaze source is
  given (a ``sync/`` folder); an episode the sync left out has ``gaze.valid`` False
  throughout. Its stats count valid frames only (none: null stats for that episode).
- ``timestamp`` float32: the dataset's own simulator time, from 0 at the first frame;
  ``frame_index``, ``episode_index``, ``index`` (over the whole export), ``task_index`` int64.

LeRobot finds a frame's image by its timestamp and requires frame ``i`` at ``i / fps`` (within
its 1e-4 s tolerance), with a whole fps: both are checked. ``fps`` below the dataset's keeps
every ``dataset fps / fps``-th frame (it must divide evenly). LeRobot numbers episodes
0..n-1: the train episodes come first, then the test ones (each in gazedrive's order), so
``splits`` are two ranges; ``gazedrive/episode_index`` keeps the original number.

Checked against LeRobot: the tests (tests/data/test_lerobot_export.py) read the export with
pyarrow, pandas and ffmpeg against the layout LeRobot's source documents, because LeRobot's
loader cannot run in gazedrive's environment (it imports torchvision, whose wheel for this
CPU torch needs a CUDA torch). Once, by hand, in a throwaway virtualenv: lerobot 0.4.4's
``LeRobotDataset`` loaded both an image and a video export (every frame, ``delta_timestamps``,
a DataLoader batch), with torchvision replaced by a stub giving ``transforms.ToTensor`` and,
for video, its decoder by a pure-PyAV one with LeRobot main's seek and 1e-4 s tolerance rule.

Nothing is written under OUT until everything is: the export is built in a ``.tmp-*`` folder
beside OUT and renamed into place. An OUT that exists and is not empty is refused.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import secrets
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from PIL import Image
from tqdm import tqdm

from gazedrive import __version__, constants
from gazedrive.data.folders import episode_name
from gazedrive.data.lerobot_stats import (
    QUANTILE_KEYS,
    Stats,
    as_json,
    image_stats,
    merge_stats,
    vector_stats,
)
from gazedrive.data.lerobot_video import CODECS, PIX_FMT, Mp4Stream, require_encoder
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.io import TMP_PREFIX, atomic_write

CODEBASE_VERSION = "v3.0"
LEROBOT_SOURCE = "huggingface/lerobot 0.6.2, commit 7427f31801f9 (2026-08-23)"
CHUNKS_SIZE = 1000  # files per chunk-XXX folder
DATA_FILES_SIZE_IN_MB = 100  # a data file is closed once it reaches this size
VIDEO_FILES_SIZE_IN_MB = 200  # ... a video file, this one
CHUNK_FILE = "chunk-{chunk_index:03d}/file-{file_index:03d}"
DATA_PATH = f"data/{CHUNK_FILE}.parquet"
VIDEO_PATH = "videos/{video_key}/" + CHUNK_FILE + ".mp4"
EPISODES_PATH = f"meta/episodes/{CHUNK_FILE}.parquet"
TASKS_PATH = "meta/tasks.parquet"
GAZEDRIVE_PATH = "meta/gazedrive.json"
TIMESTAMP_TOLERANCE_S = 1e-4  # LeRobotDataset's default tolerance_s

DEFAULT_TASK = "drive the lap"
IMAGE_KEY = "observation.images.{camera}"
STATE = "observation.state"
ACTION = "action"
GAZE_POINT = "gaze.point"
GAZE_VALID = "gaze.valid"
# LeRobot's DEFAULT_FEATURES: every dataset has them, after its own features.
INDEX_FEATURES = {
    "timestamp": {"dtype": "float32", "shape": [1], "names": None},
    "frame_index": {"dtype": "int64", "shape": [1], "names": None},
    "episode_index": {"dtype": "int64", "shape": [1], "names": None},
    "index": {"dtype": "int64", "shape": [1], "names": None},
    "task_index": {"dtype": "int64", "shape": [1], "names": None},
}


@dataclass(frozen=True)
class EpisodeGaze:
    """One episode's synced gaze, one point per frame, in frame pixels."""

    x: np.ndarray  # float32 (T,), NaN where not valid
    y: np.ndarray  # float32 (T,)
    valid: np.ndarray  # bool (T,)


# Gaze of a gazedrive episode, or None where it has none (the CLI reads a sync/ folder).
GazeSource = Callable[[int], EpisodeGaze | None]


@dataclass(frozen=True)
class LeRobotExportConfig:
    images: bool = False  # PNG frames in the parquet rows instead of MP4 video
    fps: int | None = None  # None: the dataset's own
    task: str = DEFAULT_TASK
    vcodec: str = "libsvtav1"  # a key of gazedrive.data.lerobot_video.CODECS
    episodes: tuple[int, ...] | None = None  # gazedrive episode numbers; None: all


@dataclass(frozen=True)
class LeRobotExport:
    """What was written."""

    out: Path
    episodes: int
    frames: int
    fps: int
    stride: int  # every stride-th dataset frame was kept
    image_key: str
    storage: str  # "video" | "image"
    vcodec: str | None
    gaze: bool
    splits: dict[str, str]


def check_out(out: str | Path) -> Path:
    """OUT may not exist yet or be an empty folder; anything else is refused in one line."""
    out = Path(out)
    if out.is_file() or (out.exists() and not out.is_dir()):
        raise GazedriveError(f"{out}: is a file; expected a new folder for the LeRobot dataset")
    if out.is_dir() and any(out.iterdir()):
        raise GazedriveError(
            f"{out}: exists and is not empty; export into a new folder (or remove this one)"
        )
    return out


def export_lerobot(
    dataset: str | Path,
    out: str | Path,
    config: LeRobotExportConfig = LeRobotExportConfig(),
    gaze: GazeSource | None = None,
    gaze_from: str | None = None,
    progress: bool = False,
) -> LeRobotExport:
    """Write ``dataset`` to ``out`` in LeRobot's layout (module docstring); ``gaze`` adds the
    ``gaze.*`` features, and ``gaze_from`` says where it came from (``meta/gazedrive.json``)."""
    out = check_out(out)
    reader = DatasetReader(dataset)
    info = reader.dataset_info
    fps, stride = _fps_and_stride(info.fps, config.fps, reader.root)
    if not config.task.strip():
        raise GazedriveError("--task: expected a description of the task, got an empty text")
    order, splits = _episode_order(reader, config.episodes)
    codec = None if config.images else CODECS.get(config.vcodec)
    if codec is None and not config.images:
        raise GazedriveError(
            f"--vcodec {config.vcodec}: expected one of {', '.join(sorted(CODECS))}"
        )
    exe = require_encoder(codec) if codec is not None else None
    height, width = info.height, info.width
    if codec is not None and (height % 2 or width % 2):
        raise GazedriveError(
            f"{reader.root}: frames are {width}×{height}; MP4 in {PIX_FMT} needs an even width "
            "and height: export with --images"
        )
    image_key = IMAGE_KEY.format(camera=info.camera)
    features = _features(image_key, height, width, fps, codec, with_gaze=gaze is not None)

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f"{TMP_PREFIX}{out.name}-{secrets.token_hex(4)}"
    tmp.mkdir()
    data = _DataFiles(tmp)
    video = _VideoFiles(tmp, image_key, width, height, fps, codec, exe) if codec else None
    rows: list[dict[str, Any]] = []  # meta/episodes, one per episode
    stats: list[dict[str, Stats]] = []  # ... and their stats, merged for meta/stats.json
    try:
        total = 0
        for new_index, (episode, split) in enumerate(
            tqdm(order, desc="export-lerobot", unit="ep", disable=not progress)
        ):
            ep = _load(reader, episode, stride, fps, gaze, width, height)
            columns = _columns(ep, new_index, total, image_key, codec is None, gaze is not None)
            row: dict[str, Any] = {
                "episode_index": new_index,
                "tasks": [config.task],
                "length": ep.length,
                **data.write(pa.table(columns)),
                "dataset_from_index": total,
                "dataset_to_index": total + ep.length,
                **(video.write(ep.frames) if video is not None else {}),
                "meta/episodes/chunk_index": 0,
                "meta/episodes/file_index": 0,
                "gazedrive/episode_index": episode,
                "gazedrive/split": split,
            }
            stats.append(_episode_stats(ep, columns, image_key, gaze is not None))
            rows.append({**row, **_stats_columns(stats[-1], features)})
            total += ep.length
        data.close()
        if video is not None:
            video.close()
        _write_meta(tmp, rows, stats, features, fps, config.task, info.env_id, splits)
        _write_json(
            tmp / GAZEDRIVE_PATH,
            {
                "gazedrive_version": __version__,
                "lerobot_layout": f"{CODEBASE_VERSION} ({LEROBOT_SOURCE})",
                "source": str(reader.root.resolve()),
                "source_fps": info.fps,
                "stride": stride,
                "camera": info.camera,
                "camera_params": info.camera_params,
                "frame_shape": list(info.frame_shape),
                "hud_rows": info.hud_rows,
                "gaze": gaze_from if gaze is not None else None,
                "episodes": {str(r["episode_index"]): r["gazedrive/episode_index"] for r in rows},
            },
        )
        os.replace(tmp, out)  # an empty OUT folder is replaced too (rename(2) allows it)
    except BaseException:  # Ctrl-C included: no half-built folder stays behind
        data.abort()
        if video is not None:
            video.abort()
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return LeRobotExport(
        out=out,
        episodes=len(rows),
        frames=sum(r["length"] for r in rows),
        fps=fps,
        stride=stride,
        image_key=image_key,
        storage="image" if codec is None else "video",
        vcodec=codec.vcodec if codec else None,
        gaze=gaze is not None,
        splits=splits,
    )


def _fps_and_stride(dataset_fps: float, wanted: int | None, root: Path) -> tuple[int, int]:
    """The export's whole fps and the frame stride that gives it."""
    if not float(dataset_fps).is_integer():
        raise GazedriveError(
            f"{root}: fps is {dataset_fps:g}; LeRobot needs a whole number of frames per second"
        )
    source = int(dataset_fps)
    if wanted is None:
        return source, 1
    if wanted < 1 or source % wanted:
        raise GazedriveError(
            f"--fps {wanted}: expected a whole number that divides the dataset's {source} fps "
            f"(e.g. {', '.join(str(d) for d in range(source, 0, -1) if source % d == 0)})"
        )
    return wanted, source // wanted


def _episode_order(
    reader: DatasetReader, wanted: Sequence[int] | None
) -> tuple[list[tuple[int, str]], dict[str, str]]:
    """(gazedrive episode, split) in export order, train first, and info.json's splits."""
    index = reader.episodes
    split_of = {
        int(i): str(s) for i, s in zip(index[constants.EPISODE_INDEX], index["split"], strict=True)
    }
    chosen = sorted(split_of) if wanted is None else list(dict.fromkeys(wanted))
    missing = [i for i in chosen if i not in split_of]
    if missing:
        have = ", ".join(str(i) for i in sorted(split_of)) or "none"
        raise GazedriveError(
            f"{reader.root}: no episode {', '.join(map(str, missing))} (the dataset has {have})"
        )
    if not chosen:
        raise GazedriveError(f"{reader.root}: no episodes to export")
    train = [
        (i, constants.SPLIT_TRAIN) for i in sorted(chosen) if split_of[i] != constants.SPLIT_TEST
    ]
    test = [
        (i, constants.SPLIT_TEST) for i in sorted(chosen) if split_of[i] == constants.SPLIT_TEST
    ]
    splits = {}
    if train:
        splits[constants.SPLIT_TRAIN] = f"0:{len(train)}"
    if test:
        splits[constants.SPLIT_TEST] = f"{len(train)}:{len(train) + len(test)}"
    return train + test, splits


def _features(
    image_key: str, height: int, width: int, fps: int, codec: Any, with_gaze: bool
) -> dict[str, dict[str, Any]]:
    image: dict[str, Any] = {
        "dtype": "image" if codec is None else "video",
        "shape": [height, width, 3],
        "names": ["height", "width", "channels"],
    }
    if codec is not None:
        image["info"] = {
            "video.height": height,
            "video.width": width,
            "video.codec": codec.stream_codec,
            "video.pix_fmt": PIX_FMT,
            "video.fps": fps,
            "video.channels": 3,
            "has_audio": False,
            "is_depth_map": False,
            **{f"video.{k}": v for k, v in codec.settings.items()},
        }
    features = {
        image_key: image,
        STATE: {"dtype": "float32", "shape": [1], "names": [constants.SPEED]},
        ACTION: {"dtype": "float32", "shape": [3], "names": list(constants.ACTION_COLUMNS)},
    }
    if with_gaze:
        features[GAZE_POINT] = {"dtype": "float32", "shape": [2], "names": ["x", "y"]}
        features[GAZE_VALID] = {"dtype": "bool", "shape": [1], "names": None}
    return {**features, **INDEX_FEATURES}


@dataclass
class _Episode:
    """One episode as exported: the kept frames and their values."""

    frames: np.ndarray  # uint8 (T, H, W, 3)
    actions: np.ndarray  # float32 (T, 3)
    speed: np.ndarray  # float32 (T,)
    timestamps: np.ndarray  # float64 (T,), from 0
    gaze_xy: np.ndarray | None  # float32 (T, 2), normalised, NaN where not valid
    gaze_valid: np.ndarray | None  # bool (T,)

    @property
    def length(self) -> int:
        return len(self.frames)


def _load(
    reader: DatasetReader,
    episode: int,
    stride: int,
    fps: int,
    gaze: GazeSource | None,
    width: int,
    height: int,
) -> _Episode:
    ep = reader.load_episode(episode)
    where = reader.root / constants.DATA_DIR / f"{episode_name(episode)}.parquet"
    if constants.SPEED not in ep.table:
        raise GazedriveError(f"{where}: missing column {constants.SPEED!r} (observation.state)")
    kept = np.arange(0, len(ep.frames), stride)
    times = ep.timestamps
    times = times[kept] - (times[0] if len(times) else 0.0)
    expected = np.arange(len(kept)) / fps
    off = np.abs(times - expected) > TIMESTAMP_TOLERANCE_S
    if off.any():
        i = int(np.argmax(off))
        raise GazedriveError(
            f"{where}: column 'timestamp' row {int(kept[i])} is {times[i]:.6f} s after the first "
            f"frame; expected {expected[i]:.6f} s (one frame per 1/{fps} s within "
            f"{TIMESTAMP_TOLERANCE_S:g} s: LeRobot finds a frame's image by its time)"
        )
    speed = ep.table[constants.SPEED].to_numpy(np.float32)[kept]
    if not np.isfinite(speed).all():
        raise GazedriveError(f"{where}: column {constants.SPEED!r} holds NaN or infinite values")
    gaze_xy = gaze_valid = None
    if gaze is not None:
        points = gaze(episode)
        if points is None:
            gaze_xy = np.full((len(kept), 2), np.nan, np.float32)
            gaze_valid = np.zeros(len(kept), bool)
        else:
            if len(points.valid) != len(ep.frames):
                raise GazedriveError(
                    f"episode {episode}: {len(points.valid)} synced gaze points for "
                    f"{len(ep.frames)} frames; run `gazedrive sync` again"
                )
            gaze_valid = np.asarray(points.valid, bool)[kept]
            xy = np.stack([np.asarray(points.x) / width, np.asarray(points.y) / height], axis=1)
            gaze_xy = np.where(gaze_valid[:, None], xy[kept], np.nan).astype(np.float32)
    return _Episode(
        frames=ep.frames[kept],
        actions=ep.actions[kept],
        speed=speed,
        timestamps=times,
        gaze_xy=gaze_xy,
        gaze_valid=gaze_valid,
    )


def _fixed_list(values: np.ndarray) -> pa.FixedSizeListArray:
    """(T, D) float32 → arrow fixed_size_list<float>[D], the type HF datasets gives a
    ``Sequence(length=D)``, which LeRobot declares for a (D,) feature."""
    return pa.FixedSizeListArray.from_arrays(
        pa.array(values.reshape(-1), pa.float32()), values.shape[1]
    )


def png_bytes(frame: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(frame).save(buffer, format="PNG", compress_level=6)
    return buffer.getvalue()


def _columns(
    ep: _Episode, episode: int, first: int, image_key: str, images: bool, with_gaze: bool
) -> dict[str, pa.Array]:
    """The episode's parquet columns, in info.json's feature order (the video is not one)."""
    n = ep.length
    columns: dict[str, pa.Array] = {}
    if images:
        columns[image_key] = pa.StructArray.from_arrays(
            [
                pa.array([png_bytes(f) for f in ep.frames], pa.binary()),
                pa.array([f"frame-{i:06d}.png" for i in range(n)], pa.string()),
            ],
            names=["bytes", "path"],
        )
    columns[STATE] = pa.array(ep.speed, pa.float32())
    columns[ACTION] = _fixed_list(ep.actions)
    if with_gaze:
        columns[GAZE_POINT] = _fixed_list(ep.gaze_xy)
        columns[GAZE_VALID] = pa.array(ep.gaze_valid, pa.bool_())
    columns["timestamp"] = pa.array(ep.timestamps.astype(np.float32), pa.float32())
    columns["frame_index"] = pa.array(np.arange(n), pa.int64())
    columns["episode_index"] = pa.array(np.full(n, episode), pa.int64())
    columns["index"] = pa.array(np.arange(first, first + n), pa.int64())
    columns["task_index"] = pa.array(np.zeros(n, np.int64), pa.int64())
    return columns


def _episode_stats(
    ep: _Episode, columns: dict[str, pa.Array], image_key: str, with_gaze: bool
) -> dict[str, Stats]:
    stats = {image_key: image_stats(ep.frames), STATE: vector_stats(ep.speed)}
    stats[ACTION] = vector_stats(ep.actions)
    if with_gaze:
        if ep.gaze_valid.any():
            stats[GAZE_POINT] = vector_stats(ep.gaze_xy[ep.gaze_valid])
        stats[GAZE_VALID] = vector_stats(ep.gaze_valid)
    for key in INDEX_FEATURES:
        stats[key] = vector_stats(columns[key].to_numpy())
    return stats


def _stats_columns(stats: dict[str, Stats], features: dict[str, Any]) -> dict[str, Any]:
    """An episode's stats as meta/episodes columns ``stats/<feature>/<stat>``; a feature
    without stats in this episode (gaze.point where no frame has valid gaze) gets nulls."""
    columns: dict[str, Any] = {}
    for key in features:
        numbers = as_json({key: stats[key]})[key] if key in stats else None
        for name in ("min", "max", "mean", "std", "count", *QUANTILE_KEYS):
            columns[f"stats/{key}/{name}"] = numbers[name] if numbers else None
    return columns


def _next_file(chunk: int, file: int) -> tuple[int, int]:
    """The file after ``chunk-<chunk>/file-<file>``: CHUNKS_SIZE files per chunk folder."""
    return (chunk + 1, 0) if file == CHUNKS_SIZE - 1 else (chunk, file + 1)


class _DataFiles:
    """data/chunk-XXX/file-XXX.parquet: episodes appended as row groups; a file that has
    reached DATA_FILES_SIZE_IN_MB is closed and the next episode starts a new one."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.chunk, self.file = 0, 0
        self._writer: pq.ParquetWriter | None = None
        self._path: Path | None = None

    def write(self, table: pa.Table) -> dict[str, int]:
        if self._writer is not None and self._path.stat().st_size >= DATA_FILES_SIZE_IN_MB * 2**20:
            self._writer.close()
            self._writer = None
            self.chunk, self.file = _next_file(self.chunk, self.file)
        if self._writer is None:
            self._path = self.root / DATA_PATH.format(chunk_index=self.chunk, file_index=self.file)
            self._path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = pq.ParquetWriter(self._path, table.schema, compression="snappy")
        self._writer.write_table(table)  # one row group per episode, as LeRobot writes
        return {"data/chunk_index": self.chunk, "data/file_index": self.file}

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def abort(self) -> None:
        with contextlib.suppress(OSError, pa.ArrowException):  # the folder is removed anyway
            self.close()


class _VideoFiles:
    """videos/<key>/chunk-XXX/file-XXX.mp4: episodes appended to one MP4 stream; a file that
    has reached VIDEO_FILES_SIZE_IN_MB is closed and the next episode starts a new one."""

    def __init__(
        self, root: Path, key: str, width: int, height: int, fps: int, codec: Any, exe: str
    ) -> None:
        self.root, self.key, self.fps = root, key, fps
        self.size, self.codec, self.exe = (width, height), codec, exe
        self.chunk, self.file = 0, 0
        self._stream: Mp4Stream | None = None

    def write(self, frames: np.ndarray) -> dict[str, Any]:
        if self._stream is not None and self._stream.size_bytes() >= VIDEO_FILES_SIZE_IN_MB * 2**20:
            self._stream.close()
            self._stream = None
            self.chunk, self.file = _next_file(self.chunk, self.file)
        if self._stream is None:
            path = self.root / VIDEO_PATH.format(
                video_key=self.key, chunk_index=self.chunk, file_index=self.file
            )
            path.parent.mkdir(parents=True, exist_ok=True)
            self._stream = Mp4Stream(path, *self.size, self.fps, self.codec, self.exe)
        start = self._stream.frames
        self._stream.write(frames)
        prefix = f"videos/{self.key}"
        return {
            f"{prefix}/chunk_index": self.chunk,
            f"{prefix}/file_index": self.file,
            f"{prefix}/from_timestamp": start / self.fps,
            f"{prefix}/to_timestamp": (start + len(frames)) / self.fps,
        }

    def close(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._stream = None

    def abort(self) -> None:
        if self._stream is not None:
            self._stream.abort()
            self._stream = None


def _write_meta(
    root: Path,
    rows: list[dict[str, Any]],
    stats: list[dict[str, Stats]],
    features: dict[str, dict[str, Any]],
    fps: int,
    task: str,
    robot_type: str,
    splits: dict[str, str],
) -> None:
    # A feature without stats in any episode (gaze.point where no frame has valid gaze) has
    # none in stats.json either.
    merged = {
        key: merge_stats([s[key] for s in stats if key in s])
        for key in features
        if any(key in s for s in stats)
    }
    episodes = pa.Table.from_pylist(rows)
    path = root / EPISODES_PATH.format(chunk_index=0, file_index=0)
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(episodes, path, compression="snappy")
    # LeRobot reads tasks with pandas: the task text is the frame's index, named "task".
    tasks = pd.DataFrame({"task_index": [0]}, index=pd.Index([task], name="task"))
    tasks.to_parquet(root / TASKS_PATH)
    _write_json(root / "meta/stats.json", as_json(merged))
    info = {
        "codebase_version": CODEBASE_VERSION,
        "robot_type": robot_type,
        "total_episodes": len(rows),
        "total_frames": sum(r["length"] for r in rows),
        "total_tasks": 1,
        "chunks_size": CHUNKS_SIZE,
        "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB,
        "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
        "fps": fps,
        "splits": splits,
        "data_path": DATA_PATH,
        "video_path": VIDEO_PATH if any(f["dtype"] == "video" for f in features.values()) else None,
        "features": features,
    }
    _write_json(root / "meta/info.json", info)


def _write_json(path: Path, obj: Any) -> None:
    """Strict JSON (no NaN) in the order given, which for info.json is LeRobot's: the
    dataset's features first, then the index features."""
    text = json.dumps(obj, indent=4, allow_nan=False) + "\n"
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))
