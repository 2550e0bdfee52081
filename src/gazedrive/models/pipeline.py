"""Frame → action inference for Model1/2/3 (with or without the car's speed).

One raw frame (uint8 H×W×3 as the simulator renders it, HUD included) goes through::

    HUD rows → 0                   (the dataset's ``hud_rows``: the HUD shows the action)
    resize to 96×96 if needed      (bilinear, rounded back to 0..255: the models' input size)
    /255
    Model1: driver(frame [, speed])
    Model2: driver(frame × roadsal_attention(RoadSal(frame)) [, speed])
    Model3: driver(frame × Net1(frame) [, speed])
    salfcn: driver(frame × SalFCN map(frame) [, speed])             (beyond the paper)
    gaze:   driver(frame × the true gaze map given with it [, speed])  (the perfect-gaze bound)
    → actions clipped to the action space (steer ∈ [-1, 1], gas, brake ∈ [0, 1])

Training builds its inputs with the same functions (:mod:`gazedrive.data.frames` for the
frame, :func:`gazedrive.models.attention.driver_input` for the attention), so what a
driver is trained on and what it sees when driving cannot drift apart. CarRacing's top-down
frames are already 96×96; other cameras (e.g. hood frames of 227×227, Deepdrive's size) are
reduced to 96×96 as the paper reduced its frames. Drivers trained with ``speed_input`` also
take the car's measured speed in world units/s, one number per frame. Drivers with a frame
``history`` K > 1 take K frames per sample, (N, K, H, W, 3) oldest first (a drive stacks
them with :class:`gazedrive.data.frames.FrameHistory`); each frame goes through the steps
above on its own (its own attention map) and the K results are stacked on the channels.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from gazedrive.data.frames import (
    frames_batch,
    hud_keep,
    resize_to_model,
    stack_history,
)
from gazedrive.data.hud import hud_rows
from gazedrive.errors import GazedriveError
from gazedrive.models.attention import (
    FUSIONS,
    INPUT_KINDS,
    NET_INPUTS,
    TRAINING_ONLY_FUSIONS,
    driver_input,
    low_res_attention,
    map_floor,
)
from gazedrive.models.attention import attention_map as _attention_map
from gazedrive.models.driver import Driver
from gazedrive.models.io import ATTENTION_FILE, WEIGHTS_FILE, load_model
from gazedrive.models.run_info import RunInfo
from gazedrive.policy_factory import PolicyFactory

ACTION_LOW = (-1.0, 0.0, 0.0)
ACTION_HIGH = (1.0, 1.0, 1.0)
ATTENTION_CLASSES = {"roadsal": "RoadSal", "autotasksal": "Net1", "salfcn": "SalFCN"}


class Pipeline(nn.Module):
    """uint8 frames (N, H, W, 3) with the HUD (and the speed (N,) for drivers that take
    it) → actions (N, 3), for one driver run.

    ``kind`` is the driver's input: ``raw`` (Model1), ``roadsal`` (Model2),
    ``autotasksal`` (Model3) or ``gaze`` (the true gaze map, given with each frame as
    ``maps``); ``attention`` is RoadSal or Net1 (None for raw and gaze); ``fusion`` how the
    map enters (:mod:`gazedrive.models.attention`), over ``floor``.
    """

    def __init__(
        self,
        driver: Driver,
        kind: str = "raw",
        attention: nn.Module | None = None,
        frame_shape: tuple[int, int] = (96, 96),
        hud: int | None = None,
        floor: float = 0.0,
        camera: str = "top",
        fusion: str = "multiply",
    ) -> None:
        super().__init__()
        self.camera = camera  # the camera its frames come from (closed loop renders the same)
        if kind not in INPUT_KINDS:
            raise ValueError(f"kind must be one of {', '.join(INPUT_KINDS)}, got {kind!r}")
        if (kind in NET_INPUTS) != (attention is not None):
            raise ValueError(
                f"kind {kind!r} {'needs an' if kind in NET_INPUTS else 'takes no'} attention model"
            )
        if fusion not in FUSIONS or fusion in TRAINING_ONLY_FUSIONS:
            raise ValueError(
                f"fusion must be one of {', '.join(f for f in FUSIONS if f not in TRAINING_ONLY_FUSIONS)}"
                f" (the training-only ones drive as raw), got {fusion!r}"
            )
        self.kind, self.fusion = kind, fusion
        self.floor = float(floor)
        self.driver = driver.eval()
        self.takes_speed = bool(driver.config.speed_input)  # the driver's second input
        self.takes_gaze = kind == "gaze"  # the true gaze map (N, 96, 96) with each frame
        # Frames per sample and the steps between them (1, 1: one frame, the paper's driver).
        self.history = (int(driver.config.history), int(driver.config.history_stride))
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
        info = RunInfo.read(run)
        if info.task != "driver":
            raise GazedriveError(
                f"{info.source}: task is {info.task!r}; a pipeline needs a driver run"
            )
        kind, fusion = info.input, info.fusion
        if fusion in TRAINING_ONLY_FUSIONS:  # the map shaped training; the driver sees frames
            kind, fusion = "raw", "multiply"
        if kind not in INPUT_KINDS:
            raise GazedriveError(
                f"{info.source}: field 'input' is {kind!r}; expected one of {', '.join(INPUT_KINDS)}"
            )
        driver = load_model(run / WEIGHTS_FILE)
        if not isinstance(driver, Driver):
            raise GazedriveError(
                f"{run / WEIGHTS_FILE}: holds a {type(driver).__name__}, expected the driver"
            )
        attention = load_model(run / ATTENTION_FILE) if kind in NET_INPUTS else None
        expected = ATTENTION_CLASSES.get(kind)
        if attention is not None and type(attention).__name__ != expected:
            raise GazedriveError(
                f"{run / ATTENTION_FILE}: holds a {type(attention).__name__}, expected {expected}"
            )
        return cls(
            driver,
            kind,
            attention,
            frame_shape=info.frame_shape[:2],
            hud=info.hud_rows,
            floor=map_floor(kind, fusion, info.roadsal_floor, info.fusion_floor),
            camera=info.camera,
            fusion=fusion,
        )

    def scaled(self, frames: torch.Tensor) -> torch.Tensor:
        """uint8 (N, H, W, 3) → float (N, 3, 96, 96) in [0, 1], HUD rows zero."""
        return resize_to_model(frames.permute(0, 3, 1, 2).float() * self.row_keep) * (1.0 / 255.0)

    def model_input(self, frames: torch.Tensor, maps: torch.Tensor | None = None) -> torch.Tensor:
        """What the driver sees: masked, scaled and (Model2/3, gaze) map-fused frames; with a
        frame history, each of the K frames so, stacked on the channels."""
        k = self.history[0]
        if k > 1:
            frames = frames.reshape(-1, *frames.shape[2:])  # (N, K, H, W, 3) → (N·K, H, W, 3)
        x = self.scaled(frames)
        if self.attention is not None:
            low = low_res_attention(self.kind, self.attention, x)
            x = driver_input(self.kind, x, low, self.floor, self.fusion)
        elif self.takes_gaze:
            if maps is None:
                raise ValueError("this driver drives with the true gaze map: pass maps=")
            x = driver_input(self.kind, x, maps, self.floor, self.fusion)
        return stack_history(x, k)

    def forward(
        self,
        frames: torch.Tensor,
        speed: torch.Tensor | None = None,
        maps: torch.Tensor | None = None,
    ) -> torch.Tensor:
        x = self.model_input(frames, maps)
        actions = self.driver(x, speed if self.takes_speed else None)
        return torch.maximum(torch.minimum(actions, self.high), self.low)

    @torch.inference_mode()
    def act(
        self,
        frames: np.ndarray,
        speed: np.ndarray | float | None = None,
        maps: np.ndarray | None = None,
    ) -> np.ndarray:
        """numpy uint8 (H, W, 3) or (N, H, W, 3) [+ speed () or (N,)] [+ the true gaze maps
        (96, 96) or (N, 96, 96) in [0, 1], for a gaze driver] → float32 actions (3,) or
        (N, 3). H × W must be the run's frame size (``frame_shape``, its camera's): frames of
        another camera or size are refused, not resized."""
        batch, single = self.frames_batch(frames)
        out = self(
            batch,
            speed_batch(speed, len(batch), self.takes_speed),
            maps_batch(maps, len(batch), self.takes_gaze),
        ).numpy()
        return out[0] if single else out

    def frames_batch(self, frames: np.ndarray) -> tuple[torch.Tensor, bool]:
        """:meth:`act`'s frames as a batch tensor, and whether they were one sample."""
        k = self.history[0]
        if k == 1:
            batch, single = frames_batch(frames)
            self._check_frame_size(batch.shape)
            return batch, single
        frames = np.asarray(frames)
        single = frames.ndim == 4
        batch = frames[None] if single else frames
        if (
            batch.dtype != np.uint8
            or batch.ndim != 5
            or batch.shape[1] != k
            or batch.shape[-1] != 3
        ):
            raise ValueError(
                f"this driver takes {k} stacked frames per sample: uint8 ({k}, H, W, 3) or "
                f"(N, {k}, H, W, 3), got {frames.dtype} {frames.shape}"
            )
        self._check_frame_size(batch.shape)
        return torch.from_numpy(np.ascontiguousarray(batch)), single

    def _check_frame_size(self, shape: tuple[int, ...]) -> None:
        # The HUD mask is built for the camera's frames; any other size would fail deep in
        # torch with a broadcast error that names no frame.
        if tuple(shape[-3:-1]) != self.frame_shape:
            h, w = self.frame_shape
            raise ValueError(
                f"this driver takes {h}×{w} frames (its camera's, as trained), got "
                f"{shape[-3]}×{shape[-2]}"
            )

    def attention_map(self, frames: np.ndarray) -> np.ndarray | None:
        """The [0, 1] attention the driver's input is multiplied with, (N, 96, 96) at the
        models' resolution; None for raw."""
        if self.attention is None:
            return None
        with torch.inference_mode():
            x = self.scaled(torch.from_numpy(np.ascontiguousarray(frames)))
            low = low_res_attention(self.kind, self.attention, x)
            a = _attention_map(self.kind, low, x.shape[-2:], self.floor)
        return a[:, 0].numpy()


