"""``gazedrive check``: validate every file of a dataset folder, one problem per line."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from gazedrive import constants
from gazedrive.cli.arguments import verb_parser
from gazedrive.data.episode_index import build_index, episode_data_files
from gazedrive.data.folders import episode_files, episode_index, episode_name
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.io import read_json

EPILOG = """\
examples:
  gazedrive check runs/demo                       # info.json, index, every episode's files
  gazedrive check runs/demo --gaze --sync --salmaps

Reads every frame of every episode (slower than `gazedrive info`, which reads the index
only). Prints each problem as `FILE: what is wrong`, then a summary line; the exit code is
0 when nothing is wrong and 2 otherwise.
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = verb_parser(
        sub,
        "check",
        help="validate every file of a dataset (and its gaze, sync and salmaps folders)",
        description="Read and check meta/info.json, meta/episodes.parquet and every "
        "episode's data parquet and frames npz against the format (docs/FORMAT.md); "
        "optionally the gaze streams, sync folders and saliency maps.",
        epilog=EPILOG,
    )
    p.add_argument("dataset", help="folder written by `gazedrive collect`")
    p.add_argument("--gaze", action="store_true", help="also check gaze/ep_*.parquet streams")
    p.add_argument("--sync", action="store_true", help="also check every sync/<hash>/ folder")
    p.add_argument("--salmaps", action="store_true", help="also check every salmaps/<hash>/ folder")
    p.set_defaults(func=run)


class Problems:
    """Collects one-line problems; ``attempt`` turns a GazedriveError into one."""

    def __init__(self) -> None:
        self.lines: list[str] = []

    def add(self, message: str) -> None:
        line = " ".join(str(message).split())  # one line, whatever the message held
        self.lines.append(line)
        print(line, flush=True)

    def attempt(self, check: Callable[[], Any]) -> Any:
        try:
            return check()
        except GazedriveError as exc:
            self.add(str(exc))
            return None


def run(args: argparse.Namespace) -> int:
    root = Path(args.dataset)
    problems = Problems()
    reader = problems.attempt(lambda: DatasetReader(root))
    lengths: dict[int, int] = {}
    if reader is not None:
        lengths = check_episodes(reader, problems)
        check_index(reader, lengths, problems)
        if args.gaze:
            check_gaze(root, lengths, problems)
        if args.sync:
            check_sync(root, lengths, problems)
        if args.salmaps:
            check_salmaps(reader, lengths, problems)
    n = len(problems.lines)
    extras = [name for name in ("gaze", "sync", "salmaps") if getattr(args, name)]
    episodes = len(episode_data_files(root)) if reader is not None else 0
    summary = f"{root}: checked {episodes} episode(s)" + (
        f" with {', '.join(extras)}" if extras else ""
    )
    print(f"{summary}: {n} problem{'s' if n != 1 else ''}" if n else f"{summary}: no problems")
    return 2 if n else 0


def check_episodes(reader: DatasetReader, problems: Problems) -> dict[int, int]:
    """Every episode's data and frames files; return the frame count of each readable one."""
    lengths: dict[int, int] = {}
    for data_file in episode_data_files(reader.root):
        index = problems.attempt(lambda f=data_file: episode_index(f))
        if index is None:
            continue
        table = problems.attempt(lambda i=index: reader.load_table(i))
        meta = problems.attempt(lambda i=index: reader.load_meta(i))
        frames = problems.attempt(lambda i=index: reader.load_frames(i))
        problems.attempt(lambda i=index: reader.load_track(i))
        frames_file = reader.root / constants.FRAMES_DIR / f"{episode_name(index)}.npz"
        if table is None:
            continue
        n = len(table)
        if frames is not None and len(frames) != n:
            problems.add(f"{frames_file}: {len(frames)} frames but the data file has {n} rows")
        if meta is not None and meta.get("length", n) != n:
            problems.add(
                f"{data_file}: metadata 'length' is {meta.get('length')!r} but the table has "
                f"{n} rows"
            )
        lengths[index] = n
    return lengths


