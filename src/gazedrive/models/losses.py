"""The paper's loss functions as small pure functions of tensors.

- :func:`cosine_loss` — eq. 2, RoadSal's loss: minus the cosine between the flattened
  predicted and actual saliency maps, averaged over the batch.
- :func:`action_mse` — eq. 4 / eq. 6: squared error of steering, throttle and brake,
  averaged over the three actions (and the batch).
- :func:`attention_loss` — eq. 3, AutoTaskSal's LOSS1: the mean attention value; the text
  beside eq. 3 says "average of square", available as ``kind="mean_square"``.
- :func:`kept_fraction` — share of pixels with attention above a threshold (0.5).
"""

from __future__ import annotations

import torch

LOSS1_KINDS = ("mean", "mean_square")


def cosine_loss(predicted: torch.Tensor, actual: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """Eq. 2: ``-(PSM · ASM) / (‖PSM‖ ‖ASM‖)`` per map, averaged over the batch.

    Both inputs are (N, ...) and are flattened per sample. ``eps`` only guards an all-zero
    map; such targets are filtered out before training (frames without valid gaze).
    """
    p = predicted.reshape(predicted.shape[0], -1).float()
    a = actual.reshape(actual.shape[0], -1).float()
    dot = (p * a).sum(1)
    norms = p.norm(dim=1) * a.norm(dim=1)
    return -(dot / norms.clamp_min(eps)).mean()


def action_mse(predicted: torch.Tensor, actual: torch.Tensor) -> torch.Tensor:
    """Eq. 4: ``((Sp-Sg)² + (Tp-Tg)² + (Bp-Bg)²) / 3``, averaged over the batch."""
    return (predicted.float() - actual.float()).pow(2).mean()


def per_action_mse(predicted: torch.Tensor, actual: torch.Tensor) -> torch.Tensor:
    """MSE of each action separately (steer, gas, brake): shape (3,)."""
    return (predicted.float() - actual.float()).pow(2).mean(0)


def attention_loss(attention: torch.Tensor, kind: str = "mean") -> torch.Tensor:
    """LOSS1: eq. 3 (``"mean"``: Σ attention / (H·W)) or the text's mean of squares."""
    a = attention.float()
    if kind == "mean":
        return a.mean()
    if kind == "mean_square":
        return a.pow(2).mean()
    raise ValueError(f"LOSS1 kind must be one of {', '.join(LOSS1_KINDS)}, got {kind!r}")


def kept_fraction(attention: torch.Tensor, threshold: float = 0.5) -> torch.Tensor:
    """Fraction of attention values above ``threshold`` (the pixels the driver still sees)."""
    return (attention > threshold).float().mean()
