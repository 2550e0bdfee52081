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

Beyond the paper (``speed_input``): a single frame with the HUD masked does not show how fast
the car goes, yet the oracle's throttle and brake depend on it. As in conditional imitation
learning (Codevilla et al. 2018), the car's measured speed, divided by ``SPEED_SCALE``, goes
through a small measurement layer (1 → 16, ReLU) whose output is concatenated with the
flattened convolution features before the first FC layer. ``speed_head`` adds a linear head
that predicts the speed from the convolution features alone (Codevilla et al. 2019): its
auxiliary loss makes the image features carry speed, against the "inertia" problem where a
driver that is given the speed learns to keep doing what it did. With both off, the driver
is exactly the paper-style one above (same parameters, same initialisation).

Also beyond the paper (``history`` K, ``history_stride`` s): the input is the current frame
and K − 1 earlier ones, s steps apart, stacked on the channels oldest first (3K input
channels; :mod:`gazedrive.data.frames` builds the stacks), so the convolutions can see
motion — the other thing a single frame hides. Only the first convolution grows.

Fusion variants (:mod:`gazedrive.models.attention`): ``frame_channels`` 4 takes the map as a
fourth channel; ``two_stream`` splits each frame's 6 channels into the raw frame and the
frame × map, each through its own copy of the convolutions, and averages the two feature
maps (AGIL); ``coverage_head`` adds a 1×1 convolution on the second convolution's 21×21
activations whose spatial softmax the coverage loss compares with the gaze map (used in
training only: 37 parameters the driving pipeline ignores); ``predict(..., keep=)`` applies
gaze-modulated dropout to the first two convolutions' activations during training;
``predict`` also returns the last convolution's activations (64 × 5 × 5, what the FC layers
read), the map GABRIL's gaze regularisation shapes (:func:`gazedrive.models.losses.gaze_reg_loss`:
no parameters of its own).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn

from gazedrive.config import StageConfig

# (out_channels, kernel, stride) of the five convolutions.
PILOTNET_CONVS = ((24, 5, 2), (36, 5, 2), (48, 5, 2), (64, 3, 1), (64, 3, 1))
SPEED_SCALE = 100.0  # world units/s: the oracle's top speed, so normalised speed is ~[0, 1]
SPEED_FEATURES = 16  # width of the measurement layer
COVERAGE_LAYER = 1  # the coverage head reads the second convolution: 36 × 21 × 21 at 96 px
DROPOUT_LAYERS = (0, 1)  # gaze dropout on the activations of the first two convolutions


@dataclass(frozen=True)
class DriverConfig(StageConfig):
    input_size: int = 96
    hidden: tuple[int, int, int] = (100, 50, 10)
    outputs: int = 3
    speed_input: bool = False  # feed the measured speed to the FC part
    speed_head: bool = False  # auxiliary head predicting the speed from the image features
    # Frames stacked on the channels (the current one and history−1 earlier), and the
    # simulator steps between them.
    history: int = field(default=1, metadata={"positive": True})
    history_stride: int = field(default=1, metadata={"positive": True})
    frame_channels: int = 3  # input channels per frame: 3 (RGB), 4 (+ map), 6 (two streams)
    two_stream: bool = False  # raw and frame × map through two conv towers, features averaged
    coverage_head: bool = False  # training-only 1×1 conv for the coverage-based gaze loss

    def __post_init__(self) -> None:
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))
        if self.frame_channels not in (3, 4, 6) or self.two_stream != (self.frame_channels == 6):
            raise ValueError(
                f"frame_channels must be 3 or 4, or 6 with two_stream; got "
                f"{self.frame_channels} (two_stream={self.two_stream})"
            )
        if self.conv_output_side() < 1:
            raise ValueError(
                f"input_size {self.input_size} is too small for the PilotNet convolutions"
            )

    def conv_output_side(self) -> int:
        side = self.input_size
        for _, kernel, stride in PILOTNET_CONVS:
            side = (side - kernel) // stride + 1
        return side


class DriverOutput(NamedTuple):
    actions: torch.Tensor  # (N, 3)
    speed: torch.Tensor | None  # (N,) normalised, with speed_head
    coverage: torch.Tensor | None  # (N, h, w) logits over the coverage layer, with coverage_head
    # (N, C, h, w): the last convolution's activations after ReLU, the map the FC part reads
    # (two towers: their average); the gaze-reg fusion's loss is computed on it.
    features: torch.Tensor


def normalise_speed(speed: torch.Tensor) -> torch.Tensor:
    """Speed in world units/s (N,) → the driver's (N, 1) input."""
    return (speed.float() / SPEED_SCALE).reshape(-1, 1)


