"""RoadSal, the supervised visual-attention model of section 2.3.

As the paper describes it: a 96×96×3 frame; three convolution layers, each followed by
max pooling, ReLU activations; the output of the third pooling layer flattened; the maximum
over pairs of those values (maxout); one fully connected layer with a linear activation to
2304 values, read as a 48×48 attention map.

The paper leaves the kernel sizes and filter counts open and says it was inspired by
SalNet; we use SalNet's shallow-net sizes: 32 filters 5×5, 64 filters 3×3, 64 filters 3×3,
2×2 max pooling with stride 2, and "same" zero padding so the feature maps are 96 → 48 →
24 → 12 pixels wide. Shapes for one frame::

    input         3 × 96 × 96
    conv1 5×5     32 × 96 × 96    →  pool 2×2  32 × 48 × 48  →  ReLU
    conv2 3×3     64 × 48 × 48    →  pool 2×2  64 × 24 × 24  →  ReLU
    conv3 3×3     64 × 24 × 24    →  pool 2×2  64 × 12 × 12  →  ReLU
    flatten       9216
    maxout pairs  4608            (max of channels 2k and 2k+1 at each position)
    linear FC     2304 = 48 × 48

Parameters: 2 432 + 18 496 + 36 928 + 10 619 136 = 10 676 992.

Pairing: a Keras ``Flatten`` of a channels-last tensor puts neighbouring channels of one
position next to each other, so "max among pairs" of the flattened vector is the max of
channel 2k and 2k+1 at the same position; we compute exactly that (which is also cheap and
layout-independent). ReLU after max pooling is the paper's order and costs a quarter of
ReLU before it (the two commute: max and ReLU are both monotone).

The raw output is a linear map (it can be negative; the cosine loss ignores its scale).
:func:`gazedrive.models.attention.roadsal_attention` turns it into the [0, 1] map Model2
multiplies with the frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from gazedrive.config import StageConfig


@dataclass(frozen=True)
class RoadSalConfig(StageConfig):
    input_size: int = 96
    channels: tuple[int, int, int] = (32, 64, 64)
    kernels: tuple[int, int, int] = (5, 3, 3)
    output_size: int = 48  # the FC layer has output_size² units

    def __post_init__(self) -> None:
        object.__setattr__(self, "channels", tuple(int(c) for c in self.channels))
        object.__setattr__(self, "kernels", tuple(int(k) for k in self.kernels))
        if len(self.channels) != 3 or len(self.kernels) != 3:
            raise ValueError("RoadSal has exactly three convolution layers")
        if self.input_size % 8:
            raise ValueError(
                f"input_size must be divisible by 8 (three 2×2 poolings), got {self.input_size}"
            )
        if any(k % 2 == 0 for k in self.kernels):
            raise ValueError(f"kernels must be odd for 'same' padding, got {self.kernels}")
        if self.channels[-1] % 2:
            raise ValueError("the last layer needs an even number of channels for maxout pairs")

    @property
    def flat_features(self) -> int:
        side = self.input_size // 8
        return self.channels[-1] * side * side

    @property
    def maxout_features(self) -> int:
        return self.flat_features // 2


class RoadSal(nn.Module):
    """Frame (N, 3, 96, 96) in [0, 1], HUD masked → raw attention map (N, 48, 48)."""

    def __init__(self, config: RoadSalConfig | None = None) -> None:
        super().__init__()
        self.config = config = config or RoadSalConfig()
        c1, c2, c3 = config.channels
        k1, k2, k3 = config.kernels
        self.conv1 = nn.Conv2d(3, c1, k1, padding=k1 // 2)
        self.conv2 = nn.Conv2d(c1, c2, k2, padding=k2 // 2)
        self.conv3 = nn.Conv2d(c2, c3, k3, padding=k3 // 2)
        self.fc = nn.Linear(config.maxout_features, config.output_size**2)

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """The 4608 maxout features that feed the FC layer."""
        for conv in (self.conv1, self.conv2, self.conv3):
            x = F.relu(F.max_pool2d(conv(x), 2))
        n, c, h, w = x.shape
        return x.reshape(n, c // 2, 2, h, w).amax(2).flatten(1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        side = self.config.output_size
        return self.fc(self.features(x)).reshape(-1, side, side)
