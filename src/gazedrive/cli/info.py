"""``gazedrive info``: summarise a dataset folder."""

from __future__ import annotations

import argparse

from gazedrive import constants as K
from gazedrive.cli.common import verb_parser
from gazedrive.data.reader import DatasetReader


def register(sub: argparse._SubParsersAction) -> None:
    p = verb_parser(
        sub,
        "info",
        help="summarise a dataset: episodes, frames, returns, laps, splits",
        description="Summarise a dataset folder from its index (fast: no frame is read; "
        "`gazedrive check` reads every file).",
        epilog="examples:\n  gazedrive info runs/repro/data\n  gazedrive info runs/demo | head -3\n",
    )
    p.add_argument("dataset", help="folder written by `gazedrive collect`")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    reader = DatasetReader(args.dataset)
    eps = reader.episodes
    print(f"dataset      {reader.root}")
    info = reader.dataset_info
    print(
        f"simulator    {info.env_id} @ {info.fps:g} fps, camera {info.camera}, "
        f"frames {list(info.frame_shape)}, HUD rows {info.hud_rows}"
    )
    if not len(eps):
        print("episodes     0")
        return 0
    print(
        f"episodes     {len(eps)}  (train {int((eps['split'] == K.SPLIT_TRAIN).sum())}, "
        f"test {int((eps['split'] == K.SPLIT_TEST).sum())})"
    )
    print(f"frames       {int(eps['length'].sum())}  (mean {eps['length'].mean():.0f} per episode)")
    print(
        f"mean return  {eps['return'].mean():.1f}  (min {eps['return'].min():.1f}, "
        f"max {eps['return'].max():.1f})"
    )
    print(f"laps         {int(eps['lap_finished'].sum())} of {len(eps)} finished")
    gaze = sorted((reader.root / K.GAZE_DIR).glob("ep_*.parquet"))
    salmaps = sorted(p.name for p in (reader.root / K.SALMAPS_DIR).glob("*") if p.is_dir())
    print(f"gaze         {len(gaze)} episode streams")
    print(f"salmaps      {', '.join(salmaps) if salmaps else 'none'}")
    return 0
