"""What a person driving with ``drive --human`` sees, and where their pointer lands in a frame.

The recorded frame is the dataset's (``frame_size`` square, through ``camera``, exactly what
``collect`` records); the window shows the same moment at display resolution, ``scale``
window pixels per frame pixel, above a strip with the car's speed that is never recorded:

- hood: the same :class:`~gazedrive.sim.hood_camera.HoodCamera` drawn a second time at the view's
  size (same field of view, pitch and eye: only the pixel count differs), so the window is
  sharp and every window pixel maps to the same ray as its frame pixel;
- top: CarRacing's 96-px frame, scaled smoothly (bilinear) rather than blown up in blocks.

Both views cover exactly the frame, so window pixel ``u`` (spanning ``[u, u + 1)``, centre
``u + 0.5``) is frame coordinate ``(u + 0.5) · frame_size / view_size``; a pointer over the
strip or outside the window is not looking at the road and counts as invalid.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from gazedrive.errors import GazedriveError
from gazedrive.sim.cameras import CameraView, make_camera
from gazedrive.sim.env import CarRacingSimulator
from gazedrive.sim.hood_camera import HoodRenderer

STRIP_PX = 44  # height of the speed strip under the view, window pixels
FULL_BAR_SPEED = 100.0  # units/s at which the speed bar is full (the oracle tops out near 90)
STRIP_BG = (24, 24, 28)
BAR_BG = (60, 60, 66)
BAR_FG = (90, 200, 110)
TEXT = (235, 235, 235)


def default_scale(frame_size: int, target: int = 576) -> int:
    """Window pixels per frame pixel that make a view of about ``target`` px (at least 1)."""
    return max(1, round(target / frame_size))


class HumanView:
    """The recorded frame and the window's picture of one moment of a human drive."""

    def __init__(self, camera: str = "hood", frame_size: int = 96, scale: int = 6) -> None:
        if isinstance(scale, bool) or not isinstance(scale, int) or scale < 1:
            raise ValueError(f"scale must be a whole number ≥ 1, got {scale!r}")
        self.recorded = CameraView(camera, frame_size)  # checks camera and frame_size
        self.camera, self.frame_size, self.scale = camera, frame_size, scale
        self.view_size = frame_size * scale
        self._big = None
        if camera == "hood":
            same = dataclasses.replace(
                make_camera(camera, frame_size), width=self.view_size, height=self.view_size
            )
            # Already at display resolution: one sample per pixel keeps 50 fps on a laptop.
            self._big = HoodRenderer(same, supersample=1)
        self._font = None

    @property
    def window_size(self) -> tuple[int, int]:
        return self.view_size, self.view_size + STRIP_PX

    def rect_on_display(self, screen_size: tuple[int, int]) -> tuple[float, float, float, float]:
        """Where the view lies on a full-screen window of ``screen_size`` (it is drawn at the
        top-left corner): left, top, width, height in normalised display coordinates, as an
        eye tracker's display area gives gaze (Tobii Pro: (0, 0) top-left, (1, 1) bottom-right)."""
        width, height = screen_size
        if self.window_size[0] > width or self.window_size[1] > height:
            raise GazedriveError(
                f"the {self.window_size[0]}×{self.window_size[1]} view does not fit the "
                f"{width}×{height} display; choose a smaller --scale"
            )
        return 0.0, 0.0, self.view_size / width, self.view_size / height

    def simulator(self, max_steps: int) -> CarRacingSimulator:
        return self.recorded.simulator(max_steps)

    def frame(self, sim: CarRacingSimulator, rendered: np.ndarray | None) -> np.ndarray:
        """The frame the dataset records (``rendered``: the env's own top-down frame)."""
        return self.recorded.frame(sim, rendered)

    def to_frame(self, pos: tuple[float, float]) -> tuple[float, float] | None:
        """Window pixel (column, row) → continuous frame pixel; None off the view."""
        u, v = pos
        if not (0 <= u < self.view_size and 0 <= v < self.view_size):
            return None
        k = self.frame_size / self.view_size
        return (u + 0.5) * k, (v + 0.5) * k

    def picture(self, sim: CarRacingSimulator, frame: np.ndarray) -> np.ndarray:
        """The view at display resolution, uint8 (view, view, 3)."""
        import pygame

        return pygame.surfarray.array3d(self._surface(sim, frame)).swapaxes(0, 1)

    def show(self, screen, sim: CarRacingSimulator, frame: np.ndarray, speed: float) -> None:
        """Draw the view and the speed strip on ``screen`` and flip it."""
        import pygame

        screen.blit(self._surface(sim, frame), (0, 0))
        self._strip(screen, speed)
        pygame.display.flip()

    def _surface(self, sim: CarRacingSimulator, frame: np.ndarray):
        import pygame

        if self._big is not None:
            return pygame.surfarray.make_surface(self._big.render(sim.env.unwrapped).swapaxes(0, 1))
        small = pygame.surfarray.make_surface(np.ascontiguousarray(frame.swapaxes(0, 1)))
        return pygame.transform.smoothscale(small, (self.view_size, self.view_size))

    def _strip(self, screen, speed: float) -> None:
        import pygame

        if self._font is None:
            pygame.font.init()
            self._font = pygame.font.Font(None, 26)
        top, width = self.view_size, self.view_size
        screen.fill(STRIP_BG, (0, top, width, STRIP_PX))
        text = self._font.render(f"{speed:5.1f} units/s", True, TEXT)
        screen.blit(text, (8, top + (STRIP_PX - text.get_height()) // 2))
        left = 8 + text.get_width() + 12
        bar = pygame.Rect(left, top + STRIP_PX // 3, max(width - left - 8, 1), STRIP_PX // 3)
        screen.fill(BAR_BG, bar)
        filled = round(bar.width * min(max(speed / FULL_BAR_SPEED, 0.0), 1.0))
        screen.fill(BAR_FG, (bar.x, bar.y, filled, bar.height))
