"""`gazedrive gaze import-prolab` and `import-eyelink`: the screen-pixel file imports."""

from __future__ import annotations

import argparse

from gazedrive.cli.arguments import episode_map as parse_map
from gazedrive.cli.arguments import pair, rect
from gazedrive.errors import GazedriveError


def add_import_prolab(verbs: argparse._SubParsersAction) -> None:
    """``gaze import-prolab``: a Tobii Pro Lab TSV export."""
    pl = verbs.add_parser(
        "import-prolab",
        epilog="examples:\n  gazedrive gaze import-prolab export.tsv --episodes runs/demo --participant P01 \\\n      --marker start=F5 --marker end=F6 --map Recording1=0\nThen: gazedrive sync DATASET\n",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        help="import a Tobii Pro Lab data export (.tsv)",
        description="Import gaze exported by Tobii Pro Lab (Analyze > Data export, one .tsv). "
        "Needed columns: Recording timestamp, Gaze point X and Y [DACS px]; used when exported: "
        "Sensor, Validity left/right, Eye movement type, Event, Event value, Participant name, "
        "Recording name, Recording resolution width/height. One recording (Recording name) "
        "becomes one episode's stream; events whose Event value (or Event, or Event:value) is "
        "a marker's text are its sync markers. Decimal points or commas are both read; a file "
        "with both is refused.",
    )
    _screen_options(
        pl,
        "RECORDING",
        "RECORDING is a Recording name",
        "start=F5 and end=F6: Pro Lab's "
        "KeyboardEvent values for the keys pressed as the drive starts and ends",
    )
    pl.add_argument(
        "--participant",
        "--subject",
        default="",
        help="participant to import (needed if the export holds several)",
    )
    pl.add_argument(
        "--time-unit",
        choices=("ms", "us"),
        default="",
        help="unit of Recording timestamp when its header gives none (current Pro Lab "
        "versions write [ms] or [μs] in the header)",
    )
    pl.set_defaults(func=run_import_prolab, writes=lambda args: args.episodes)


def add_import_eyelink(verbs: argparse._SubParsersAction) -> None:
    """``gaze import-eyelink``: an EyeLink ASC file."""
    el = verbs.add_parser(
        "import-eyelink",
        epilog="examples:\n  gazedrive gaze import-eyelink drive.asc --episodes runs/demo --marker start=SYNC_START\nThen: gazedrive sync DATASET\n",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        help="import an SR Research EyeLink ASC file (edf2asc output)",
        description="Import gaze recorded with an EyeLink tracker, converted to text with "
        "edf2asc or EDF Converter (GAZE samples, the default). Each START ... END block "
        "becomes one episode's stream; MSG lines whose text is a marker's text are its sync "
        "markers (an integer offset after the time is applied as Data Viewer does); "
        "GAZE_COORDS or DISPLAY_COORDS give the screen size; samples inside a blink "
        "(SBLINK ... EBLINK) are invalid.",
    )
    _screen_options(
        el,
        "BLOCK",
        "BLOCK counts the START ... END blocks from 1",
        "start=start and end=end: the messages `start` and `end` sent as the drive starts and ends",
    )
    el.add_argument(
        "--eye",
        choices=("mean", "left", "right"),
        default="mean",
        help="for binocular samples: the mean of the valid eyes (default) or one eye",
    )
    el.set_defaults(func=run_import_eyelink, writes=lambda args: args.episodes)


def _screen_options(p: argparse.ArgumentParser, key: str, key_help: str, markers: str) -> None:
    """The options every screen-pixel file import shares (gazedrive.gaze.formats.screen)."""
    p.add_argument("source", metavar="FILE", help="the exported file")
    p.add_argument(
        "--episodes", required=True, metavar="DIR", help="dataset folder to attach the gaze to"
    )
    p.add_argument(
        "--frame-rect",
        type=rect,
        metavar="LEFT,TOP,WIDTH,HEIGHT",
        help="where the frame was on the screen, in screen pixels (default: where gazedrive's "
        "full-screen player puts it, the largest whole-number scale centred, on the screen "
        "size the file records)",
    )
    p.add_argument(
        "--marker",
        action="append",
        type=pair,
        metavar="NAME=TEXT",
        default=None,
        help=f"the event whose text is TEXT is sync marker NAME (default {markers}); "
        "the first such event of a recording counts, case ignored",
    )
    p.add_argument(
        "--map",
        action="append",
        type=pair,
        metavar=f"{key}=EPISODE",
        default=None,
        help=f"{key} is episode EPISODE ({key_help}; default: in file order onto the "
        "dataset's episodes in order)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace existing gaze streams")
    p.set_defaults(map_key=key.lower())  # what --map's errors call a key: recording, block


def _screen_config(cls: type, args: argparse.Namespace, **kw: object) -> object:
    episode_map = parse_map(args.map, args.map_key)
    try:
        return cls(
            frame_rect=args.frame_rect,
            episode_map=episode_map,
            **({"markers": dict(args.marker)} if args.marker else {}),
            **kw,
        )
    except ValueError as exc:
        raise GazedriveError(str(exc)) from exc


def _print_written(written: dict) -> int:
    for episode, path in sorted(written.items()):
        print(f"episode {episode}: {path}")
    return 0


def run_import_prolab(args: argparse.Namespace) -> int:
    from gazedrive.gaze.formats.prolab import ProLabImportConfig, import_prolab

    config = _screen_config(
        ProLabImportConfig, args, participant=args.participant, time_unit=args.time_unit
    )
    return _print_written(import_prolab(args.source, args.episodes, config, args.overwrite))


def run_import_eyelink(args: argparse.Namespace) -> int:
    from gazedrive.gaze.formats.eyelink import EyeLinkImportConfig, import_eyelink

    config = _screen_config(EyeLinkImportConfig, args, eye=args.eye)
    return _print_written(import_eyelink(args.source, args.episodes, config, args.overwrite))
