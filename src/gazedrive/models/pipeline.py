"""Frame → action inference for Model1/2/3, and the input transforms training shares with it.

One raw frame (uint8 H×W×3 as the simulator renders it, HUD included) goes through::

    HUD rows → 0,  /255            (the HUD shows the action itself; never a model input)
    Model1: driver(frame)
    Model2: driver(frame × roadsal_attention(RoadSal(frame)))
    Model3: driver(frame × Net1(frame))
    → actions clipped to the action space (steer ∈ [-1, 1], gas, brake ∈ [0, 1])

The training code builds its inputs with the same functions (:func:`frames_to_input`,
:func:`roadsal_attention`, :func:`attention_input`), so what a driver is trained on and what
it sees when driving cannot drift apart.

RoadSal map normalisation (Model2): the raw FC output is linear and can be negative, and the
cosine loss fixes only its direction, not its scale. We take ReLU, divide by the per-frame
maximum (peak 1, like the eq. 1 targets), and upsample 48 → 96 bilinearly. The most salient
pixel keeps its value and the rest of the frame fades with the predicted saliency; a frame
whose map is all ≤ 0 would be blanked (the eps keeps it finite).
"""

from __future__ import annotations

import copy
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from gazedrive.errors import GazedriveError
from gazedrive.io import atomic_path
from gazedrive.models.driver import Driver
from gazedrive.models.io import ATTENTION_FILE, WEIGHTS_FILE, load_model
from gazedrive.models.roadsal import RoadSal
from gazedrive.sim.env import hud_rows

INPUT_KINDS = ("raw", "roadsal", "autotasksal")
ACTION_LOW = (-1.0, 0.0, 0.0)
ACTION_HIGH = (1.0, 1.0, 1.0)


def frames_to_input(frames: torch.Tensor) -> torch.Tensor:
    """uint8 (N, H, W, 3) → float (N, 3, H, W) in [0, 1] with channels_last strides (a view
    permutation: no copy before the conversion)."""
    return frames.permute(0, 3, 1, 2).float().mul_(1.0 / 255.0)


def roadsal_attention(raw: torch.Tensor, size: tuple[int, int] | torch.Size) -> torch.Tensor:
    """RoadSal output (N, 48, 48) → attention (N, 1, H, W) in [0, 1]: ReLU, ÷ per-frame max,
    bilinear upsampling."""
    a = F.relu(raw.float()).unsqueeze(1)
    a = a / a.amax(dim=(2, 3), keepdim=True).clamp_min(1e-6)
    return F.interpolate(a, size=tuple(size), mode="bilinear", align_corners=False)


def attention_input(x: torch.Tensor, attention: torch.Tensor) -> torch.Tensor:
    """Frame (N, 3, H, W) × attention (N, 1, H, W), broadcast over the RGB channels."""
    return x * attention


class Pipeline(nn.Module):
    """uint8 frames (N, H, W, 3) with the HUD → actions (N, 3), for one driver run.

    ``kind`` is the driver's input: ``raw`` (Model1), ``roadsal`` (Model2) or
    ``autotasksal`` (Model3); ``attention`` is RoadSal or Net1 (None for raw).
    """

    def __init__(
        self,
        driver: Driver,
        kind: str = "raw",
        attention: nn.Module | None = None,
        frame_shape: tuple[int, int] = (96, 96),
    ) -> None:
        super().__init__()
        if kind not in INPUT_KINDS:
            raise ValueError(f"kind must be one of {', '.join(INPUT_KINDS)}, got {kind!r}")
        if (kind == "raw") != (attention is None):
            raise ValueError(
                f"kind {kind!r} {'takes no' if kind == 'raw' else 'needs an'} attention model"
            )
        self.kind = kind
        self.driver = driver.eval()
        self.attention = attention.eval() if attention is not None else None
        self.frame_shape = tuple(frame_shape)
        height = self.frame_shape[0]
        keep = torch.ones(1, 1, height, 1)
        rows = hud_rows(height)
        if rows:
            keep[..., height - rows :, :] = 0.0
        self.register_buffer("row_keep", keep / 255.0, persistent=False)  # HUD mask and /255
        self.register_buffer("low", torch.tensor([ACTION_LOW]), persistent=False)
        self.register_buffer("high", torch.tensor([ACTION_HIGH]), persistent=False)

    @classmethod
    def from_run(cls, run: str | Path) -> Pipeline:
        """Load a driver run folder written by ``gazedrive train driver``."""
        run = Path(run)
        config = _read_run_config(run)
        if config.get("task") != "driver":
            raise GazedriveError(
                f"{run / 'config.json'}: task is {config.get('task')!r}; a pipeline needs a driver run"
            )
        kind = config.get("input", "raw")
        driver = load_model(run / WEIGHTS_FILE)
        if not isinstance(driver, Driver):
            raise GazedriveError(
                f"{run / WEIGHTS_FILE}: holds a {type(driver).__name__}, expected the driver"
            )
        attention = None if kind == "raw" else load_model(run / ATTENTION_FILE)
        expected = {"roadsal": "RoadSal", "autotasksal": "Net1"}.get(kind)
        if attention is not None and type(attention).__name__ != expected:
            raise GazedriveError(
                f"{run / ATTENTION_FILE}: holds a {type(attention).__name__}, expected {expected}"
            )
        shape = tuple(config.get("frame_shape", (96, 96, 3)))[:2]
        return cls(driver, kind, attention, frame_shape=shape)

    def model_input(self, frames: torch.Tensor) -> torch.Tensor:
        """What the driver sees: masked, scaled and (Model2/3) attention-multiplied frames."""
        x = frames.permute(0, 3, 1, 2).float() * self.row_keep
        if self.kind == "roadsal":
            x = attention_input(x, roadsal_attention(self.attention(x), x.shape[-2:]))
        elif self.kind == "autotasksal":
            x = attention_input(x, self.attention(x))
        return x

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        actions = self.driver(self.model_input(frames))
        return torch.maximum(torch.minimum(actions, self.high), self.low)

    @torch.inference_mode()
    def act(self, frames: np.ndarray) -> np.ndarray:
        """numpy uint8 (H, W, 3) or (N, H, W, 3) → float32 actions (3,) or (N, 3)."""
        frames = np.asarray(frames)
        if frames.dtype != np.uint8 or frames.ndim not in (3, 4) or frames.shape[-1] != 3:
            raise ValueError(
                f"expected uint8 frames (H, W, 3) or (N, H, W, 3), got {frames.dtype} {frames.shape}"
            )
        single = frames.ndim == 3
        batch = torch.from_numpy(np.ascontiguousarray(frames[None] if single else frames))
        out = self(batch).numpy()
        return out[0] if single else out

    def attention_map(self, frames: np.ndarray) -> np.ndarray | None:
        """The [0, 1] attention the driver's input is multiplied with, (N, H, W); None for raw."""
        if self.attention is None:
            return None
        with torch.inference_mode():
            x = (
                torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2).float()
                * self.row_keep
            )
            if self.kind == "roadsal":
                a = roadsal_attention(self.attention(x), x.shape[-2:])
            else:
                a = self.attention(x)
        return a[:, 0].numpy()


