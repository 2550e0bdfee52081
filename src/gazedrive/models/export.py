"""ONNX export of a Pipeline and its check against PyTorch."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch

from gazedrive.errors import GazedriveError
from gazedrive.io import atomic_path
from gazedrive.models.pipeline import Pipeline


class _Inputs(torch.nn.Module):
    """The pipeline with only the inputs it takes, in order (the exporter takes no None)."""

    def __init__(self, pipeline: Pipeline) -> None:
        super().__init__()
        self.pipeline = pipeline

    def forward(self, frames: torch.Tensor, *given: torch.Tensor) -> torch.Tensor:
        rest = list(given)
        speed = rest.pop(0) if self.pipeline.takes_speed else None
        maps = rest.pop(0) if self.pipeline.takes_gaze else None
        return self.pipeline(frames, speed, maps)


def export_onnx(pipeline: Pipeline, path: Path, opset: int = 17) -> None:
    """Write the pipeline as an ONNX graph: uint8 ``frames`` (N, H, W, 3) — (N, K, H, W, 3)
    for a driver with a frame history of K — (and, for drivers given the speed, float32
    ``speed`` (N,) in world units/s; for perfect-gaze drivers, float32 ``gaze_maps``
    (N, 96, 96) in [0, 1]) → ``actions`` (N, 3)."""
    example: tuple[torch.Tensor, ...] = (torch.zeros(sample_shape(pipeline, 1), dtype=torch.uint8),)
    names, axes = ["frames"], {"frames": {0: "batch"}, "actions": {0: "batch"}}
    if pipeline.takes_speed:
        example += (torch.zeros(1, dtype=torch.float32),)
        names.append("speed")
        axes["speed"] = {0: "batch"}
    if pipeline.takes_gaze:
        example += (torch.zeros(1, 96, 96, dtype=torch.float32),)
        names.append("gaze_maps")
        axes["gaze_maps"] = {0: "batch"}
    with atomic_path(path) as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notice
        torch.onnx.export(
            _Inputs(pipeline.eval()).eval(),
            example,
            str(tmp),
            input_names=names,
            output_names=["actions"],
            dynamic_axes=axes,
            opset_version=opset,
            dynamo=False,  # the dynamo exporter needs onnxscript, which we do not depend on
        )


def check_onnx(
    pipeline: Pipeline,
    path: Path,
    frames: np.ndarray | None = None,
    speed: np.ndarray | None = None,
    maps: np.ndarray | None = None,
) -> float:
    """Max |ONNX Runtime − PyTorch| over the actions of ``frames`` (default: 8 random frames)."""
    try:
        import onnxruntime as ort
    except ImportError as exc:
        raise GazedriveError("onnxruntime is not installed: pip install 'gazedrive[onnx]'") from exc
    rng = np.random.default_rng(0)
    if frames is None:
        frames = rng.integers(0, 256, sample_shape(pipeline, 8), dtype=np.uint8)
    feeds: dict[str, np.ndarray] = {"frames": frames}
    if pipeline.takes_speed:
        speed = rng.uniform(0, 100, len(frames)).astype(np.float32) if speed is None else speed
        feeds["speed"] = np.asarray(speed, np.float32)
    if pipeline.takes_gaze:
        maps = rng.uniform(0, 1, (len(frames), 96, 96)).astype(np.float32) if maps is None else maps
        feeds["gaze_maps"] = np.asarray(maps, np.float32)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = session.run(None, feeds)[0]
    return float(np.abs(got - pipeline.act(frames, speed, maps)).max())


def sample_shape(pipeline: Pipeline, n: int) -> tuple[int, ...]:
    """The shape of ``n`` samples of the pipeline's ``frames`` input."""
    height, width = pipeline.frame_shape
    k = pipeline.history[0]
    return (n, height, width, 3) if k == 1 else (n, k, height, width, 3)
