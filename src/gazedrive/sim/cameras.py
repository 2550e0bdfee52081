"""The cameras a drive can be seen through, and the frames each one gives.

``top`` is CarRacing's own 96×96 chase view, rendered by the environment on every step (with
its HUD). ``hood`` is the first-person pinhole camera of :mod:`gazedrive.sim.hood_camera`, drawn
from the live Box2D world after each step at any square size, without a HUD. Recording
(``collect``), closed-loop evaluation and ``drive --model`` all take their frames from
:class:`CameraView`, so a driver is always evaluated through the camera it was trained on.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from gazedrive import constants
from gazedrive.data.info import DatasetInfo
from gazedrive.sim.base import Camera
from gazedrive.sim.env import CarRacingSimulator
from gazedrive.sim.hood_camera import HoodCamera, HoodRenderer
from gazedrive.sim.hood_render import DEFAULT_RASTER
from gazedrive.sim.shifts import Shift
from gazedrive.sim.top_camera import TopDownCamera


def make_camera(camera: str, frame_size: int = 96) -> TopDownCamera | HoodCamera:
    return HoodCamera(frame_size, frame_size) if camera == "hood" else TopDownCamera()


def camera_params(camera: str, frame_size: int = 96) -> dict:
    """What the later stages need to rebuild the camera (stored in info.json)."""
    return {"kind": camera, **asdict(make_camera(camera, frame_size))}


def camera_for(info: DatasetInfo) -> Camera:
    """The camera that rendered a dataset's frames (meta/info.json, checked when read)."""
    if info.camera == "top":
        return TopDownCamera(info.width, info.height)
    params = {k: v for k, v in info.camera_params.items() if k != "kind"}
    return HoodCamera(**{"width": info.width, "height": info.height, **params})


class CameraView:
    """Turns a simulator's state into the frame ``camera`` sees (``raster``: the hood
    renderer's rasteriser, :data:`gazedrive.sim.hood_render.RASTERS`; both draw the same
    frames). ``shift`` names the visual shifts of :mod:`gazedrive.sim.shifts` the frames
    are drawn under (default none): its world shifts act through :meth:`simulator`'s
    simulator, its pixel shifts in :meth:`frame`."""

    def __init__(
        self,
        camera: str = "top",
        frame_size: int = 96,
        raster: str = DEFAULT_RASTER,
        shift: tuple[str, ...] = (),
    ) -> None:
        if camera not in constants.CAMERAS:
            raise ValueError(
                f"camera must be one of {', '.join(constants.CAMERAS)}, got {camera!r}"
            )
        if camera == "top" and frame_size != 96:
            raise ValueError(
                f"the top-down camera renders 96×96 only, got frame_size={frame_size}; "
                "use the hood camera for other sizes"
            )
        if not constants.MIN_FRAME_SIZE <= frame_size <= constants.MAX_FRAME_SIZE:
            raise ValueError(
                f"frame_size must be between {constants.MIN_FRAME_SIZE} and {constants.MAX_FRAME_SIZE}, "
                f"got {frame_size}"
            )
        self.camera, self.frame_size = camera, frame_size
        self.shift = Shift(shift) if shift else None
        self._scene_rows = frame_size - make_camera(camera, frame_size).hud_rows
        self._hood = (
            HoodRenderer(make_camera(camera, frame_size), raster=raster)
            if camera == "hood"
            else None
        )

    def simulator(self, max_steps: int, top_frames: bool | None = None) -> CarRacingSimulator:
        """A simulator for this camera: one that draws no top-down frame when the camera
        draws its own view (about twice the steps per second for the hood camera; or as
        ``top_frames`` says), and draws its world under this view's shift."""
        top = self._hood is None if top_frames is None else top_frames
        return CarRacingSimulator(max_steps=max_steps, top_frames=top, shift=self.shift)

    def frame(self, sim: CarRacingSimulator, rendered: np.ndarray | None) -> np.ndarray:
        """``rendered`` is the env's own top-down frame of this step (reset or step result;
        None from a :meth:`simulator` of a camera that draws its own view)."""
        frame = rendered if self._hood is None else self._hood.render(sim.env.unwrapped)
        if self.shift is None or not self.shift.pixel:
            return frame
        return self.shift.frame(frame, sim.seed, sim.steps, self._scene_rows)
