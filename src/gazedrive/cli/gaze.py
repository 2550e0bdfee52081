"""``gazedrive gaze``: put a raw gaze stream beside each episode (synthetic, OGAMA, Tobii,
Tobii Pro Lab and EyeLink files)."""

from __future__ import annotations

import argparse
import dataclasses

from gazedrive.cli.arguments import episode_map as parse_map
from gazedrive.cli.arguments import int_list, pair, rect, whole_in
from gazedrive.cli.config_options import add_config_options, config_from_args
from gazedrive.errors import GazedriveError

# SynthGazeConfig's fields that stay at their sourced values (gazedrive.gaze.synth.episodes);
# the command line sets the seed, the sampling rate and the pixels per degree.
SYNTH_SHOWN = ("seed", "rate_hz", "px_per_degree")

EPILOG = """\
examples:
  gazedrive gaze synth runs/demo                      # no eye tracker: model a driver's gaze
  gazedrive gaze import-ogama session.txt --episodes runs/demo --frame-rect 576,156,768,768
  gazedrive gaze import-ogama project.db --episodes runs/demo --frame-rect 576,156,768,768 \\
      --subject P01 --marker-key start=F5 --marker-key end=F6 --map 1=0 --map 2=1
  gazedrive gaze record-tobii runs/demo --episode 3   # watch episode 3 full screen, record gaze
  gazedrive gaze import-prolab export.tsv --episodes runs/demo --participant P01 \\
      --marker start=F5 --marker end=F6 --map "Recording1=0"
  gazedrive gaze import-eyelink drive.asc --episodes runs/demo --marker start=SYNC_START

Every source writes runs/demo/gaze/ep_XXXXXX.parquet: samples on the tracker's own clock plus
the sync markers logged on it. Then run `gazedrive sync runs/demo`.
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "gaze",
        help="write raw gaze streams: synthetic model, OGAMA / Pro Lab / EyeLink import, "
        "Tobii Pro recording",
        description="Put a raw gaze stream (tracker clock, frame pixels, sync markers) beside "
        "each episode of a dataset.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    verbs = p.add_subparsers(dest="gaze_verb", metavar="SOURCE", required=True)
    _add_synth(verbs)
    _add_import_ogama(verbs)
    _add_import_prolab(verbs)
    _add_import_eyelink(verbs)
    _add_record_tobii(verbs)


def _add_synth(verbs: argparse._SubParsersAction) -> None:
    """``gaze synth``: the synthetic driver-gaze model (its options from SynthGazeConfig)."""
    from gazedrive.gaze.synth.episodes import SynthGazeConfig

    s = verbs.add_parser(
        "synth",
        epilog="examples:\n  gazedrive gaze synth runs/demo                 # every episode, seed 0\n  gazedrive gaze synth runs/demo --seed 3 --episodes 0,1 --overwrite\nThen: gazedrive sync DATASET\n",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        help="model the gaze of a person watching each recorded drive",
        description="Synthetic driver gaze from the recorded pose and track: guiding fixations "
        "1-2 s ahead on the path (tangent point on bends), near-road glances, look-aheads, "
        "saccades, blinks, 0.4 deg tracker error, 60 Hz on its own clock. Parameters and their "
        "sources: gazedrive.gaze.synth.episodes.",
    )
    s.add_argument("dataset", help="dataset folder written by `gazedrive collect`")
    hidden = [f.name for f in dataclasses.fields(SynthGazeConfig) if f.name not in SYNTH_SHOWN]
    add_config_options(s, SynthGazeConfig, exclude=hidden)
    s.add_argument("--episodes", type=int_list, help="only these episodes, e.g. 0,1,4")
    s.add_argument("--overwrite", action="store_true", help="replace existing gaze streams")
    s.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    s.set_defaults(func=run_synth, writes=lambda args: args.dataset)


def _add_import_ogama(verbs: argparse._SubParsersAction) -> None:
    """``gaze import-ogama``: an OGAMA text export or project database."""
    o = verbs.add_parser(
        "import-ogama",
        epilog="examples:\n  gazedrive gaze import-ogama session.txt --episodes runs/demo --frame-rect 576,156,768,768\n  gazedrive gaze import-ogama project.db --episodes runs/demo --frame-rect 576,156,768,768 \\\n      --subject P01 --marker-key start=F5 --marker-key end=F6 --map 1=0 --map 2=1\nThen: gazedrive sync DATASET\n",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        help="import an OGAMA text export or project database",
        description="Import raw gaze recorded with OGAMA. One trial (subject + TrialSequence) "
        "becomes one episode's stream; its key presses are the sync markers.",
    )
    o.add_argument(
        "source", metavar="FILE_OR_DB", help="OGAMA text export (.txt) or project database (.db)"
    )
    o.add_argument(
        "--episodes", required=True, metavar="DIR", help="dataset folder to attach the gaze to"
    )
    o.add_argument(
        "--frame-rect",
        required=True,
        type=rect,
        metavar="LEFT,TOP,WIDTH,HEIGHT",
        help="where the frame was on the screen, in screen pixels",
    )
    o.add_argument("--subject", default="", help="subject to import (needed if there are several)")
    o.add_argument(
        "--marker-key",
        action="append",
        type=pair,
        metavar="NAME=KEY",
        default=None,
        help="key whose press is sync marker NAME (default start=F5 and end=F6)",
    )
    o.add_argument(
        "--map",
        action="append",
        type=pair,
        metavar="TRIAL=EPISODE",
        default=None,
        help="TrialSequence TRIAL is episode EPISODE (default: trials in order onto "
        "the dataset's episodes in order)",
    )
    o.add_argument(
        "--event-time",
        choices=("trial", "absolute"),
        default="trial",
        help="EventTime is relative to the trial start (OGAMA's convention, default) or absolute",
    )
    o.add_argument("--overwrite", action="store_true", help="replace existing gaze streams")
    o.set_defaults(func=run_import_ogama, writes=lambda args: args.episodes)


# The screen-pixel file imports (Tobii Pro Lab, EyeLink): parsers and runs.


def _add_import_prolab(verbs: argparse._SubParsersAction) -> None:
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


def _add_import_eyelink(verbs: argparse._SubParsersAction) -> None:
    """``gaze import-eyelink``: an EyeLink EDF or ASC file."""
    el = verbs.add_parser(
        "import-eyelink",
        epilog="examples:\n  gazedrive gaze import-eyelink drive.edf --episodes runs/demo --marker start=SYNC_START\n  gazedrive gaze import-eyelink drive.asc --episodes runs/demo --marker start=SYNC_START\nThen: gazedrive sync DATASET\n",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        help="import an SR Research EyeLink EDF file, or its ASC text form (edf2asc output)",
        description="Import gaze recorded with an EyeLink tracker: the EDF file itself "
        "(needs pip install 'gazedrive[eyelink]') or its text form from edf2asc or EDF "
        "Converter (GAZE samples, the default). Each recording (an ASC file's START ... END "
        "block) becomes one episode's stream; messages (MSG) whose text is a marker's text are its sync "
        "markers (an integer offset after the time is applied as Data Viewer does); "
        "GAZE_COORDS or DISPLAY_COORDS give the screen size; samples inside a blink "
        "(SBLINK ... EBLINK) are invalid.",
    )
    _screen_options(
        el,
        "BLOCK",
        "BLOCK counts the recordings (START ... END blocks) from 1",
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


def _add_record_tobii(verbs: argparse._SubParsersAction) -> None:
    """``gaze record-tobii``: record a Tobii Pro tracker live."""
    t = verbs.add_parser(
        "record-tobii",
        epilog="examples:\n  gazedrive gaze record-tobii runs/demo --episode 3   # watch episode 3 full screen\nThen: gazedrive sync DATASET\n",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        help="record a Tobii Pro tracker while a recorded episode plays full screen",
        description="Play EPISODE full screen at the simulator's frame rate while recording gaze "
        "with the Tobii Pro SDK (pip install 'gazedrive[tobii]'; Python 3.10). Markers 'start' "
        "and 'end' are logged when the first and last frames appear. Esc stops early (then only "
        "'start' is logged). Not yet run with a physical tracker.",
    )
    t.add_argument("dataset", help="dataset folder")
    t.add_argument("--episode", required=True, type=whole_in(0), help="episode to show")
    t.add_argument(
        "--serial", default="", help="serial number of the tracker (default: the first found)"
    )
    t.add_argument("--overwrite", action="store_true", help="replace an existing gaze stream")
    t.set_defaults(func=run_tobii, writes=lambda args: args.dataset)


def run_synth(args: argparse.Namespace) -> int:
    from gazedrive.gaze.synth.episodes import SynthGazeConfig, synth_dataset

    config = config_from_args(SynthGazeConfig, args)
    written = synth_dataset(
        args.dataset, config, args.episodes, overwrite=args.overwrite, progress=not args.no_progress
    )
    print(
        f"{args.dataset}: wrote {len(written)} synthetic gaze stream{'s' * (len(written) != 1)} "
        f"(config {config.config_hash()})"
    )
    return 0


def run_import_ogama(args: argparse.Namespace) -> int:
    from gazedrive.gaze.formats.ogama import OgamaImportConfig, import_ogama

    episode_map = parse_map(args.map, "trial", int)
    try:
        config = OgamaImportConfig(
            frame_rect=args.frame_rect,
            subject=args.subject,
            episode_map=episode_map,
            event_time=args.event_time,
            **({"markers": dict(args.marker_key)} if args.marker_key else {}),
        )
    except ValueError as exc:
        raise GazedriveError(str(exc)) from exc
    return _print_written(
        import_ogama(args.source, args.episodes, config, overwrite=args.overwrite)
    )


def run_tobii(args: argparse.Namespace) -> int:
    from gazedrive.gaze.live.mouse import open_window
    from gazedrive.gaze.live.tobii import find_tracker, load_sdk, record_tobii

    sdk = load_sdk()
    tracker = find_tracker(sdk, args.serial)
    screen = open_window((0, 0), fullscreen=True)
    try:
        path = record_tobii(args.dataset, args.episode, tracker, screen, overwrite=args.overwrite)
    finally:
        import pygame

        pygame.display.quit()
    print(f"episode {args.episode}: {path}")
    return 0
