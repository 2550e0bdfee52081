"""``gazedrive export-lerobot DS OUT``: a dataset, with its synced gaze, in LeRobot's layout v3.0."""

from __future__ import annotations

import argparse
from pathlib import Path

from gazedrive.cli.arguments import add_no_progress, int_list, positive_int, verb_parser

EPILOG = """\
examples:
  gazedrive export-lerobot runs/demo runs/demo-lerobot            # AV1 MP4, gaze of the newest sync/
  gazedrive export-lerobot runs/demo runs/demo-png --images       # lossless PNG frames instead
  gazedrive export-lerobot runs/demo runs/demo-10fps --fps 10 --episodes 0,1,4
  gazedrive export-lerobot runs/demo runs/demo-nogaze --no-gaze --task "drive a lap fast"

  python -c "from lerobot.datasets.lerobot_dataset import LeRobotDataset as D; \\
             d = D('gazedrive/demo', root='runs/demo-lerobot'); print(d[0].keys())"

OUT follows LeRobot's dataset layout v3.0 (lerobot 0.6.2, commit 7427f31; 0.4.4 writes the
same): meta/info.json, meta/stats.json, meta/tasks.parquet, meta/episodes/chunk-000/file-000.parquet,
data/chunk-000/file-000.parquet and videos/observation.images.<camera>/chunk-000/file-000.mp4
(SVT-AV1, yuv420p, GOP 2, CRF 30: LeRobot's own settings). Per frame:
  observation.images.<camera>  the frame as rendered, HUD included (meta/gazedrive.json
                               hud_rows says how many bottom rows show the action: mask them)
  action                       steer, gas, brake (the labels)
  observation.state            speed (world units/s)
  gaze.point, gaze.valid       the synced gaze point, x / width and y / height (NaN where not
                               valid); only when DS has sync/ output (`gazedrive sync`)
  timestamp, frame_index, episode_index, index, task_index
Train episodes come first, then test ones: info.json's splits are two ranges, and the
episodes' gazedrive/episode_index keeps their numbers here. OUT is built beside itself and
renamed into place when complete; an OUT that exists and is not empty is refused.
"""


def register(sub: argparse._SubParsersAction) -> None:
    from gazedrive.data.lerobot_export import DEFAULT_TASK
    from gazedrive.data.lerobot_video import CODECS

    p = verb_parser(
        sub,
        "export-lerobot",
        help="export a dataset (frames, actions, speed, synced gaze) in LeRobot's layout",
        description="Write a dataset in LeRobot's dataset layout v3.0 (parquet + MP4 + meta/) "
        "for LeRobotDataset and the Hugging Face Hub: frames as video or PNG images, "
        "actions, speed, and the synced gaze point per frame.",
        epilog=EPILOG,
    )
    p.add_argument("dataset", help="dataset folder (`gazedrive collect` or `drive --human`)")
    p.add_argument("out", help="new folder to write (must not exist, or be empty)")
    p.add_argument(
        "--images",
        action="store_true",
        help="store frames as lossless PNG in the parquet rows (LeRobot's 'image' dtype) "
        "instead of MP4 video",
    )
    p.add_argument(
        "--fps",
        type=positive_int,
        help="frames per second to keep: a divisor of the dataset's (50: 25, 10, 5, ...); "
        "default: all frames",
    )
    p.add_argument(
        "--vcodec",
        choices=sorted(CODECS),
        default="libsvtav1",
        help="video codec (LeRobot's names): libsvtav1 = AV1, LeRobot's default; h264 for "
        "decoders without AV1 (default libsvtav1)",
    )
    p.add_argument(
        "--task", default=DEFAULT_TASK, help=f"the task text of every episode ({DEFAULT_TASK!r})"
    )
    p.add_argument("--episodes", type=int_list, metavar="0,1,4", help="export only these episodes")
    gaze = p.add_mutually_exclusive_group()
    gaze.add_argument(
        "--sync",
        metavar="HASH",
        help="sync/<hash> folder whose gaze to export (hash or unique prefix; default: the "
        "newest, none if DS has no sync/ output)",
    )
    gaze.add_argument("--no-gaze", action="store_true", help="leave the gaze.* features out")
    add_no_progress(p)
    p.set_defaults(func=run, writes=lambda args: args.out)


def synced_gaze(dataset: str | Path, sync_hash: str | None):
    """(gaze source, its folder name) of the dataset's sync/ output, or (None, None) when
    there is none and no hash was asked for."""
    from gazedrive import constants
    from gazedrive.data.lerobot_export import EpisodeGaze
    from gazedrive.data.reader import DatasetReader
    from gazedrive.gaze.sync.dataset import load_sync, sync_folder

    root = DatasetReader(dataset).root  # a folder that is no dataset is refused first
    base = root / constants.SYNC_DIR
    if sync_hash is None and not any(p.is_dir() for p in base.glob("*")):
        return None, None
    folder = sync_folder(root, sync_hash)

    def gaze(episode: int) -> EpisodeGaze | None:
        from gazedrive.data.folders import episode_name

        if not (folder / f"{episode_name(episode)}.parquet").is_file():
            return None  # an episode without a gaze stream was not synced
        table = load_sync(root, folder.name, episode)
        return EpisodeGaze(
            x=table["x"].to_numpy(), y=table["y"].to_numpy(), valid=table["valid"].to_numpy()
        )

    return gaze, f"{constants.SYNC_DIR}/{folder.name}"


def run(args: argparse.Namespace) -> int:
    from gazedrive.data.lerobot_export import LeRobotExportConfig, check_out, export_lerobot

    check_out(args.out)  # before any reading: a wrong OUT costs no work
    gaze, gaze_from = (None, None) if args.no_gaze else synced_gaze(args.dataset, args.sync)
    config = LeRobotExportConfig(
        images=args.images,
        fps=args.fps,
        task=args.task,
        vcodec=args.vcodec,
        episodes=tuple(args.episodes) if args.episodes else None,
    )
    done = export_lerobot(
        args.dataset, args.out, config, gaze, gaze_from, progress=not args.no_progress
    )
    storage = f"MP4 ({done.vcodec})" if done.storage == "video" else "PNG images"
    if done.gaze:
        gaze_text = f"gaze from {gaze_from}"
    elif args.no_gaze:
        gaze_text = "no gaze (--no-gaze)"
    else:
        gaze_text = "no gaze (the dataset has no sync/ output: run `gazedrive sync` first)"
    splits = ", ".join(f"{name} {span}" for name, span in done.splits.items())
    print(
        f"{done.out}: LeRobot dataset v3.0, {done.episodes} episodes ({splits}), {done.frames} "
        f"frames at {done.fps} fps, {done.image_key} as {storage}, {gaze_text}"
    )
    return 0