class _Reduced(nn.Module):
    """A model run in bf16 (convolutions via oneDNN's native bf16 kernels), fp32 in and out;
    RoadSal's 10.6 M-weight FC layer, which is memory-bound at batch 1, as dynamic int8."""

    def __init__(self, model: nn.Module, bf16: bool) -> None:
        super().__init__()
        self.dtype = torch.bfloat16 if bf16 else torch.float32
        self.model = copy.deepcopy(model).to(self.dtype).to(memory_format=torch.channels_last)
        self.is_roadsal = isinstance(model, RoadSal)
        if self.is_roadsal:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # torch.ao's deprecation notices
                self.fc = torch.ao.quantization.quantize_dynamic(
                    nn.Sequential(copy.deepcopy(model.fc).float()), {nn.Linear}, dtype=torch.qint8
                )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x.to(self.dtype)
        if self.is_roadsal:
            side = self.model.config.output_size
            return self.fc(self.model.features(x).float()).reshape(-1, side, side)
        return self.model(x).float()


def fast_pipeline(pipeline: Pipeline) -> Pipeline:
    """A reduced-precision copy for CPU inference: bf16 convolutions where the CPU has native
    bf16, RoadSal's FC in int8. Not bit-equal to the fp32 pipeline: measure the action
    difference on your data (benchmarks/infer.py prints it) before relying on it."""
    bf16 = bool(
        torch.backends.mkldnn.is_available() and torch.ops.mkldnn._is_mkldnn_bf16_supported()
    )
    attention = None if pipeline.attention is None else _Reduced(pipeline.attention, bf16)
    fast = Pipeline(pipeline.driver, pipeline.kind, pipeline.attention, pipeline.frame_shape)
    fast.driver = _Reduced(pipeline.driver, bf16).eval()
    fast.attention = None if attention is None else attention.eval()
    return fast


def export_onnx(pipeline: Pipeline, path: Path, opset: int = 17) -> None:
    """Write the pipeline as an ONNX graph: uint8 ``frames`` (N, H, W, 3) → ``actions`` (N, 3)."""
    height, width = pipeline.frame_shape
    example = torch.zeros(1, height, width, 3, dtype=torch.uint8)
    with atomic_path(path) as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the TorchScript exporter's deprecation notice
        torch.onnx.export(
            pipeline.eval(),
            (example,),
            str(tmp),
            input_names=["frames"],
            output_names=["actions"],
            dynamic_axes={"frames": {0: "batch"}, "actions": {0: "batch"}},
            opset_version=opset,
            dynamo=False,  # the dynamo exporter needs onnxscript, which we do not depend on
        )


def check_onnx(pipeline: Pipeline, path: Path, frames: np.ndarray | None = None) -> float:
    """Max |ONNX Runtime − PyTorch| over the actions of ``frames`` (default: 8 random frames)."""
    try:
        import onnxruntime as ort
    except ImportError as exc:
        raise GazedriveError("onnxruntime is not installed: pip install 'gazedrive[onnx]'") from exc
    if frames is None:
        frames = np.random.default_rng(0).integers(0, 256, (8, 96, 96, 3), dtype=np.uint8)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = session.run(None, {"frames": frames})[0]
    return float(np.abs(got - pipeline.act(frames)).max())


def _read_run_config(run: Path) -> dict[str, Any]:
    path = run / "config.json"
    if not path.is_file():
        raise GazedriveError(f"{run}: not a training run folder (missing config.json)")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise GazedriveError(f"{path}: invalid JSON ({exc})") from exc
