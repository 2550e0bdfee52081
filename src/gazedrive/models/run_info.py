"""A run folder's ``config.json``: the typed fields that loading and driving a run need.

:class:`RunInfo` is the one reader of the file (``gazedrive.train.loop.fit`` writes it: the
resolved TrainConfig plus the frame shape, HUD rows, camera, model and episodes). Every field
below is required and checked once (nothing is released, so there are no fallbacks for older
runs): a missing or malformed one is refused with a one-line GazedriveError naming the file and
the field. The whole file stays in :attr:`RunInfo.config` for callers that need the rest (DAgger
fine-tunes from the base run's TrainConfig).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gazedrive import constants
from gazedrive.data.folders import CONFIG_FILE
from gazedrive.data.info import check_frame_shape
from gazedrive.errors import GazedriveError
from gazedrive.io import read_json
from gazedrive.models.attention import FUSIONS

FIELDS = (
    "task",
    "input",
    "fusion",
    "roadsal_floor",
    "fusion_floor",
    "history",
    "history_stride",
    "frame_shape",
    "hud_rows",
    "camera",
    "data",
)


def _whole(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class RunInfo:
    """What a training run's ``config.json`` says about the run (docs/FORMAT.md)."""

    task: str  # roadsal, driver or autotasksal
    input: str  # the driver's map source: raw, roadsal, autotasksal or gaze
    fusion: str  # how the map enters the driver (gazedrive.models.attention.FUSIONS)
    roadsal_floor: float  # Model2's map floor
    fusion_floor: float  # α of the floor fusion
    history: int  # frames per sample
    history_stride: int  # steps between them
    frame_shape: tuple[int, int, int]  # (H, W, 3) as the camera renders them, HUD included
    hud_rows: int  # bottom rows masked in every input
    camera: str  # "top" | "hood"
    data: str  # the dataset folder it was trained on
    config: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)
    source: str = field(default="RunInfo", compare=False, repr=False)  # named in errors

    def __post_init__(self) -> None:
        self._check(self.source)

    @property
    def frame_history(self) -> tuple[int, int]:
        """(frames per sample, steps between them): what a drive stacks for the policy."""
        return self.history, self.history_stride

    def _check(self, where: str) -> None:
        def fail(name: str, expected: str) -> None:
            value = str(getattr(self, name))[:60]
            raise GazedriveError(f"{where}: field {name!r} is {value}; expected {expected}")

        for name in ("task", "input", "data"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                fail(name, "a non-empty string")
        if self.fusion not in FUSIONS:
            fail("fusion", f"one of {', '.join(FUSIONS)}")
        for name in ("roadsal_floor", "fusion_floor"):
            if not _number(getattr(self, name)):
                fail(name, "a finite number")
        for name in ("history", "history_stride"):
            if not _whole(getattr(self, name)) or getattr(self, name) < 1:
                fail(name, "a whole number >= 1")
        shape = check_frame_shape(self.frame_shape, where)
        object.__setattr__(self, "frame_shape", shape)
        if not _whole(self.hud_rows) or not 0 <= self.hud_rows < shape[0]:
            fail("hud_rows", f"a whole number in [0, {shape[0]})")
        if self.camera not in constants.CAMERAS:
            fail("camera", " or ".join(repr(c) for c in constants.CAMERAS))

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = CONFIG_FILE) -> RunInfo:
        missing = [k for k in FIELDS if k not in data]
        if missing:
            raise GazedriveError(f"{where}: missing field(s) {', '.join(missing)}")
        return cls(**{k: data[k] for k in FIELDS}, config=dict(data), source=where)

    @classmethod
    def read(cls, run: str | Path) -> RunInfo:
        """``<run>/config.json``, checked."""
        path = Path(run) / CONFIG_FILE
        if not path.is_file():
            raise GazedriveError(f"{run}: not a training run folder (missing {CONFIG_FILE})")
        return cls.from_dict(read_json(path, "a run's config"), str(path))
