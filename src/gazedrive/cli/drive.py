"""``gazedrive drive``: drive CarRacing yourself (--human, the mouse recorded as gaze), or
watch a trained driver drive (--model)."""

from __future__ import annotations

import argparse
from pathlib import Path

from gazedrive import constants
from gazedrive.cli.arguments import positive_int, whole_in

EPILOG = """\
examples:
  gazedrive drive --human --out runs/me              # track seed 0, new dataset or next episode
  gazedrive drive --human --out runs/me --seed 7 --scale 8
  gazedrive drive --human --out runs/me227 --frame-size 227   # Deepdrive-sized hood frames
  gazedrive drive --human --out runs/metop --camera top       # CarRacing's top-down view

Arrow keys drive (left/right steer, up gas, down brake), Esc ends the drive. The window
shows the camera at display resolution (hood: the same camera drawn at the window's size;
top: the 96-px frame scaled smoothly) with your speed in a strip below it; the dataset
records frames of --frame-size, exactly as collect does. Keep the mouse pointer where you
look: it is recorded as the gaze stream (source "mouse", in frame pixels; over the strip it
counts as not looking), as SALICON used mouse tracking in place of an eye tracker. The
episode's label columns steer/gas/brake are YOUR action; the oracle's action for the same
state is stored as oracle_steer/gas/brake. More drives into the same --out add episodes
(same camera and frame size).
--tobii records a Tobii Pro eye tracker as the gaze instead (the window opens full screen,
the view at its top-left corner, so the tracker's display coordinates map to frame pixels;
markers start/end on the tracker's clock when the first and last frames appear; Tobii Pro
SDK: pip install 'gazedrive[tobii]'). A dataset keeps one gaze source: mouse or tobii.
Then: gazedrive sync runs/me && gazedrive salmaps runs/me
  or: gazedrive reproduce --data runs/me --out runs/me_repro   (README: "Your own recordings")

  gazedrive drive --model runs/repro/runs/seed_0/model2 --video model2.mp4
watches a trained driver (Model1/2/3 run folder) drive a held-out track (default seed
900000) in closed loop and writes a video: the frame beside its attention map overlay (and
the speed it is given, for a driver given the speed), every second step at 25 fps: real
time (--video-every N: every N-th step at 50/N fps). The suffix picks the format: .mp4 is H.264 (imageio-ffmpeg's bundled ffmpeg), .gif an
animated GIF (also written, beside the asked-for name, when no ffmpeg is found).
--shift NAME ... drives it under visual shifts (colors, fake-lane, patches, moving-patches,
blur, noise; README "Evaluation"), which the video shows.
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "drive",
        help="drive CarRacing yourself (the mouse pointer recorded as gaze), or watch a "
        "trained driver drive (--model)",
        description="--human: drive in a window and record a normal episode plus a gaze "
        "stream. --model RUN: watch a trained driver drive a held-out track, as a video.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument(
        "--human",
        action="store_true",
        help="you drive with the keyboard; the mouse is the gaze proxy",
    )
    mode.add_argument("--model", metavar="RUN", help="a trained driver's run folder to watch")
    p.add_argument("--out", help="--human: dataset folder (created if missing)")
    p.add_argument(
        "--video",
        metavar="FILE",
        help="--model: write the drive with its attention overlay, as MP4 (H.264) if FILE "
        "ends in .mp4, as GIF if in .gif",
    )
    p.add_argument(
        "--video-every",
        type=positive_int,
        metavar="N",
        help="--model: every N-th step in the video, played at 50/N fps: real time "
        "(default 2; 8 keeps a whole lap's GIF small)",
    )
    p.add_argument("--seed", type=int, help="track seed (default 0; --model: 900000, held out)")
    p.add_argument("--episode", type=whole_in(0), help="episode index (default: the next free one)")
    p.add_argument("--max-steps", type=positive_int, default=1000, help="step limit (default 1000)")
    p.add_argument(
        "--camera",
        choices=("top", "hood"),
        help="--human: the camera you drive through and record (default hood, the "
        "first-person view); --model: the camera the driver sees (default: the one it was "
        "trained on)",
    )
    p.add_argument(
        "--frame-size",
        type=positive_int,
        metavar="PX",
        help="--human: recorded frame width = height (default 96; hood camera only, 16..1024)",
    )
    p.add_argument(
        "--shift",
        nargs="+",
        metavar="NAME",
        help="--model: the driver sees its frames under these visual shifts, composed: "
        "colors, fake-lane, patches, moving-patches, blur, noise (all: every one); the "
        "physics is untouched, the video shows what the driver saw",
    )
    p.add_argument(
        "--backend",
        choices=("auto", "torch", "onnx", "int8", "onnx_int8"),
        help="--model: inference backend (default auto: the fastest on this CPU within "
        "0.05 of torch fp32's actions, timed once and cached in RUN/backend.json)",
    )
    p.add_argument(
        "--scale",
        type=positive_int,
        help="--human: window pixels per frame pixel (default: a view of about 576 px, 6 at 96 px)",
    )
    p.add_argument(
        "--tobii",
        action="store_true",
        help="--human: record a Tobii Pro eye tracker as the gaze, not the mouse (full screen)",
    )
    p.add_argument(
        "--tobii-serial",
        default="",
        metavar="SERIAL",
        help="--tobii: the tracker's serial number (default: the first found)",
    )
    p.set_defaults(func=run, writes=lambda args: args.out if args.human else None)


def run(args: argparse.Namespace) -> int:
    from gazedrive.errors import GazedriveError

    if args.seed is not None and not 0 <= args.seed < 2**31:
        raise GazedriveError(f"--seed must be a track seed in [0, 2**31), got {args.seed}")
    if args.human:
        return run_human(args)
    if args.video_every is not None and not args.video:
        raise GazedriveError("--video-every needs --video FILE")
    if args.out:
        raise GazedriveError("--out is for --human (a dataset); --model writes only --video FILE")
    if args.tobii or args.tobii_serial:
        raise GazedriveError("--tobii is for --human (a person's gaze while driving)")
    if args.shift:
        from gazedrive.sim.shifts import shift_names

        args.shift = shift_names(args.shift)  # an unknown name fails before the drive
    if args.video:
        from gazedrive.data.video import video_format

        video_format(args.video)  # a bad name fails now, not after timing the backends
    for name in ("frame_size", "scale"):
        if getattr(args, name) is not None:
            flag = "--" + name.replace("_", "-")
            raise GazedriveError(f"{flag} is for --human; --model drives at the run's frame size")
    if args.episode is not None:
        raise GazedriveError(
            "--episode is for --human (the dataset episode written); --model "
            "drives one track, chosen with --seed"
        )
    return run_model(args)


def run_model(args: argparse.Namespace) -> int:
    from gazedrive.eval.closed_loop import held_out_seeds
    from gazedrive.eval.watch import watch, watch_policy

    seed = held_out_seeds(1)[0] if args.seed is None else args.seed
    policy = watch_policy(args.model, args.backend or "auto")
    backend, choice = policy.backend, policy.choice
    if choice is not None:
        print(f"backend: {choice.summary()}{'; cached' if choice.cached else ''}")
    else:
        print(f"backend: {backend} (asked for)")
    r, speed = watch(
        args.model,
        seed,
        args.max_steps,
        args.video,
        every=args.video_every or 2,
        camera=args.camera,
        policy=policy,
        shift=tuple(args.shift or ()),
    )
    print(
        f"track {seed}: reward {r.reward:.1f}, lap {r.lap_fraction:.0%} "
        f"({'finished' if r.lap_finished else 'not finished'}), off road {r.off_road_fraction:.0%}, "
        f"{r.steps} steps, backend {backend}"
        + (f"; shift {'+'.join(args.shift)}" if args.shift else "")
        + (f"; video {args.video}" if args.video else "")
        + (f"; speed given to the driver: mean {speed:.1f} units/s" if speed else "")
    )
    return 0


def run_human(args: argparse.Namespace) -> int:
    from gazedrive.errors import GazedriveError
    from gazedrive.gaze.live.mouse import open_window, record_human_episode
    from gazedrive.gaze.live.window import HumanView, default_scale

    if not args.out:
        raise GazedriveError("--human needs --out DIR, the dataset to write the drive into")
    for flag, given in (
        ("--video", args.video),
        ("--video-every", args.video_every),
        ("--backend", args.backend),
        ("--shift", args.shift),
    ):
        if given is not None:
            raise GazedriveError(f"{flag} is for --model; --human records a dataset into --out")
    args.seed = 0 if args.seed is None else args.seed
    camera = args.camera or "hood"
    size = 96 if args.frame_size is None else args.frame_size
    scale = default_scale(size) if args.scale is None else args.scale
    if not constants.MIN_FRAME_SIZE <= size <= constants.MAX_FRAME_SIZE:
        raise GazedriveError(
            f"--frame-size must be between {constants.MIN_FRAME_SIZE} and {constants.MAX_FRAME_SIZE}, got {size}"
        )
    if camera == "top" and size != 96:
        raise GazedriveError("the top-down camera renders 96×96 only; use --camera hood")
    if size * scale > 4096:
        raise GazedriveError(f"--scale {scale} makes a {size * scale}-px view; at most 4096")
    if args.tobii_serial and not args.tobii:
        raise GazedriveError("--tobii-serial needs --tobii")
    tracker, sdk = None, None
    if args.tobii:
        from gazedrive.gaze.live.tobii import find_tracker, load_sdk

        sdk = load_sdk()  # before a window opens: a missing SDK is one line, not a flash
        device = find_tracker(sdk, args.tobii_serial)
    view = HumanView(camera, size, scale)
    screen = open_window(view.window_size, fullscreen=args.tobii)
    try:
        if args.tobii:
            from gazedrive.gaze.live.tobii import TobiiRecorder

            tracker = TobiiRecorder(device, view.rect_on_display(screen.get_size()), (size, size))
        index = record_human_episode(
            Path(args.out),
            args.seed,
            screen,
            scale,
            args.max_steps,
            args.episode,
            camera=camera,
            frame_size=size,
            tracker=tracker,
            on_first_frame=lambda: print(
                f"track {args.seed}: driving — the arrow keys steer, give gas and brake; "
                "Esc ends the episode",
                flush=True,
            ),
        )
    finally:
        import pygame

        pygame.display.quit()
    print(
        f"{args.out}: episode {index} written with its {'Tobii' if args.tobii else 'mouse'} "
        f"gaze stream ({camera} camera, {size}×{size} frames, window {view.view_size} px)"
    )
    return 0
