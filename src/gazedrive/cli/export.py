"""``gazedrive export RUN --out model.onnx``: the frame → action pipeline of a driver run as ONNX."""

from __future__ import annotations

import argparse
from pathlib import Path

from gazedrive.cli.arguments import whole_in

# The opsets the pipeline exports with (torch's TorchScript exporter): below 11 the resize to
# 96×96 (bilinear, dynamic size) has no ONNX form; 21 is the newest checked here.
OPSETS = (11, 21)

EPILOG = """\
examples:
  gazedrive export runs/model2 --out model2.onnx
  python -c "import onnxruntime as ort, numpy as np; s = ort.InferenceSession('model2.onnx'); \\
             print(s.run(None, {'frames': np.zeros((1, 96, 96, 3), np.uint8)})[0])"
  gazedrive export runs/repro/runs/seed_0/model1_dagger --out m1s.onnx   # + input 'speed'

The graph takes uint8 frames (N, H, W, 3) exactly as the simulator renders them (HUD
included; (N, K, H, W, 3) for a driver with a frame history of K), and also float32
'speed' (N,) in world units/s for a driver given the speed, float32 'gaze_maps'
(N, 96, 96) in [0, 1] for a perfect-gaze driver; it returns actions (N, 3): steer, gas,
brake, clipped to the action space. It contains the HUD mask, the attention model (RoadSal,
Net1 or SalFCN, for Model2 / Model3 and the fusion variants), the map's fusion and the
driver. After writing, the export runs ONNX Runtime on real-looking
random frames and checks it matches PyTorch within --tolerance.
"""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help="export a driver run's frame → action pipeline to ONNX",
        description="Export a driver run's frame → action pipeline (HUD mask, attention, driver) to ONNX.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run", help="driver run folder (`gazedrive train driver --out RUN`)")
    p.add_argument("--out", required=True, help="ONNX file to write")
    p.add_argument(
        "--opset",
        type=whole_in(*OPSETS),
        default=17,
        help=f"ONNX opset, {OPSETS[0]}..{OPSETS[1]} (default 17)",
    )
    p.add_argument(
        "--tolerance", type=float, default=1e-4, help="max |ONNX − PyTorch| allowed (1e-4)"
    )
    p.add_argument("--no-check", action="store_true", help="skip the ONNX Runtime comparison")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import math

    from gazedrive.errors import GazedriveError
    from gazedrive.io import atomic_path
    from gazedrive.models.export import check_onnx, export_onnx
    from gazedrive.models.pipeline import Pipeline

    if not (math.isfinite(args.tolerance) and 0 <= args.tolerance <= 1):
        # actions lie in [-1, 1]: a tolerance above 1 lets a wrong graph through
        raise GazedriveError(f"--tolerance must be a finite number in [0, 1], got {args.tolerance}")
    out = Path(args.out)
    if out.is_dir():
        raise GazedriveError(f"{out}: is a folder; --out names the .onnx file to write")
    if out.suffix.lower() != ".onnx":
        # runtimes and viewers (Netron, onnxruntime's tools) pick the format by the name
        raise GazedriveError(
            f"{out}: --out must name an .onnx file, got {repr(out.suffix) if out.suffix else 'no suffix'}"
        )
    replaced = out.exists()
    pipeline = Pipeline.from_run(args.run)
    message = f"{out}: {pipeline.kind} pipeline exported" + (" (replaced)" if replaced else "")
    # Exported and checked under a temporary name: a graph that fails the check is not kept.
    with atomic_path(out) as tmp:
        export_onnx(pipeline, tmp, opset=args.opset)
        if not args.no_check:
            diff = check_onnx(pipeline, tmp)
            if diff > args.tolerance:
                raise GazedriveError(
                    f"{out}: ONNX Runtime differs from PyTorch by {diff:.3g} > {args.tolerance}; "
                    "nothing written"
                )
            message += f", max |ONNX − PyTorch| = {diff:.2e}"
    print(message)
    return 0
