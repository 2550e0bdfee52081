"""``gazedrive salmaps``: saliency maps (eq. 1) and central-bias crops from synced gaze."""

from __future__ import annotations

import argparse

from gazedrive.errors import GazedriveError

EPILOG = """\
examples:
  gazedrive salmaps runs/demo                       # reads the latest sync/ folder
  gazedrive salmaps runs/demo --sync 1a2b3c4d5e --figure runs/demo/check.png
  gazedrive salmaps runs/demo --no-debias

Each frame's map is exp(-d^2 / 2 sigma^2) around its synced gaze point, sigma = 20/227 of the
frame width. Frames whose gaze lies in the central 2-sigma square also get four corner crops
(section 2.2), rescaled to full size with the gaze point moved along. Output:
runs/demo/salmaps/<config hash>/ with ep_XXXXXX.npz, config.json and overview.png.
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "salmaps",
        help="turn synced gaze into saliency maps (+ central-bias corner crops)",
        description="Gaussian saliency maps (eq. 1) per frame and the translation heuristic "
        "against central bias (section 2.2).",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("dataset", help="dataset folder with sync/ output")
    p.add_argument(
        "--sync", default="", metavar="HASH", help="sync folder to read (default: latest)"
    )
    p.add_argument(
        "--sigma",
        type=float,
        default=20 / 227,
        metavar="FRACTION",
        help="sigma as a fraction of the frame width (default 20/227)",
    )
    p.add_argument("--no-debias", action="store_true", help="skip the central-bias crops")
    p.add_argument("--figure", help="also write the overlay figure (PNG) here")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gazedrive.gaze.saliency import SaliencyConfig, load_salmaps, salmaps_dataset

    try:
        config = SaliencyConfig(
            sync_hash=args.sync, sigma_frac=args.sigma, debias=not args.no_debias
        )
    except ValueError as exc:
        raise GazedriveError(str(exc)) from exc
    out = salmaps_dataset(args.dataset, config, figure=args.figure, progress=not args.no_progress)
    maps = load_salmaps(args.dataset, out.name)
    n_aug = sum(len(maps.load(i)["aug_source"]) for i in maps.episodes)
    print(
        f"{out}: {len(maps.episodes)} episodes, {n_aug} central-bias crops; "
        f"figure {out / 'overview.png'}" + (f" and {args.figure}" if args.figure else "")
    )
    return 0
