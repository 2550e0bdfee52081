"""The behavioral-cloning driver (Net2 in AutoTaskSal; Model1, Model2 and Model3 in section 4).

The paper's three drivers share one architecture and one set of hyper-parameters and differ
only in their input: the raw frame (Model1), the frame multiplied by RoadSal's map (Model2)
or by Net1's map (Model3). It does not give the architecture; we use a PilotNet-style CNN
(Bojarski et al. 2016: five convolutions, three hidden fully connected layers) sized for
96×96 frames, with ReLU and "valid" convolutions::

    input            3 × 96 × 96 in [0, 1] (HUD rows zero), rescaled to [-1, 1]
    conv 24@5×5 s2   24 × 46 × 46
    conv 36@5×5 s2   36 × 21 × 21
    conv 48@5×5 s2   48 × 9 × 9
    conv 64@3×3      64 × 7 × 7
    conv 64@3×3      64 × 5 × 5    → flatten 1600
    fc 100 → fc 50 → fc 10 → linear 3 (steer, gas, brake)

Parameters: 1 824 + 21 636 + 43 248 + 27 712 + 36 928 + 160 100 + 5 050 + 510 + 33 = 297 041.
The output is linear (MSE regression, eq. 4); the inference pipeline clips it to the action
space.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from gazedrive.config import StageConfig

# (out_channels, kernel, stride) of the five convolutions.
PILOTNET_CONVS = ((24, 5, 2), (36, 5, 2), (48, 5, 2), (64, 3, 1), (64, 3, 1))


@dataclass(frozen=True)
class DriverConfig(StageConfig):
    input_size: int = 96
    hidden: tuple[int, int, int] = (100, 50, 10)
    outputs: int = 3

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        if self.conv_output_side() < 1:
            raise ValueError(
                f"input_size {self.input_size} is too small for the PilotNet convolutions"
            )

    def conv_output_side(self) -> int:
        side = self.input_size
        for _, kernel, stride in PILOTNET_CONVS:
            side = (side - kernel) // stride + 1
        return side


class Driver(nn.Module):
    """Frame (N, 3, 96, 96) in [0, 1] → actions (N, 3): steer, gas, brake."""

    def __init__(self, config: DriverConfig | None = None) -> None:
        super().__init__()
        self.config = config = config or DriverConfig()
        convs, in_ch = [], 3
        for out_ch, kernel, stride in PILOTNET_CONVS:
            convs.append(nn.Conv2d(in_ch, out_ch, kernel, stride=stride))
            in_ch = out_ch
        self.convs = nn.ModuleList(convs)
        width = in_ch * config.conv_output_side() ** 2
        fcs = []
        for units in config.hidden:
            fcs.append(nn.Linear(width, units))
            width = units
        self.fcs = nn.ModuleList(fcs)
        self.head = nn.Linear(width, config.outputs)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x * 2.0 - 1.0
        for conv in self.convs:
            x = F.relu(conv(x))
        x = x.flatten(1)
        for fc in self.fcs:
            x = F.relu(fc(x))
        return self.head(x)
