"""The report's paragraph on a reproduction's data: who drove, which gaze, how much of it.

Read from the reproduction's ``data/`` folder only (stream metadata, not samples; the sync
output's ``valid`` column), so it costs nothing beside the evaluation. Collected data names
the oracle and the synthetic gaze model; a user's dataset (``reproduce --data``) names its
tracker's format, the person or device where the stream recorded one, and how many frames
had valid gaze after sync.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from gazedrive import constants
from gazedrive.data.folders import episode_name
from gazedrive.data.info import DatasetInfo
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.gaze.stream import stream_episodes, stream_path

# How each gaze source reads in a report.
SOURCE_NAMES = {
    "synthetic": "the synthetic driver-gaze model",
    "ogama-text": "OGAMA (text export)",
    "ogama-db": "OGAMA (project database)",
    "tobii": "Tobii Pro, recorded live (tobii_research)",
    "tobii-prolab": "Tobii Pro Lab (export)",
    "eyelink": "EyeLink (ASC or EDF)",
    "mouse": "the mouse pointer (a gaze proxy)",
}
# Stream metadata keys that say which tracker or person recorded a stream.
WHO_KEYS = ("tracker", "device", "model", "subject", "participant")


def data_summary(root: str | Path) -> dict[str, Any]:
    """What a report says of a reproduction's data: episodes and who drove them, the gaze
    sources and trackers, and how many frames had valid gaze after sync."""
    root = Path(root)
    reader = DatasetReader(root)
    episodes = reader.episode_indices()
    info = DatasetInfo.read(root)
    sources: dict[str, list[int]] = {}
    who: set[str] = set()
    for i in stream_episodes(root):
        if i not in set(episodes):
            continue
        meta = _stream_meta(stream_path(root, i))
        sources.setdefault(str(meta.get("source", "unknown")), []).append(i)
        who |= {f"{k} {meta[k]}" for k in WHO_KEYS if meta.get(k) not in (None, "")}
    frames = valid = 0
    synced = _latest_sync(root)
    for i in episodes:
        path = synced / f"{episode_name(i)}.parquet" if synced else None
        length = len(reader.load_table(i))
        frames += length
        if path is not None and path.is_file():
            valid += int(np.asarray(pq.read_table(path, columns=["valid"])["valid"]).sum())
    return {
        "episodes": len(episodes),
        "test_episodes": reader.episode_indices(constants.SPLIT_TEST),
        "driver": _driver(info),
        "camera": info.camera,
        "gaze_sources": {k: sorted(v) for k, v in sorted(sources.items())},
        "recorded_by": sorted(who),
        "frames": frames,
        "valid_gaze_frames": valid if synced else None,
    }


def _driver(info: DatasetInfo) -> str:
    """Who drove: ``drive --human`` records {"driver": "human"}; collect, the oracle."""
    drive = info.extra.get("drive")
    if isinstance(drive, dict) and drive.get("driver"):
        return "a person" if drive["driver"] == "human" else str(drive["driver"])
    return "the oracle (collect)" if info.collect else "an unnamed writer"


def _stream_meta(path: Path) -> dict[str, Any]:
    try:
        raw = (pq.read_schema(path).metadata or {}).get(constants.PARQUET_META_KEY, b"{}")
        meta = json.loads(raw)
    except (OSError, ValueError):
        return {"source": "unreadable"}
    return meta if isinstance(meta, dict) else {}


def _latest_sync(root: Path) -> Path | None:
    from gazedrive.gaze.sync.dataset import sync_folder

    try:
        return sync_folder(root)
    except GazedriveError:
        return None


def summary_sentence(summary: dict[str, Any]) -> str:
    """The report's one paragraph on the data."""
    sources = summary["gaze_sources"]
    if sources:
        named = "; ".join(
            f"{SOURCE_NAMES.get(s, s)} on episode(s) {listed(eps)}" for s, eps in sources.items()
        )
    else:
        named = "none"
    who = f" (recorded by {', '.join(summary['recorded_by'])})" if summary["recorded_by"] else ""
    valid = summary["valid_gaze_frames"]
    frames = summary["frames"]
    share = (
        f"{valid} of {frames} frames ({valid / max(frames, 1):.0%}) had valid gaze after sync"
        if valid is not None
        else "no synced gaze"
    )
    return (
        f"Data: {summary['episodes']} episodes driven by {summary['driver']} through the "
        f"{summary['camera']} camera (test episodes {listed(summary['test_episodes'])}); "
        f"gaze source: {named}{who}; {share}."
    )


def listed(indices: list[int], most: int = 8) -> str:
    shown = ", ".join(map(str, indices[:most]))
    return shown + (f", ... ({len(indices)} in all)" if len(indices) > most else "")


def data_lines(root: Path) -> list[str]:
    """The summary's line on the data, or none where ``root`` holds no readable dataset (a
    report of a hand-assembled folder whose data moved)."""
    if not (root / constants.META_DIR / constants.INFO_FILE).is_file():
        return []
    try:
        return [summary_sentence(data_summary(root))]
    except GazedriveError:
        return []
