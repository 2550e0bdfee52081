"""How an attention map enters a driver's input: the one definition training and the
inference pipeline share.

RoadSal map normalisation (Model2): the raw FC output is linear and can be negative, and the
cosine loss fixes only its direction, not its scale. We take ReLU, divide by the per-frame
maximum (peak 1, like the eq. 1 targets), lift it to ``floor + (1 − floor)·map`` and upsample
48 → 96 bilinearly. With ``floor=0`` (the paper's pure product, the default) only ~4 % of the
pixels keep half their value; a floor keeps the rest of the frame dimmed, not erased (the
driver's ``--roadsal-floor``). Net1's map (Model3) is its sigmoid attention, computed from
its low-resolution logits (:func:`gazedrive.models.autotasksal.attention_from_logits`);
the floor lifts it the same way. SalFCN's (beyond the paper) is its 48×48 density, divided
by its per-frame maximum and upsampled as RoadSal's.

How the map enters the driver (``fusion``, beyond the paper; the study of issue 15):

- ``multiply``: frame × map (the paper's Model2 / Model3);
- ``floor``: frame × (α + (1 − α)·map): the periphery dimmed, not erased;
- ``channel``: the map as a fourth input channel beside the RGB frame;
- ``two-stream``: the raw frame and frame × map side by side (6 channels), each through its
  own convolution tower, their features averaged (AGIL, Zhang et al. 2018);
- ``coverage-loss`` and ``gaze-dropout``: the map shapes training only (an auxiliary loss on
  the convolution activations, Saran et al. 2021; dropout that keeps more units near the
  gaze, Chen et al. 2019); the driver sees the raw frame and needs no map when it drives;
- ``gaze-reg``: training only too: GABRIL's regulariser (Banayeeanzade et al. 2025), the
  squared error between the gaze map and a map of the driver's own last-convolution
  activations (:func:`gazedrive.models.losses.gaze_reg_loss`, which says how it differs
  from the coverage loss).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from gazedrive.models.autotasksal import attention_from_logits

INPUT_KINDS = ("raw", "roadsal", "autotasksal", "salfcn", "gaze")
# The input kinds whose map an attention net computes from the frame; ``gaze`` is the true
# gaze map, given beside the frame (the dataset's maps in training, the synthetic driver's
# map of the true state in closed loop: the perfect-gaze upper bound).
NET_INPUTS = ("roadsal", "autotasksal", "salfcn")
FUSIONS = (
    "multiply",
    "floor",
    "channel",
    "two-stream",
    "coverage-loss",
    "gaze-dropout",
    "gaze-reg",
)
TRAINING_ONLY_FUSIONS = ("coverage-loss", "gaze-dropout", "gaze-reg")  # the driving pipeline is raw
FUSION_CHANNELS = {"channel": 4, "two-stream": 6}  # per frame; 3 for the others


def map_floor(kind: str, fusion: str, roadsal_floor: float, fusion_floor: float) -> float:
    """The floor lifted under a map: α for ``floor`` fusion, else Model2's ``roadsal_floor``
    (the paper's 0 by default); Net1's maps are used as they are."""
    if fusion == "floor":
        return float(fusion_floor)
    return float(roadsal_floor) if kind == "roadsal" else 0.0


def fusion_channels(fusion: str) -> int:
    """Input channels per frame of a driver using ``fusion``."""
    if fusion not in FUSIONS:
        raise ValueError(f"fusion must be one of {', '.join(FUSIONS)}, got {fusion!r}")
    return FUSION_CHANNELS.get(fusion, 3)


def fuse(fusion: str, x: torch.Tensor, attention: torch.Tensor) -> torch.Tensor:
    """Frame (N, 3, H, W) and its [0, 1] attention (N, 1, H, W) → the driver's per-frame input
    (the floor, for ``floor``, is already in the attention)."""
    if fusion in ("multiply", "floor"):
        return attention_input(x, attention)
    if fusion == "channel":
        return torch.cat([x, attention.to(x.dtype)], 1)
    if fusion == "two-stream":
        return torch.cat([x, attention_input(x, attention)], 1)
    raise ValueError(f"fusion {fusion!r} does not change the driver's input")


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
    low-resolution output (RoadSal's raw 48×48 map or Net1's logits), or from the true gaze
    map (``gaze``)."""
    if kind == "roadsal":
        return roadsal_attention(low_res, size, floor)
    if kind == "salfcn":  # its 48×48 log density → a peak-1 map, as RoadSal's
        return roadsal_attention(torch.exp(low_res.float()), size, floor)
    if kind == "autotasksal":
        a = attention_from_logits(low_res, size)
        return a * (1.0 - floor) + floor if floor else a
    if kind == "gaze":  # the true map (N, h, w) in [0, 1], as the dataset's salmaps give it
        a = low_res.float().unsqueeze(1)
        if tuple(a.shape[-2:]) != tuple(size):
            a = F.interpolate(a, size=tuple(size), mode="bilinear", align_corners=False)
        return a * (1.0 - floor) + floor if floor else a
    raise ValueError(f"input {kind!r} has no attention map")


def low_res_attention(kind: str, model: torch.nn.Module, x: torch.Tensor) -> torch.Tensor:
    """What :func:`attention_map` finishes: RoadSal's raw output, SalFCN's log density, or
    Net1's logits."""
    return model.logits(x) if kind == "autotasksal" else model(x)


def driver_input(
    kind: str,
    x: torch.Tensor,
    low_res: torch.Tensor | None,
    floor: float = 0.0,
    fusion: str = "multiply",
) -> torch.Tensor:
    """The driver's image input: the frame (Model1, and the training-only fusions) or the
    frame fused with its attention (Model2/3: × the map by default)."""
    if kind == "raw" or fusion in TRAINING_ONLY_FUSIONS:
        return x
    return fuse(fusion, x, attention_map(kind, low_res, x.shape[-2:], floor))
