"""Frames as the models see them: HUD masking, resizing to the models' side, float input.

These are the transforms every learning stage shares (training, the inference pipeline,
saliency evaluation), kept in the data layer so that neither the simulator nor the models
have to be imported to prepare a frame. CarRacing's bottom ``HUD_FRACTION`` of rows shows
speed, steering and wheel indicators (the action itself): they are zeroed before any model
sees a frame. A dataset's ``hud_rows`` (meta/info.json) says how many rows that is; hood
frames have none.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

HUD_FRACTION = 12 / 96  # CarRacing's bottom rows carry speed / steering indicators
MODEL_SIZE = 96  # RoadSal's and the driver's input side (section 2.3)


def hud_rows(height: int) -> int:
    """CarRacing's HUD rows at a frame height (12 of 96)."""
    return round(height * HUD_FRACTION)


def mask_hud(frames: np.ndarray, rows: int | None = None) -> np.ndarray:
    """Zero the HUD rows (speed, steering and wheel indicators show the action itself).

    Works on one frame (H, W, C) or a batch (..., H, W, C); returns a copy. ``rows`` is the
    dataset's ``hud_rows`` (0 for hood frames, which have no HUD); by default CarRacing's.
    """
    if frames.ndim < 3:
        raise ValueError(f"expected frames shaped (..., H, W, C), got {frames.shape}")
    out = np.array(frames, copy=True)
    rows = hud_rows(frames.shape[-3]) if rows is None else rows
    if rows:
        out[..., -rows:, :, :] = 0
    return out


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


def frames_batch(frames: np.ndarray) -> tuple[torch.Tensor, bool]:
    """numpy uint8 (H, W, 3) or (N, H, W, 3) → a (N, H, W, 3) tensor, and whether it was one."""
    frames = np.asarray(frames)
    if frames.dtype != np.uint8 or frames.ndim not in (3, 4) or frames.shape[-1] != 3:
        raise ValueError(
            f"expected uint8 frames (H, W, 3) or (N, H, W, 3), got {frames.dtype} {frames.shape}"
        )
    single = frames.ndim == 3
    return torch.from_numpy(np.ascontiguousarray(frames[None] if single else frames)), single