def check_index(reader: DatasetReader, lengths: dict[int, int], problems: Problems) -> None:
    """meta/episodes.parquet is readable and lists exactly the episodes, with their lengths."""
    stored = problems.attempt(reader.read_index)
    if stored is None:
        return
    path = reader.index_path
    listed = {
        int(i): int(n)
        for i, n in zip(stored[constants.EPISODE_INDEX], stored["length"], strict=True)
    }
    try:
        expected = build_index(reader.root)
    except GazedriveError:
        return  # a damaged episode file, already reported
    present = {int(i) for i in expected[constants.EPISODE_INDEX]}
    stale = sorted(set(listed) ^ present)
    if stale:
        shown = ", ".join(str(i) for i in stale[:10]) + (" ..." if len(stale) > 10 else "")
        problems.add(
            f"{path}: out of date, it and the episode files disagree on episode(s) {shown}; "
            "rebuild it with gazedrive.data.writer.rebuild_index"
        )
    wrong = sorted(i for i in set(listed) & set(lengths) if listed[i] != lengths[i])
    if wrong:
        problems.add(
            f"{path}: column 'length' disagrees with the data files for episode(s) "
            f"{', '.join(str(i) for i in wrong[:10])}"
        )


def check_gaze(root: Path, lengths: dict[int, int], problems: Problems) -> None:
    from gazedrive.gaze.stream import read_stream_file

    folder = root / constants.GAZE_DIR
    files = episode_files(folder, ".parquet")
    if not files:
        problems.add(f"{folder}: no gaze streams (run `gazedrive gaze synth` or an import)")
        return
    config = folder / "config.json"
    if config.exists():
        problems.attempt(lambda: read_json(config, "the gaze source config"))
    for path in files:
        problems.attempt(lambda p=path: read_stream_file(p))
        _check_known_episode(path, lengths, problems)


def check_sync(root: Path, lengths: dict[int, int], problems: Problems) -> None:
    base = root / constants.SYNC_DIR
    folders = sorted(p for p in base.glob("*") if p.is_dir())
    if not folders:
        problems.add(f"{base}: no sync output (run `gazedrive sync`)")
        return
    for folder in folders:
        config = folder / "config.json"
        if not config.is_file():
            problems.add(f"{config}: missing (the sync folder is incomplete)")
            continue
        problems.attempt(lambda c=config: read_json(c, "the sync config"))
        problems.attempt(lambda f=folder: read_json(f / "clock.json", "the fitted clocks"))
        for path in episode_files(folder, ".parquet"):
            problems.attempt(lambda p=path: _check_sync_file(p, lengths))


def _check_sync_file(path: Path, lengths: dict[int, int]) -> None:
    from gazedrive.gaze.sync.dataset import load_sync

    index = episode_index(path)
    table = load_sync(path.parent.parent.parent, path.parent.name, index)  # columns checked
    if index not in lengths:
        raise GazedriveError(f"{path}: episode {index} is not in the dataset")
    n = lengths[index]
    frame_index = table["frame_index"].to_numpy()
    if len(table) != n or not np.array_equal(frame_index, np.arange(n)):
        raise GazedriveError(
            f"{path}: column 'frame_index' should be 0..{n - 1} (one row per frame), got "
            f"{len(table)} rows"
        )


def check_salmaps(reader: DatasetReader, lengths: dict[int, int], problems: Problems) -> None:
    from gazedrive.data.salmaps import SalmapsReader

    base = reader.root / constants.SALMAPS_DIR
    folders = sorted(p for p in base.glob("*") if p.is_dir())
    if not folders:
        problems.add(f"{base}: no saliency maps (run `gazedrive salmaps`)")
        return
    shape = reader.frame_shape[:2]
    for folder in folders:
        if not (folder / "config.json").is_file():
            problems.add(f"{folder / 'config.json'}: missing (the salmaps folder is incomplete)")
            continue
        maps = problems.attempt(lambda f=folder: SalmapsReader(reader.root, f.name))
        indices = None if maps is None else problems.attempt(maps.episode_indices)
        for index in indices or []:
            path = folder / f"{episode_name(index)}.npz"
            if index not in lengths:
                problems.add(f"{path}: episode {index} is not in the dataset (or unreadable)")
                continue
            problems.attempt(lambda i=index, m=maps: m.load(i, shape, lengths[i]))


def _check_known_episode(path: Path, lengths: dict[int, int], problems: Problems) -> None:
    try:
        index = episode_index(path)
    except GazedriveError as exc:
        problems.add(str(exc))
        return
    if index not in lengths:
        problems.add(f"{path}: episode {index} is not in the dataset (or unreadable)")
