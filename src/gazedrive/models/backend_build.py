"""Building a driver run's inference backends: torch fp32, torch int8, ONNX Runtime fp32
and ONNX Runtime static int8, each as an ``act``-like callable (frames [+ speeds] →
actions). :mod:`gazedrive.models.backend` times them and chooses one."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch

from gazedrive.errors import GazedriveError
from gazedrive.io import atomic_path
from gazedrive.models.export import export_onnx
from gazedrive.models.int8 import fast_pipeline
from gazedrive.models.pipeline import Pipeline, speed_batch

BACKENDS = ("torch", "int8", "onnx", "onnx_int8")


class Unavailable(GazedriveError):
    """This backend cannot run this pipeline."""


class _Act:
    """A backend as ``Pipeline.act``: frames (one sample or a batch) [+ speeds] → actions."""

    def __init__(self, pipeline: Pipeline, run_batch) -> None:
        self.pipeline, self.run_batch = pipeline, run_batch

    def __call__(self, frames: np.ndarray, speed: np.ndarray | float | None = None) -> np.ndarray:
        batch, single = self.pipeline.frames_batch(frames)
        s = speed_batch(speed, len(batch), self.pipeline.takes_speed)
        out = self.run_batch(batch, s)
        return out[0] if single else out


def _onnx_session(path: Path, pipeline: Pipeline):
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = options.inter_op_num_threads = 1  # as timed
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])

    def run_batch(batch: torch.Tensor, speed: torch.Tensor | None) -> np.ndarray:
        feeds = {"frames": batch.numpy()}
        if speed is not None:
            feeds["speed"] = speed.numpy()
        return session.run(None, feeds)[0]

    return _Act(pipeline, run_batch)


def _quantize_onnx(fp32: Path, out: Path, frames: np.ndarray, speeds: np.ndarray, speed: bool):
    from onnxruntime.quantization import (
        CalibrationDataReader,
        QuantFormat,
        QuantType,
        quantize_static,
    )

    class Calibration(CalibrationDataReader):
        def __init__(self) -> None:
            feeds = [{"frames": frames[i : i + 8]} for i in range(0, len(frames), 8)]
            for i, feed in enumerate(feeds):
                if speed:
                    feed["speed"] = speeds[8 * i : 8 * i + 8]
            self.feeds = iter(feeds)

        def get_next(self):
            return next(self.feeds, None)

    logging.disable(logging.WARNING)  # its advice to pre-process the graph, on the root logger
    try:
        with atomic_path(out) as tmp:
            quantize_static(
                str(fp32),
                str(tmp),
                Calibration(),
                quant_format=QuantFormat.QDQ,
                per_channel=True,
                activation_type=QuantType.QUInt8,
                weight_type=QuantType.QInt8,
            )
    finally:
        logging.disable(logging.NOTSET)


def build(name: str, pipeline: Pipeline, graphs: Path, calibration=None, speeds=None, tag="run"):
    """Backend ``name`` of ``pipeline`` as an ``act`` callable; ONNX graphs are written to (and
    reused from) ``graphs`` under ``tag``; int8 needs the calibration frames (and speeds)."""
    if name == "torch":
        return pipeline.act
    if name == "int8":
        if calibration is None:
            raise GazedriveError("int8 needs calibration frames")
        if pipeline.takes_speed or pipeline.history[0] > 1:
            raise Unavailable("int8 (fast_pipeline) covers drivers of one frame without the speed")
        try:
            fast = fast_pipeline(pipeline, calibration)
        except ValueError as exc:  # drivers given the speed, a history or another fusion
            raise Unavailable(str(exc)) from exc
        return _Act(pipeline, lambda batch, _speed: fast(batch).numpy())
    fp32 = graphs / f"{tag}-onnx.onnx"
    if not fp32.is_file():
        export_onnx(pipeline, fp32)
    if name == "onnx":
        return _onnx_session(fp32, pipeline)
    if name != "onnx_int8":
        raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {name!r}")
    quantized = graphs / f"{tag}-onnx_int8.onnx"
    if not quantized.is_file():
        if calibration is None:
            raise GazedriveError("onnx_int8 needs calibration frames")
        _quantize_onnx(fp32, quantized, calibration, speeds, pipeline.takes_speed)
    return _onnx_session(quantized, pipeline)
