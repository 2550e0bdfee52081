"""Reduced-precision CPU inference: int8 convolutions, one frozen TorchScript graph.

At batch 1 the fp32 Model2 pipeline spends most of its time in RoadSal: ~85 M
multiply-adds of convolution and a fully connected layer of 10.6 M weights (42 MB, more
than the last-level cache, so it streams from memory every frame). :func:`fast_pipeline`
builds an int8 copy of any of the three pipelines:

- every convolution (RoadSal's, Net1's, the driver's) and RoadSal's FC layer quantized
  statically: int8 weights per output channel, activation ranges calibrated on real frames,
  run by PyTorch's ``x86`` quantized engine (VNNI int8 dot products where the CPU has
  them). The FC's 10.6 MB of int8 weights stay in the last-level cache between frames.
  Static (calibrated) activation scales make a frame's actions independent of the other
  frames in its batch, which dynamic quantization would not;
- the driver's small fully connected layers (0.17 M multiply-adds) stay fp32: they produce
  the actions, and int8 there saved nothing measurable;
- the whole pipeline (HUD mask, attention, multiply, driver, clipping) traced and frozen into
  one TorchScript graph, which removes the Python overhead of ~40 small operations a frame.

The result is not bit-equal to the fp32 pipeline. On the default run's held-out test
episodes the Model2 action MSE moved by less than 0.5 % (BENCHMARKS.md);
``benchmarks/infer.py`` prints the largest and mean action difference on the frames it times.
Measure them on your data before relying on the fast path.
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import torch
from torch import nn

from gazedrive.data.frames import frames_batch
from gazedrive.models.autotasksal import Net1, attention_from_logits
from gazedrive.models.driver import Driver
from gazedrive.models.pipeline import Pipeline

ENGINE = "x86"
CALIBRATION_BATCH = 32


@contextmanager
def _quantization() -> Iterator[None]:
    """Pack int8 weights for ENGINE (the engine is process-global state: restored after)."""
    if ENGINE not in torch.backends.quantized.supported_engines:
        raise RuntimeError(f"this PyTorch build has no {ENGINE!r} quantized engine")
    previous = torch.backends.quantized.engine
    torch.backends.quantized.engine = ENGINE
    try:
        with warnings.catch_warnings(), torch.no_grad():
            warnings.simplefilter("ignore")  # torch.ao / torch.jit deprecation notices
            yield
    finally:
        torch.backends.quantized.engine = previous


def _static_int8(module: nn.Module, calibration: torch.Tensor, keep_fp32: tuple[str, ...] = ()):
    """FX static quantization of ``module``'s convolutions (and its other quantizable layers
    except the submodules named in ``keep_fp32``), calibrated on ``calibration`` inputs."""
    from torch.ao.quantization import get_default_qconfig_mapping
    from torch.ao.quantization.quantize_fx import convert_fx, prepare_fx

    mapping = get_default_qconfig_mapping(ENGINE)
    for name in keep_fp32:
        mapping = mapping.set_module_name(name, None)
    observed = prepare_fx(copy.deepcopy(module).float().eval(), mapping, (calibration[:1],))
    for start in range(0, len(calibration), CALIBRATION_BATCH):
        observed(calibration[start : start + CALIBRATION_BATCH])
    return convert_fx(observed)


class _Logits(nn.Module):
    """Net1 up to its low-resolution logits, as a module FX can trace."""

    def __init__(self, net1: Net1) -> None:
        super().__init__()
        self.net1 = net1

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net1.logits(x)


class Int8Net1(nn.Module):
    """Net1 with int8 convolutions; the upsampling and sigmoid stay fp32."""

    def __init__(self, net1: Net1, calibration: torch.Tensor) -> None:
        super().__init__()
        with _quantization():
            self.logits = _static_int8(_Logits(net1), calibration)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return attention_from_logits(self.logits(x), x.shape[-2:])


def int8_driver(driver: Driver, calibration: torch.Tensor) -> nn.Module:
    """The driver with int8 convolutions and fp32 fully connected layers."""
    with _quantization():
        return _static_int8(driver, calibration, keep_fp32=("fcs", "head"))


class FastPipeline:
    """An int8 pipeline frozen into TorchScript: ``act`` as :meth:`Pipeline.act`.

    ``quantized`` keeps the eager int8 modules (for inspection); ``scripted`` is what runs.
    """

    def __init__(self, quantized: Pipeline) -> None:
        self.quantized = quantized.eval()
        self.kind = quantized.kind
        self.frame_shape = quantized.frame_shape
        self.camera = quantized.camera
        example = torch.zeros(1, *self.frame_shape, 3, dtype=torch.uint8)
        with _quantization():
            self.scripted = torch.jit.freeze(
                torch.jit.trace(self.quantized, (example,), check_trace=False)
            )

    def __call__(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 (N, H, W, 3) tensor → actions (N, 3)."""
        with torch.inference_mode():
            return self.scripted(frames)

    def act(self, frames: np.ndarray) -> np.ndarray:
        """numpy uint8 (H, W, 3) or (N, H, W, 3) → float32 actions (3,) or (N, 3)."""
        batch, single = frames_batch(frames)
        out = self(batch).numpy()
        return out[0] if single else out


def fast_pipeline(pipeline: Pipeline, calibration_frames: np.ndarray) -> FastPipeline:
    """An int8, TorchScript-frozen copy of ``pipeline`` (Model1, 2 or 3) for CPU inference.

    ``calibration_frames``: raw uint8 frames (N, H, W, 3) like the ones the pipeline will
    see (a few dozen from the training episodes are enough); they set the int8 activation
    ranges. ``pipeline`` itself is left unchanged.
    """
    frames = np.asarray(calibration_frames)
    height, width = pipeline.frame_shape
    if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[1:] != (height, width, 3):
        raise ValueError(
            f"calibration frames must be uint8 (N, {height}, {width}, 3) like the pipeline's, "
            f"got {frames.dtype} {frames.shape}"
        )
    if len(frames) == 0:
        raise ValueError("int8 calibration needs at least one frame")
    if (
        pipeline.takes_speed
        or pipeline.history[0] > 1
        or pipeline.fusion not in ("multiply", "floor")
    ):
        raise ValueError(
            "the int8 pipeline covers the paper's one-frame drivers; drivers given the speed, "
            "a frame history or a channel / two-stream fusion run fp32 (Pipeline) or ONNX "
            "Runtime (gazedrive export)"
        )
    quantized = copy.deepcopy(pipeline).eval()
    raw = torch.from_numpy(np.ascontiguousarray(frames))
    with torch.no_grad():
        scaled = pipeline.scaled(raw)
        if isinstance(pipeline.attention, Net1):
            quantized.attention = Int8Net1(pipeline.attention, scaled).eval()
        elif pipeline.attention is not None:  # RoadSal
            with _quantization():
                quantized.attention = _static_int8(pipeline.attention, scaled)
        # The driver is calibrated on what it will see: the int8 attention's inputs.
        quantized.driver = int8_driver(pipeline.driver, quantized.model_input(raw)).eval()
    return FastPipeline(quantized)
