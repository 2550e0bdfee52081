"""``gazedrive salmaps``: saliency maps (eq. 1) and central-bias crops from synced gaze."""

from __future__ import annotations

import argparse

from gazedrive.cli.arguments import add_no_progress, check_output_file, verb_parser
from gazedrive.cli.config_options import add_config_options, config_from_args

EPILOG = """\
examples:
  gazedrive salmaps runs/demo                       # reads the newest sync/ folder
  gazedrive salmaps runs/demo --sync 1a2b3c4d5e --figure runs/demo/check.png
  gazedrive salmaps runs/demo --no-debias

Each frame's map is exp(-d^2 / 2 sigma^2) around its synced gaze point, sigma = 20/227 of the
frame width. Frames whose gaze lies in the central 2-sigma square also get four corner crops
(section 2.2), rescaled to full size with the gaze point moved along. Output:
runs/demo/salmaps/<config hash>/ with ep_XXXXXX.npz, config.json and overview.png.
"""


# The flag names this verb has always used, and, until SaliencyConfig's fields carry their
# own help metadata (gaze/saliency.py), the help texts.
FLAGS = {
    "sync_hash": {
        "flag": "--sync",
        "metavar": "HASH",
        "help": "sync/<hash> folder to read (hash or unique prefix)",
        "default_text": "the newest",
    },
    "sigma_frac": {
        "flag": "--sigma",
        "metavar": "FRACTION",
        "help": "sigma as a fraction of the frame width (the paper's 20 px of 227)",
    },
    "debias": {"flag": "--no-debias", "help": "add the central-bias corner crops (section 2.2)"},
}
EXCLUDE = ("central_side_sigmas", "crop_reach_sigmas", "mask_hud_in_crops")


def register(sub: argparse._SubParsersAction) -> None:
    from gazedrive.gaze.maps.saliency import SaliencyConfig

    p = verb_parser(
        sub,
        "salmaps",
        help="turn synced gaze into saliency maps (+ central-bias corner crops)",
        description="Gaussian saliency maps (eq. 1) per frame and the translation heuristic "
        "against central bias (section 2.2).",
        epilog=EPILOG,
    )
    p.add_argument("dataset", help="dataset folder with sync/ output")
    add_config_options(p, SaliencyConfig, exclude=EXCLUDE, options=FLAGS)
    p.add_argument(
        "--figure", metavar="FILE.png", help="also write the overlay figure here (a PNG file)"
    )
    add_no_progress(p)
    p.set_defaults(func=run, writes=lambda args: args.dataset)


def run(args: argparse.Namespace) -> int:
    from gazedrive.data.salmaps import SalmapsReader
    from gazedrive.gaze.maps.saliency import SaliencyConfig, salmaps_dataset

    config = config_from_args(SaliencyConfig, args)
    if args.figure:  # checked before the maps are made, so a bad name costs no work
        check_output_file(args.figure, "--figure", (".png",))
    out = salmaps_dataset(args.dataset, config, figure=args.figure, progress=not args.no_progress)
    maps = SalmapsReader(args.dataset, out.name)
    episodes = maps.episode_indices()
    n_aug = sum(len(maps.load(i).aug_source) for i in episodes)
    print(
        f"{out}: {len(episodes)} episodes, {n_aug} central-bias crops; "
        f"figure {out / 'overview.png'}" + (f" and {args.figure}" if args.figure else "")
    )
    return 0
