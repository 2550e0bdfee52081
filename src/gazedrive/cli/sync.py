"""``gazedrive sync``: one gaze point per frame from the raw streams."""

from __future__ import annotations

import argparse

from gazedrive.errors import GazedriveError

EPILOG = """\
examples:
  gazedrive sync runs/demo
  gazedrive sync runs/demo --window 5 --weight-decay 0.8 --max-age-ms 100

For each frame: the latest valid sample at or before the frame's time (no older than
--max-age-ms) is the reference; it and the samples just before it (--window in all) are
averaged with weights decay**k, dropping invalid samples and those farther than the outlier
radius (10/227 of the frame width) from the reference. The tracker clock is aligned with the
markers both sides logged (two markers: offset and drift; one: offset). Frames without a
reference are flagged, not filled. Output: runs/demo/sync/<config hash>/.
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sync",
        help="align gaze to the frames: one weighted gaze point per frame",
        description="Synchronise raw gaze streams (tracker clock) to the frames (simulator "
        "clock) and reduce them to one point per frame, as in section 2.1 of the paper.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("dataset", help="dataset folder with gaze/ streams")
    p.add_argument("--window", type=int, default=5, help="reference + previous samples (default 5)")
    p.add_argument(
        "--weight-decay",
        type=float,
        default=0.8,
        help="weight of the k-th sample back is decay**k (default 0.8: 1, .8, .64, ...)",
    )
    p.add_argument(
        "--outlier-radius",
        type=float,
        default=10 / 227,
        metavar="FRACTION",
        help="drop samples farther than this fraction of the frame width from the "
        "reference (default 10/227 = 0.044, the paper's 10 px of 227)",
    )
    p.add_argument(
        "--max-age-ms",
        type=float,
        default=100.0,
        help="oldest reference sample a frame accepts, in ms (default 100)",
    )
    p.add_argument(
        "--keep-off-frame", action="store_true", help="also use samples that fall outside the frame"
    )
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gazedrive.gaze.sync import SyncConfig, sync_dataset, sync_dir, weights_description

    try:
        config = SyncConfig(
            window=args.window,
            weight_decay=args.weight_decay,
            outlier_radius_frac=args.outlier_radius,
            max_age_s=args.max_age_ms / 1e3,
            drop_off_frame=not args.keep_off_frame,
        )
    except ValueError as exc:
        raise GazedriveError(str(exc)) from exc
    summary = sync_dataset(args.dataset, config, progress=not args.no_progress)
    print(
        f"{sync_dir(args.dataset, config)}: {len(summary)} episodes, weights "
        f"{weights_description(config)}"
    )
    for row in summary.itertuples():
        print(
            f"  episode {row.episode_index} ({row.source}): {row.valid_frames}/{row.frames} "
            f"frames with gaze, clock drift {row.drift_ppm:+.0f} ppm"
        )
    return 0