class Driver(nn.Module):
    """Frame (N, 3, 96, 96) in [0, 1] — (N, 3·history, 96, 96) with a frame history — (and,
    with ``speed_input``, the speed (N,) in world units/s) → actions (N, 3): steer, gas,
    brake."""

    def __init__(self, config: DriverConfig | None = None) -> None:
        super().__init__()
        self.config = config = config or DriverConfig()
        tower_channels = (3 if config.two_stream else config.frame_channels) * config.history
        self.convs = conv_tower(tower_channels)
        in_ch = PILOTNET_CONVS[-1][0]
        width = features = in_ch * config.conv_output_side() ** 2
        # Created only when asked for, so the paper-style driver's initialisation is unchanged.
        self.speed_in = nn.Linear(1, SPEED_FEATURES) if config.speed_input else None
        if config.speed_input:
            width += SPEED_FEATURES
        fcs = []
        for units in config.hidden:
            fcs.append(nn.Linear(width, units))
            width = units
        self.fcs = nn.ModuleList(fcs)
        self.head = nn.Linear(width, config.outputs)
        self.speed_out = nn.Linear(features, 1) if config.speed_head else None
        # The fusion variants' parts come last, so they change no other layer's initialisation.
        self.convs_b = conv_tower(tower_channels) if config.two_stream else None
        coverage_in = PILOTNET_CONVS[COVERAGE_LAYER][0]
        self.coverage = nn.Conv2d(coverage_in, 1, 1) if config.coverage_head else None

    def predict(
        self, x: torch.Tensor, speed: torch.Tensor | None = None, keep: torch.Tensor | None = None
    ) -> DriverOutput:
        """Actions (N, 3), and with ``speed_head`` the predicted normalised speed (N,), with
        ``coverage_head`` the coverage logits (N, 21, 21); always the last convolution's
        activations (N, 64, 5, 5). ``keep`` (N, 1, H, W): gaze
        dropout's keep probabilities at the input's resolution (training only)."""
        x = x * 2.0 - 1.0
        coverage = None
        if self.convs_b is None:
            x, coverage = self._tower(self.convs, x, keep)
        else:  # AGIL: per frame, channels 0–2 the raw frame, 3–5 the frame × map
            n, c, h, w = x.shape
            x = x.reshape(n, c // 6, 6, h, w)
            raw, masked = (x[:, :, i : i + 3].reshape(n, c // 2, h, w) for i in (0, 3))
            a, coverage = self._tower(self.convs, raw, keep)
            x = (a + self._tower(self.convs_b, masked, keep)[0]) * 0.5
        conv_map = x
        features = x.flatten(1)
        x = features
        if self.speed_in is not None:
            if speed is None:
                raise ValueError("this driver takes the car's speed: pass speed (N,)")
            x = torch.cat([x, F.relu(self.speed_in(normalise_speed(speed).to(x.dtype)))], 1)
        for fc in self.fcs:
            x = F.relu(fc(x))
        predicted_speed = None if self.speed_out is None else self.speed_out(features)[:, 0]
        return DriverOutput(self.head(x), predicted_speed, coverage, conv_map)

    def _tower(
        self, convs: nn.ModuleList, x: torch.Tensor, keep: torch.Tensor | None
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        coverage = None
        for i, conv in enumerate(convs):
            x = F.relu(conv(x))
            if keep is not None and self.training and i in DROPOUT_LAYERS:
                x = gaze_dropout(x, keep)
            if i == COVERAGE_LAYER and self.coverage is not None:
                coverage = self.coverage(x)[:, 0]
        return x, coverage

    def forward(self, x: torch.Tensor, speed: torch.Tensor | None = None) -> torch.Tensor:
        return self.predict(x, speed).actions


def conv_tower(in_channels: int) -> nn.ModuleList:
    """The five PilotNet convolutions."""
    convs, in_ch = [], in_channels
    for out_ch, kernel, stride in PILOTNET_CONVS:
        convs.append(nn.Conv2d(in_ch, out_ch, kernel, stride=stride))
        in_ch = out_ch
    return nn.ModuleList(convs)


def gaze_dropout(x: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
    """Dropout whose keep probability varies over the image (gaze-modulated dropout): each
    activation of (N, C, h, w) is kept with the probability of ``keep`` (N, 1, H, W)
    area-resampled to h × w, and scaled by 1/p when kept (inverted dropout, so the driver
    needs nothing at test time). A mask is drawn per channel and position."""
    p = F.adaptive_avg_pool2d(keep.to(x.dtype), x.shape[-2:]).clamp_min(1e-3)
    mask = torch.rand_like(x) < p
    return torch.where(mask, x / p, torch.zeros_like(x))
