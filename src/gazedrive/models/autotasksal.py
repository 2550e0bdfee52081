"""AutoTaskSal (section 3): Net1, an attention model learned without gaze, against a frozen Net2.

Net1 is fully convolutional (Figure 6) and gives one attention value in [0, 1] per frame
pixel. To keep it cheap at inference (it runs on every frame before the driver), it
computes logits at a quarter of the resolution and upsamples them bilinearly — a fixed,
parameter-free step that keeps the network fully convolutional — before the sigmoid::

    input          3 × 96 × 96 in [0, 1] (HUD rows zero)
    conv 16@5×5 s2 16 × 48 × 48  ReLU
    conv 32@3×3 s2 32 × 24 × 24  ReLU
    conv 32@3×3    32 × 24 × 24  ReLU
    conv 1@1×1     1 × 24 × 24   logits
    bilinear ×4    1 × 96 × 96   → sigmoid → attention

Parameters: 1 216 + 4 640 + 9 248 + 33 = 15 137.

The last bias starts at +2 (attention ≈ 0.88 everywhere): training starts from "keep every
pixel", where frozen Net2 drives as well as on raw frames, and LOSS1 then removes pixels
that LOSS2 does not need.

Training (Figure 9): ``total = λ1·LOSS1 + λ2·LOSS2`` (eq. 5) with LOSS1 the mean attention
(eq. 3) and LOSS2 Net2's action MSE on the frame × attention (eq. 4); only Net1 learns.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from gazedrive.config import StageConfig
from gazedrive.models import losses as loss_functions
from gazedrive.models.driver import Driver

INITIAL_LOGIT = 2.0


@dataclass(frozen=True)
class Net1Config(StageConfig):
    input_size: int = 96
    channels: tuple[int, int, int] = (16, 32, 32)
    upsample: int = 4  # logits are computed at input_size / upsample

    def __post_init__(self) -> None:
        object.__setattr__(self, "channels", tuple(int(c) for c in self.channels))
        if len(self.channels) != 3:
            raise ValueError("Net1 has three hidden convolution layers")
        if self.upsample != 4 or self.input_size % 4:
            raise ValueError("Net1 downsamples by exactly 4: input_size must be divisible by 4")


class Net1(nn.Module):
    """Frame (N, 3, H, W) in [0, 1] → attention (N, 1, H, W) in [0, 1]."""

    def __init__(self, config: Net1Config | None = None) -> None:
        super().__init__()
        self.config = config = config or Net1Config()
        c1, c2, c3 = config.channels
        self.conv1 = nn.Conv2d(3, c1, 5, stride=2, padding=2)
        self.conv2 = nn.Conv2d(c1, c2, 3, stride=2, padding=1)
        self.conv3 = nn.Conv2d(c2, c3, 3, padding=1)
        self.logit = nn.Conv2d(c3, 1, 1)
        nn.init.constant_(self.logit.bias, INITIAL_LOGIT)

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        """Low-resolution logits (N, 1, H/4, W/4); :func:`attention_from_logits` finishes."""
        x = F.relu(self.conv1(x * 2.0 - 1.0))
        x = F.relu(self.conv2(x))
        x = F.relu(self.conv3(x))
        return self.logit(x)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return attention_from_logits(self.logits(x), x.shape[-2:])


def attention_from_logits(logits: torch.Tensor, size: tuple[int, int] | torch.Size) -> torch.Tensor:
    """Bilinear upsampling to the frame size, then sigmoid: values in (0, 1)."""
    up = F.interpolate(logits, size=tuple(size), mode="bilinear", align_corners=False)
    return torch.sigmoid(up)


class AutoTaskSal(nn.Module):
    """Net1 in front of a frozen Net2: the unsupervised training setup of Figure 9."""

    def __init__(self, net1: Net1, net2: Driver) -> None:
        super().__init__()
        self.net1 = net1
        self.net2 = net2
        for p in self.net2.parameters():
            p.requires_grad_(False)
        self.net2.eval()

    def train(self, mode: bool = True) -> AutoTaskSal:
        super().train(mode)
        self.net2.eval()  # Net2's weights are fixed (no dropout / norm layers either way)
        return self

    def forward(
        self, x: torch.Tensor, speed: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        attention = self.net1(x)
        return attention, self.net2(x * attention, speed)

    def losses(
        self,
        x: torch.Tensor,
        actions: torch.Tensor,
        lambda1: float,
        lambda2: float,
        loss1_kind: str = "mean",
        speed: torch.Tensor | None = None,
        visible_rows: int | None = None,
        reduction: str = "mean",
    ) -> dict[str, torch.Tensor]:
        """Eq. 3–5 on one batch: total, loss1, loss2 (action MSE) and the kept fraction of
        the ``visible_rows`` top rows (the HUD rows are zero in every input)."""
        attention, predicted = self(x, speed)
        attention = attention.float()
        loss1 = loss_functions.attention_loss(attention, loss1_kind, reduction)
        loss2 = loss_functions.action_mse(predicted, actions, reduction)
        return {
            "loss": lambda1 * loss1 + lambda2 * loss2,
            "loss1": loss1,
            "loss2": loss2,
            "kept": loss_functions.kept_fraction(
                attention.detach(), visible_rows=visible_rows, reduction=reduction
            ),
        }
