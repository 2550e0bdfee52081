"""Frames as the models see them: HUD rows zeroed, resized to the models' side, float input.

These are the transforms every learning stage shares (training, the inference pipeline,
saliency evaluation), kept in the data layer so that neither the simulator nor the models
have to be imported to prepare a frame. Which rows are CarRacing's HUD, and masking them in
numpy, is :mod:`gazedrive.data.hud`'s (no torch); here the same mask as a tensor.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from gazedrive.data.hud import mask_hud

MODEL_SIZE = 96  # RoadSal's and the driver's input side (section 2.3)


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
    if tuple(frames.shape[1:3]) == (MODEL_SIZE, MODEL_SIZE):
        # Nothing to resize: zeroing the rows in uint8 gives the float path's bytes (× 1 and
        # × 0 are exact) without its two conversions, a third of a DAgger round's loading.
        return torch.from_numpy(mask_hud(np.ascontiguousarray(frames, dtype=np.uint8), rows))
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


def frames_batch(frames: np.ndarray) -> tuple[torch.Tensor, bool]:
    """numpy uint8 (H, W, 3) or (N, H, W, 3) → a (N, H, W, 3) tensor, and whether it was one."""
    frames = np.asarray(frames)
    if frames.dtype != np.uint8 or frames.ndim not in (3, 4) or frames.shape[-1] != 3:
        raise ValueError(
            f"expected uint8 frames (H, W, 3) or (N, H, W, 3), got {frames.dtype} {frames.shape}"
        )
    single = frames.ndim == 3
    return torch.from_numpy(np.ascontiguousarray(frames[None] if single else frames)), single


# --- frame history (beyond the paper) ----------------------------------------------------
#
# A driver with ``history`` K and ``history_stride`` s sees the current frame and K − 1
# earlier ones, s steps apart, stacked on the channels oldest first: 3K channels. Before an
# episode has K·s frames the missing ones are its first frame (the usual frame-stacking
# start). Training builds the stacks by index (:func:`history_index`), a drive keeps a short
# buffer (:class:`FrameHistory`); both give the same stack, tested.


def history_offsets(history: int, stride: int) -> np.ndarray:
    """Steps back of each stacked frame, oldest first: [-(K-1)·s, …, -s, 0]."""
    if history < 1 or stride < 1:
        raise ValueError(f"history and stride must be ≥ 1, got {history} and {stride}")
    return -stride * np.arange(history - 1, -1, -1, dtype=np.int64)


def history_index(episode: np.ndarray, history: int, stride: int) -> np.ndarray:
    """Row indices (N, K) of each row's stacked frames, for rows ordered by time within
    contiguous episodes (``episode`` (N,) their episode ids): a frame further back than its
    episode's start is the episode's first frame."""
    episode = np.asarray(episode)
    n = len(episode)
    rows = np.arange(n, dtype=np.int64)
    new = np.ones(n, bool)
    new[1:] = episode[1:] != episode[:-1]
    start = np.maximum.accumulate(np.where(new, rows, 0))  # each row's episode start
    return np.maximum(rows[:, None] + history_offsets(history, stride)[None, :], start[:, None])


class FrameHistory:
    """The stacked frames of one drive, step by step: ``push`` the frame of each step, get
    (K, H, W, 3) back, exactly the stack :func:`history_index` gives for a recorded drive."""

    def __init__(self, history: int, stride: int) -> None:
        self.offsets = history_offsets(history, stride)
        self.span = int(-self.offsets[0]) + 1  # frames kept: the current one and K−1 strides back
        self.frames: list[np.ndarray] = []

    def reset(self) -> None:
        self.frames = []

    def push(self, frame: np.ndarray) -> np.ndarray:
        self.frames = [*self.frames[-(self.span - 1) :], frame] if self.span > 1 else [frame]
        last = len(self.frames) - 1
        return np.stack([self.frames[max(0, last + int(o))] for o in self.offsets])


def stack_history(x: torch.Tensor, history: int) -> torch.Tensor:
    """Per-frame model inputs (N·K, C, H, W), K consecutive per sample → (N, K·C, H, W)."""
    if history == 1:
        return x
    n = x.shape[0] // history
    return x.reshape(n, history * x.shape[1], *x.shape[2:])