def speed_batch(speed: np.ndarray | float | None, n: int, needed: bool) -> torch.Tensor | None:
    """The speed argument of :meth:`Pipeline.act` as a float32 (n,) tensor, or None."""
    if not needed:
        return None
    if speed is None:
        raise ValueError("this driver was trained with the car's speed: pass speed=")
    s = np.array(speed, np.float32).reshape(-1)  # a copy: readers give read-only arrays
    if len(s) != n or not np.all(np.isfinite(s)):
        raise ValueError(f"expected {n} finite speed value(s), got {s.shape[0]}")
    return torch.from_numpy(s)


def maps_batch(maps: np.ndarray | None, n: int, needed: bool) -> torch.Tensor | None:
    """The maps argument of :meth:`Pipeline.act` as a float32 (n, h, w) tensor, or None."""
    if not needed:
        return None
    if maps is None:
        raise ValueError("this driver drives with the true gaze map: pass maps=")
    m = np.array(maps, np.float32)
    m = m[None] if m.ndim == 2 else m
    if m.ndim != 3 or len(m) != n or not np.all(np.isfinite(m)):
        raise ValueError(f"expected {n} finite gaze map(s) (h, w), got {np.shape(maps)}")
    return torch.from_numpy(m)


class RunPolicy(PolicyFactory):
    """A driver run as a closed-loop policy factory (:class:`gazedrive.policy_factory.PolicyFactory`):
    each worker process calls it once and gets ``Pipeline.act`` (frames, speeds → actions),
    on one thread. Which factory drives a run is :func:`gazedrive.train.policy.policy_for`'s
    choice; this one refuses a perfect-gaze driver, whose maps it cannot make."""

    def __init__(self, run: str | Path) -> None:
        self.run = str(run)
        info = RunInfo.read(run)
        if info.input == "gaze" and info.fusion not in TRAINING_ONLY_FUSIONS:
            raise GazedriveError(
                f"{info.source}: this driver drives with the true gaze map; its closed-loop "
                "policy is gazedrive.train.policy.PerfectGazePolicy"
            )
        # The frames per sample its policy takes: run_groups stacks them per drive.
        self.history = info.frame_history

    def build(self):
        # channels_last weights: the frames already arrive so (a permuted NHWC view), and
        # oneDNN then skips a reorder per layer: Model1 1.2× faster at the closed loop's
        # batch of 5 on one AVX2 core.
        return Pipeline.from_run(self.run).to(memory_format=torch.channels_last).act
