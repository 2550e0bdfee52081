"""``meta/info.json``: the dataset's typed metadata, checked once when it is read.

:class:`DatasetInfo` is the one reader and :func:`write_info` the one writer of the file.
Every field the later stages need is required (nothing is released, so there are no
fallbacks for older files): a missing or malformed one is refused with a one-line
GazedriveError naming the file and the field. Fields beyond the typed ones (``collect``,
``drive``, ``timestamp_clock``, ...) are kept as they are in :attr:`DatasetInfo.extra`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gazedrive import constants
from gazedrive.errors import GazedriveError
from gazedrive.io import read_json, write_json

REQUIRED = ("format_version", "env_id", "fps", "frame_shape", "camera", "camera_params", "hud_rows")


def _whole(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def check_frame_shape(value: Any, where: str) -> tuple[int, int, int]:
    """info.json's ``frame_shape``: [H, W, 3] with positive whole numbers."""
    ok = (
        isinstance(value, (list, tuple))
        and len(value) == 3
        and all(_whole(v) and v > 0 for v in value)
        and value[2] == 3
    )
    if not ok:
        raise GazedriveError(
            f"{where}: field 'frame_shape' is {str(value)[:60]}; expected [height, width, 3] "
            "with whole numbers > 0"
        )
    return (value[0], value[1], value[2])


def _check_version(value: Any, where: str) -> None:
    if not _whole(value) or value != constants.FORMAT_VERSION:
        raise GazedriveError(
            f"{where}: format_version is {str(value)[:40]}, this gazedrive reads {constants.FORMAT_VERSION}"
        )


@dataclass(frozen=True)
class DatasetInfo:
    """What ``meta/info.json`` says about a dataset (docs/FORMAT.md)."""

    env_id: str
    fps: float
    frame_shape: tuple[int, int, int]  # (H, W, 3) of the stored frames, HUD included
    camera: str  # "top" | "hood"
    camera_params: dict[str, Any]  # everything needed to rebuild the projection
    hud_rows: int  # bottom rows that show the action; masked in every learning input
    extra: dict[str, Any] = field(default_factory=dict)
    format_version: int = constants.FORMAT_VERSION
    source: str = field(default="DatasetInfo", compare=False, repr=False)  # named in errors

    def __post_init__(self) -> None:
        self._check(self.source)

    @property
    def height(self) -> int:
        return self.frame_shape[0]

    @property
    def width(self) -> int:
        return self.frame_shape[1]

    @property
    def collect(self) -> dict[str, Any]:
        """The collect config that recorded the dataset ({} for other writers)."""
        value = self.extra.get("collect")
        return value if isinstance(value, dict) else {}

    def _check(self, where: str) -> None:
        def fail(name: str, value: Any, expected: str) -> None:
            raise GazedriveError(
                f"{where}: field {name!r} is {str(value)[:60]}; expected {expected}"
            )

        _check_version(self.format_version, where)
        if not isinstance(self.env_id, str) or not self.env_id:
            fail("env_id", self.env_id, "the simulator's id (a string)")
        fps = self.fps
        if (
            isinstance(fps, bool)
            or not isinstance(fps, (int, float))
            or not (math.isfinite(fps) and fps > 0)
        ):
            fail("fps", fps, "a number > 0")
        shape = check_frame_shape(self.frame_shape, where)
        object.__setattr__(self, "frame_shape", shape)
        if self.camera not in constants.CAMERAS:
            fail("camera", self.camera, " or ".join(repr(c) for c in constants.CAMERAS))
        params = self.camera_params
        if not isinstance(params, dict) or params.get("kind") != self.camera:
            fail("camera_params", params, f"an object with 'kind': {self.camera!r}")
        if not _whole(self.hud_rows) or not 0 <= self.hud_rows < shape[0]:
            fail("hud_rows", self.hud_rows, f"a whole number in [0, {shape[0]})")

    @classmethod
    def from_dict(cls, data: dict[str, Any], where: str = "meta/info.json") -> DatasetInfo:
        _check_version(data.get("format_version"), where)
        missing = [k for k in REQUIRED if k not in data]
        if missing:
            raise GazedriveError(f"{where}: missing field(s) {', '.join(missing)}")
        return cls(
            **{k: data[k] for k in REQUIRED if k != "format_version"},
            extra={k: v for k, v in data.items() if k not in REQUIRED},
            format_version=data["format_version"],
            source=where,
        )

    @classmethod
    def read(cls, root: str | Path) -> DatasetInfo:
        """``<root>/meta/info.json``, checked."""
        path = Path(root) / constants.META_DIR / constants.INFO_FILE
        if not path.is_file():
            raise GazedriveError(f"{root}: not a gazedrive dataset (missing {path})")
        return cls.from_dict(read_json(path, "the dataset description (info.json)"), str(path))

    def to_dict(self) -> dict[str, Any]:
        return {
            **self.extra,
            "format_version": self.format_version,
            "env_id": self.env_id,
            "fps": self.fps,
            "frame_shape": list(self.frame_shape),
            "camera": self.camera,
            "camera_params": dict(self.camera_params),
            "hud_rows": self.hud_rows,
        }


def write_info(root: str | Path, info: DatasetInfo) -> Path:
    """The one writer of ``<root>/meta/info.json`` (atomic)."""
    path = Path(root) / constants.META_DIR / constants.INFO_FILE
    write_json(path, info.to_dict())
    return path
