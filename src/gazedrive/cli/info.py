"""``gazedrive info``: summarise a dataset folder."""

from __future__ import annotations

import argparse
from pathlib import Path

from gazedrive import constants
from gazedrive.cli.arguments import verb_parser
from gazedrive.data.folders import episode_name
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError


def register(sub: argparse._SubParsersAction) -> None:
    p = verb_parser(
        sub,
        "info",
        help="summarise a dataset: episodes, frames, returns, laps, splits",
        description="Summarise a dataset folder from its index (fast: no frame is read; "
        "`gazedrive check` reads every file). What it does see damaged (an unreadable "
        "index, an episode file that is missing or empty) is listed after the summary, "
        "which then exits 1.",
        epilog="examples:\n  gazedrive info runs/repro/data\n  gazedrive info runs/demo | head -3\n",
    )
    p.add_argument("dataset", help="folder written by `gazedrive collect`")
    p.set_defaults(func=run)


def damage_seen(reader: DatasetReader) -> list[str]:
    """What a summary can see is damaged without reading frames: the index, and episode
    files (data, frames, gaze) that are missing or empty. ``check`` reads them all."""
    problems = []
    try:
        reader.read_index()
    except GazedriveError as exc:
        problems.append(f"{exc} (the summary is computed from the episodes' own files)")
    root = reader.root
    for episode in reader.episode_indices():
        name = episode_name(episode)
        for sub, suffix in ((constants.DATA_DIR, ".parquet"), (constants.FRAMES_DIR, ".npz")):
            path = root / sub / f"{name}{suffix}"
            problems += _missing_or_empty(path, required=True)
    for path in sorted((root / constants.GAZE_DIR).glob("ep_*.parquet")):
        problems += _missing_or_empty(path, required=False)
    return problems


def _missing_or_empty(path: Path, required: bool) -> list[str]:
    if not path.is_file():
        return [f"{path}: missing"] if required else []
    return [f"{path}: empty (0 bytes)"] if path.stat().st_size == 0 else []


def run(args: argparse.Namespace) -> int:
    reader = DatasetReader(args.dataset)
    eps = reader.episodes
    problems = damage_seen(reader)
    print(f"dataset      {reader.root}")
    info = reader.dataset_info
    print(
        f"simulator    {info.env_id} @ {info.fps:g} fps, camera {info.camera}, "
        f"frames {list(info.frame_shape)}, HUD rows {info.hud_rows}"
    )
    if not len(eps):
        print("episodes     0")
        return _report(problems, reader.root)
    print(
        f"episodes     {len(eps)}  (train {int((eps['split'] == constants.SPLIT_TRAIN).sum())}, "
        f"test {int((eps['split'] == constants.SPLIT_TEST).sum())})"
    )
    print(f"frames       {int(eps['length'].sum())}  (mean {eps['length'].mean():.0f} per episode)")
    print(
        f"mean return  {eps['return'].mean():.1f}  (min {eps['return'].min():.1f}, "
        f"max {eps['return'].max():.1f})"
    )
    print(f"laps         {int(eps['lap_finished'].sum())} of {len(eps)} finished")
    gaze = sorted((reader.root / constants.GAZE_DIR).glob("ep_*.parquet"))
    salmaps = sorted(p.name for p in (reader.root / constants.SALMAPS_DIR).glob("*") if p.is_dir())
    print(f"gaze         {len(gaze)} episode streams")
    print(f"salmaps      {', '.join(salmaps) if salmaps else 'none'}")
    return _report(problems, reader.root)


def _report(problems: list[str], root: Path) -> int:
    if not problems:
        return 0
    print(f"damaged      {len(problems)} problem{'s' * (len(problems) != 1)} seen:")
    for problem in problems:
        print(f"  {problem}")
    print(f"run `gazedrive check {root}` to read every file")
    return 1
