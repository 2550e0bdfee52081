"""AutoTaskSal's Net2: the frozen driver whose loss trains Net1 (``--net2 RUN``), loaded and
checked to be one Net1's map can feed: a raw-frame, one-frame driver."""

from __future__ import annotations

from pathlib import Path

from gazedrive.errors import GazedriveError
from gazedrive.models.driver import Driver
from gazedrive.models.io import WEIGHTS_FILE, load_model
from gazedrive.models.run_info import CONFIG_FILE, RunInfo


def load_net2(source: Path) -> Driver:
    """The driver of run ``source``, or a one-line error saying why it cannot be Net2."""
    net2 = load_model(source / WEIGHTS_FILE)
    if not isinstance(net2, Driver):
        raise GazedriveError(
            f"{source / WEIGHTS_FILE}: holds a {type(net2).__name__}; --net2 needs a driver run"
        )
    input_kind = RunInfo.read(source).input
    if input_kind != "raw" or net2.config.frame_channels != 3:
        # Net1's map multiplies the raw frame Net2 sees; a map-fused driver would get a
        # frame of the wrong channels (or a second map) and fail deep inside torch.
        raise GazedriveError(
            f"{source / CONFIG_FILE}: Net2 is a driver of input {input_kind!r} with "
            f"{net2.config.frame_channels} channels a frame; --net2 needs a raw-frame "
            "driver (Model1: gazedrive train driver --input raw)"
        )
    if net2.config.history != 1:
        raise GazedriveError(
            f"{source / WEIGHTS_FILE}: Net2 sees {net2.config.history} stacked frames; "
            "AutoTaskSal's Net1 makes one map per frame, so --net2 needs a one-frame driver"
        )
    return net2
