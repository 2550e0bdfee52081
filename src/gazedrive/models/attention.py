"""How an attention map enters a driver's input: the one definition training and the
inference pipeline share.

RoadSal map normalisation (Model2): the raw FC output is linear and can be negative, and the
cosine loss fixes only its direction, not its scale. We take ReLU, divide by the per-frame
maximum (peak 1, like the eq. 1 targets), lift it to ``floor + (1 − floor)·map`` and upsample
48 → 96 bilinearly. With ``floor=0`` (the paper's pure product, the default) only ~4 % of the
pixels keep half their value; a floor keeps the rest of the frame dimmed, not erased (the
driver's ``--roadsal-floor``). Net1's map (Model3) is its sigmoid attention, computed from
its low-resolution logits (:func:`gazedrive.models.autotasksal.attention_from_logits`).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from gazedrive.models.autotasksal import attention_from_logits

INPUT_KINDS = ("raw", "roadsal", "autotasksal")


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


def attention_map(
    kind: str, low_res: torch.Tensor, size: tuple[int, int] | torch.Size, floor: float = 0.0
) -> torch.Tensor:
    """The full-resolution [0, 1] map of a driver input ``kind`` from its attention model's
    low-resolution output (RoadSal's raw 48×48 map or Net1's logits)."""
    if kind == "roadsal":
        return roadsal_attention(low_res, size, floor)
    if kind == "autotasksal":
        return attention_from_logits(low_res, size)
    raise ValueError(f"input {kind!r} has no attention map")


def low_res_attention(kind: str, model: torch.nn.Module, x: torch.Tensor) -> torch.Tensor:
    """What :func:`attention_map` finishes: RoadSal's raw output, or Net1's logits."""
    return model(x) if kind == "roadsal" else model.logits(x)


def driver_input(
    kind: str, x: torch.Tensor, low_res: torch.Tensor | None, floor: float = 0.0
) -> torch.Tensor:
    """The driver's image input: the frame (Model1) or the frame × attention (Model2/3)."""
    if kind == "raw":
        return x
    return attention_input(x, attention_map(kind, low_res, x.shape[-2:], floor))
