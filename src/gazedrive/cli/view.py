"""``gazedrive view DATASET``: one episode as a self-contained HTML page, or as a video."""

from __future__ import annotations

import argparse

from gazedrive.cli.arguments import positive_int, verb_parser, whole_in


def register(sub: argparse._SubParsersAction) -> None:
    p = verb_parser(
        sub,
        "view",
        help="write an HTML page that plays one episode with its gaze, saliency and actions",
        description="Write one self-contained HTML page (no network needed) for an episode: "
        "a frame scrubber and play button, the synced gaze point and the saliency map over "
        "the frames (each with a toggle), steering/throttle/brake and speed traces with a "
        "cursor, and the episode's metadata.",
        epilog="""examples:
  gazedrive view runs/repro/data --episode 4                # -> runs/repro/data/view/ep_000004.html
  gazedrive view runs/repro/data --episode 4 --out ep4.html
  gazedrive view runs/repro/data --episode 4 --video ep4.mp4   # the same as a video
  gazedrive view runs/repro/data --episode 4 --shift fake-lane colors   # re-rendered, shifted
""",
    )
    p.add_argument("dataset", help="folder written by `gazedrive collect`")
    p.add_argument("--episode", type=whole_in(0), help="episode index (default: the first)")
    p.add_argument("--out", help="page to write (default: DATASET/view/ep_NNNNNN.html)")
    p.add_argument(
        "--video",
        metavar="FILE",
        help="write the episode as a video instead, FILE.mp4 (H.264) or FILE.gif: the frame "
        "beside it under its saliency map and synced gaze point, actions and speed below, in "
        "real time (the page too only if --out is given)",
    )
    p.add_argument(
        "--max-frames",
        type=positive_int,
        default=1000,
        help="show at most this many frames, every k-th of a longer episode (default 1000; "
        "a video plays them at fps / k, in real time)",
    )
    p.add_argument(
        "--shift",
        nargs="+",
        metavar="NAME",
        help="re-render the episode's frames under these visual shifts, composed (colors, "
        "fake-lane, patches, moving-patches, blur, noise; all: every one): the simulator "
        "replays the recorded actions on the episode's track and draws each state under the "
        "shift, checked against the recorded pose (an episode that does not replay is "
        "refused); gaze, maps and actions are the recorded ones",
    )
    p.add_argument("--sync", metavar="HASH", help="sync folder for the gaze (default: automatic)")
    p.add_argument("--salmaps", metavar="HASH", help="salmaps folder (default: the newest)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from gazedrive.errors import GazedriveError
    from gazedrive.report.viewer import build_viewer, episode_video

    for flag, given in (("--out", args.out), ("--video", args.video)):
        if given and Path(given).is_dir():  # os.replace onto a folder fails after the work
            raise GazedriveError(f"{given}: is a folder; {flag} names the file to write")
    if args.video:
        video = episode_video(
            args.dataset,
            args.video,
            episode=args.episode,
            max_frames=args.max_frames,
            sync_hash=args.sync,
            salmaps_hash=args.salmaps,
            shift=tuple(args.shift or ()),
        )
        size = video.path.stat().st_size / 1e6
        print(
            f"wrote {video.path} ({video.format}, {video.frames} frames, "
            f"{video.width}×{video.height} at {video.fps:g} fps, {size:.1f} MB)"
        )
        if not args.out:
            return 0
    path = build_viewer(
        args.dataset,
        episode=args.episode,
        out=args.out,
        max_frames=args.max_frames,
        sync_hash=args.sync,
        salmaps_hash=args.salmaps,
        shift=tuple(args.shift or ()),
    )
    size = path.stat().st_size / 1e6
    print(f"wrote {path} ({size:.1f} MB); open it in a browser")
    return 0
