"""``gazedrive export RUN --out model.onnx``: the frame → action pipeline of a driver run as ONNX."""

from __future__ import annotations

import argparse
from pathlib import Path

EPILOG = """\
examples:
  gazedrive export runs/model2 --out model2.onnx
  python -c "import onnxruntime as ort, numpy as np; s = ort.InferenceSession('model2.onnx'); \\
             print(s.run(None, {'frames': np.zeros((1, 96, 96, 3), np.uint8)})[0])"

The graph takes uint8 frames (N, 96, 96, 3) exactly as the simulator renders them (HUD
included) and returns actions (N, 3): steer, gas, brake, clipped to the action space. It
contains the HUD mask, the attention model (RoadSal or Net1, for Model2 / Model3), the
multiplication and the driver. After writing, the export runs ONNX Runtime on real-looking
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
    p.add_argument("--opset", type=int, default=17, help="ONNX opset (default 17)")
    p.add_argument(
        "--tolerance", type=float, default=1e-4, help="max |ONNX − PyTorch| allowed (1e-4)"
    )
    p.add_argument("--no-check", action="store_true", help="skip the ONNX Runtime comparison")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from gazedrive.errors import GazedriveError
    from gazedrive.models.export import check_onnx, export_onnx
    from gazedrive.models.pipeline import Pipeline

    pipeline = Pipeline.from_run(args.run)
    export_onnx(pipeline, Path(args.out), opset=args.opset)
    message = f"{args.out}: {pipeline.kind} pipeline exported"
    if not args.no_check:
        diff = check_onnx(pipeline, Path(args.out))
        if diff > args.tolerance:
            raise GazedriveError(
                f"{args.out}: ONNX Runtime differs from PyTorch by {diff:.3g} > {args.tolerance}"
            )
        message += f", max |ONNX − PyTorch| = {diff:.2e}"
    print(message)
    return 0
