"""Frame → action inference for Model1/2/3, and the input transforms training shares with it.

One raw frame (uint8 H×W×3 as the simulator renders it, HUD included) goes through::

    HUD rows → 0                   (the dataset's ``hud_rows``: the HUD shows the action)
    resize to 96×96 if needed      (bilinear, rounded back to 0..255: the models' input size)
    /255
    Model1: driver(frame)
    Model2: driver(frame × roadsal_attention(RoadSal(frame)))
    Model3: driver(frame × Net1(frame))
    → actions clipped to the action space (steer ∈ [-1, 1], gas, brake ∈ [0, 1])

The training code builds its inputs with the same functions (:func:`model_frames`,
:func:`frames_to_input`, :func:`roadsal_attention`, :func:`attention_input`), so what a
driver is trained on and what it sees when driving cannot drift apart. CarRacing's top-down
frames are already 96×96; other cameras (e.g. hood frames of 227×227, Deepdrive's size) are
reduced to 96×96 as the paper reduced its frames.

RoadSal map normalisation (Model2): the raw FC output is linear and can be negative, and the
cosine loss fixes only its direction, not its scale. We take ReLU, divide by the per-frame
maximum (peak 1, like the eq. 1 targets), lift it to ``floor + (1 − floor)·map`` and upsample
48 → 96 bilinearly. The most salient region keeps its pixel values and the rest of the frame
is dimmed to ``floor``, not erased: maps learned from eq. 1 targets (sigma 20/227 of the
width) are narrow, and with ``floor=0`` (the pure product) only ~4 % of the pixels keep half
their value, which cost Model2 most of the road (see the driver's ``--roadsal-floor``).
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from gazedrive import constants as K
from gazedrive.errors import GazedriveError
from gazedrive.io import atomic_path
from gazedrive.models.driver import Driver
from gazedrive.models.io import ATTENTION_FILE, WEIGHTS_FILE, load_model
from gazedrive.sim.env import hud_rows

INPUT_KINDS = ("raw", "roadsal", "autotasksal")
MODEL_SIZE = 96  # RoadSal's and the driver's input side (section 2.3)
ACTION_LOW = (-1.0, 0.0, 0.0)
ACTION_HIGH = (1.0, 1.0, 1.0)


def hud_keep(height: int, rows: int) -> torch.Tensor:
    """(1, 1, H, 1) float mask: 0 on the bottom ``rows`` HUD rows, 1 elsewhere."""
    keep = torch.ones(1, 1, height, 1)
    if rows:
        keep[..., height - rows :, :] = 0.0
    return keep


def resize_to_model(x: torch.Tensor) -> torch.Tensor:
    """Float NCHW frames in 0..255 → MODEL_SIZE², bilinear, rounded to whole levels (so the
    uint8 frames training keeps in memory and the pipeline's float path are the same)."""
    if tuple(x.shape[-2:]) == (MODEL_SIZE, MODEL_SIZE):
        return x
    x = F.interpolate(x, size=(MODEL_SIZE, MODEL_SIZE), mode="bilinear", align_corners=False)
    return x.round().clamp(0.0, 255.0)


def model_frames(frames: np.ndarray, rows: int, chunk: int = 256) -> torch.Tensor:
    """Raw uint8 (N, H, W, 3) → the models' uint8 (N, 96, 96, 3): HUD rows zeroed, resized."""
    out = []
    keep = hud_keep(frames.shape[1], rows)
    for start in range(0, len(frames), chunk):
        x = torch.from_numpy(np.ascontiguousarray(frames[start : start + chunk]))
        x = resize_to_model(x.permute(0, 3, 1, 2).float() * keep)
        out.append(x.to(torch.uint8).permute(0, 2, 3, 1).contiguous())
    if not out:
        return torch.zeros(0, MODEL_SIZE, MODEL_SIZE, 3, dtype=torch.uint8)
    return torch.cat(out)


def frames_to_input(frames: torch.Tensor) -> torch.Tensor:
    """uint8 (N, H, W, 3) → float (N, 3, H, W) in [0, 1] with channels_last strides (a view
    permutation: no copy before the conversion)."""
    return frames.permute(0, 3, 1, 2).float().mul_(1.0 / 255.0)


def roadsal_attention(
    raw: torch.Tensor, size: tuple[int, int] | torch.Size, floor: float = 0.0
) -> torch.Tensor:
    """RoadSal output (N, 48, 48) → attention (N, 1, H, W) in [floor, 1]: ReLU, ÷ per-frame
    max, ``floor + (1 − floor)·map``, bilinear upsampling. ``floor=0`` is the pure map."""
    a = F.relu(raw.float()).unsqueeze(1)
    a = a / a.amax(dim=(2, 3), keepdim=True).clamp_min(1e-6)
    if floor:
        a = a * (1.0 - floor) + floor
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
        hud: int | None = None,
        roadsal_floor: float = 0.0,
        camera: str = "top",
    ) -> None:
        super().__init__()
        self.camera = camera  # the camera its frames come from (closed loop renders the same)
        if kind not in INPUT_KINDS:
            raise ValueError(f"kind must be one of {', '.join(INPUT_KINDS)}, got {kind!r}")
        if (kind == "raw") != (attention is None):
            raise ValueError(
                f"kind {kind!r} {'takes no' if kind == 'raw' else 'needs an'} attention model"
            )
        self.kind = kind
        self.roadsal_floor = float(roadsal_floor)
        self.driver = driver.eval()
        self.attention = attention.eval() if attention is not None else None
        self.frame_shape = tuple(frame_shape)
        self.hud_rows = hud_rows(self.frame_shape[0]) if hud is None else int(hud)
        self.register_buffer(
            "row_keep", hud_keep(self.frame_shape[0], self.hud_rows), persistent=False
        )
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
        return cls(
            driver,
            kind,
            attention,
            frame_shape=shape,
            hud=config.get("hud_rows"),
            roadsal_floor=config.get("roadsal_floor", 0.0) if kind == "roadsal" else 0.0,
            camera=config.get("camera") or _dataset_camera(config.get("data")),
        )

    def scaled(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 (N, H, W, 3) → float (N, 3, 96, 96) in [0, 1], HUD rows zero."""
        return resize_to_model(frames.permute(0, 3, 1, 2).float() * self.row_keep) * (1.0 / 255.0)

    def model_input(self, frames: torch.Tensor) -> torch.Tensor:
        """What the driver sees: masked, scaled and (Model2/3) attention-multiplied frames."""
        x = self.scaled(frames)
        if self.kind == "roadsal":
            x = attention_input(
                x, roadsal_attention(self.attention(x), x.shape[-2:], self.roadsal_floor)
            )
        elif self.kind == "autotasksal":
            x = attention_input(x, self.attention(x))
        return x

    def forward(self, frames: torch.Tensor) -> torch.Tensor:
        actions = self.driver(self.model_input(frames))
        return torch.maximum(torch.minimum(actions, self.high), self.low)

    @torch.inference_mode()
    def act(self, frames: np.ndarray) -> np.ndarray:
        """numpy uint8 (H, W, 3) or (N, H, W, 3) → float32 actions (3,) or (N, 3)."""
        batch, single = frames_batch(frames)
        out = self(batch).numpy()
        return out[0] if single else out

    def attention_map(self, frames: np.ndarray) -> np.ndarray | None:
        """The [0, 1] attention the driver's input is multiplied with, (N, 96, 96) at the
        models' resolution; None for raw."""
        if self.attention is None:
            return None
        with torch.inference_mode():
            x = self.scaled(torch.from_numpy(np.ascontiguousarray(frames)))
            if self.kind == "roadsal":
                a = roadsal_attention(self.attention(x), x.shape[-2:], self.roadsal_floor)
            else:
                a = self.attention(x)
        return a[:, 0].numpy()


def frames_batch(frames: np.ndarray) -> tuple[torch.Tensor, bool]:
    """numpy uint8 (H, W, 3) or (N, H, W, 3) → a (N, H, W, 3) tensor, and whether it was one."""
    frames = np.asarray(frames)
    if frames.dtype != np.uint8 or frames.ndim not in (3, 4) or frames.shape[-1] != 3:
        raise ValueError(
            f"expected uint8 frames (H, W, 3) or (N, H, W, 3), got {frames.dtype} {frames.shape}"
        )
    single = frames.ndim == 3
    return torch.from_numpy(np.ascontiguousarray(frames[None] if single else frames)), single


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
        height, width = pipeline.frame_shape
        frames = np.random.default_rng(0).integers(0, 256, (8, height, width, 3), dtype=np.uint8)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    got = session.run(None, {"frames": frames})[0]
    return float(np.abs(got - pipeline.act(frames)).max())


def _dataset_camera(data: str | None) -> str:
    """Runs trained before config.json recorded the camera: ask their dataset (default top)."""
    try:
        info = json.loads((Path(data) / K.META_DIR / K.INFO_FILE).read_text())
        return str(info.get("camera", "top"))
    except (TypeError, OSError, json.JSONDecodeError):
        return "top"


def _read_run_config(run: Path) -> dict[str, Any]:
    path = run / "config.json"
    if not path.is_file():
        raise GazedriveError(f"{run}: not a training run folder (missing config.json)")
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise GazedriveError(f"{path}: invalid JSON ({exc})") from exc
