"""``gazedrive sync``: one gaze point per frame from the raw streams."""

from __future__ import annotations

import argparse

from gazedrive.cli.arguments import add_no_progress, verb_parser
from gazedrive.cli.config_options import add_config_options, config_from_args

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


# The flag names this verb has always used, where they are not the field's own.
FLAGS = {
    "outlier_radius_frac": {"flag": "--outlier-radius"},
    "max_age_s": {"flag": "--max-age-ms", "scale": 1e3, "metavar": "MS"},
    "drop_off_frame": {"flag": "--keep-off-frame"},
}


def register(sub: argparse._SubParsersAction) -> None:
    from gazedrive.gaze.sync.dataset import SyncConfig

    p = verb_parser(
        sub,
        "sync",
        help="align gaze to the frames: one weighted gaze point per frame",
        description="Synchronise raw gaze streams (tracker clock) to the frames (simulator "
        "clock) and reduce them to one point per frame, as in section 2.1 of the paper.",
        epilog=EPILOG,
    )
    p.add_argument("dataset", help="dataset folder with gaze/ streams")
    add_config_options(p, SyncConfig, options=FLAGS)
    add_no_progress(p)
    p.set_defaults(func=run, writes=lambda args: args.dataset)


def run(args: argparse.Namespace) -> int:
    from gazedrive.gaze.sync.config import weights_description
    from gazedrive.gaze.sync.dataset import SyncConfig, sync_dataset, sync_dir

    config = config_from_args(SyncConfig, args)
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
