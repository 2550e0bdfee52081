"""World point → pixel projection for the top-down CarRacing camera.

CarRacing draws the world on a 1000×800 surface: translated so the car is at (500, 200),
rotated by −θ (θ = ``car.hull.angle``; the car faces (−sin θ, cos θ)), scaled by the zoom,
flipped vertically, then smooth-scaled to the frame size. Undoing those steps in closed form
gives the pixel of any world point, for any pose and zoom: 1.555 px per world unit across and
1.944 down at 96×96 with the full zoom, the car at column 48, row 72, facing up.

Pixel coordinates are continuous (column, row): pixel ``i`` spans ``[i, i + 1)``, so its
centre is ``i + 0.5`` and ``floor`` of a coordinate is the pixel it falls in.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gazedrive.data.hud import HUD_FRACTION

SURFACE_W = 1000.0  # CarRacing WINDOW_W
SURFACE_H = 800.0  # CarRacing WINDOW_H
CAR_SURFACE_X = SURFACE_W / 2  # the car's place on the surface before the flip
CAR_SURFACE_Y = SURFACE_H / 4
FULL_ZOOM = 2.7 * 6.0  # ZOOM * SCALE once the opening zoom animation is over


def zoom_at(sim_time: float) -> float:
    """The zoom CarRacing uses at a given env time (it animates over the first second)."""
    return 0.1 * 6.0 * max(1.0 - sim_time, 0.0) + FULL_ZOOM * min(sim_time, 1.0)


@dataclass(frozen=True)
class TopDownCamera:
    """CarRacing's chase camera, rendering ``width`` × ``height`` frames."""

    width: int = 96
    height: int = 96

    @property
    def hud_rows(self) -> int:
        return round(self.height * HUD_FRACTION)

    def project(
        self,
        points: np.ndarray,
        car_xy: np.ndarray | tuple[float, float],
        heading: float,
        zoom: float = FULL_ZOOM,
    ) -> np.ndarray:
        """Project world points (..., 2) to continuous pixel (column, row), shape (..., 2)."""
        points = np.asarray(points, dtype=np.float64)
        rel = points - np.asarray(car_xy, dtype=np.float64)
        angle = -heading
        c, s = np.cos(angle), np.sin(angle)
        rx = rel[..., 0] * c - rel[..., 1] * s
        ry = rel[..., 0] * s + rel[..., 1] * c
        surf_x = CAR_SURFACE_X + zoom * rx
        surf_y = SURFACE_H - (CAR_SURFACE_Y + zoom * ry)  # the vertical flip
        return np.stack([surf_x * self.width / SURFACE_W, surf_y * self.height / SURFACE_H], -1)

    def unproject(
        self,
        pixels: np.ndarray,
        car_xy: np.ndarray | tuple[float, float],
        heading: float,
        zoom: float = FULL_ZOOM,
    ) -> np.ndarray:
        """Inverse of :meth:`project`: continuous pixel (column, row) → world (x, y)."""
        pixels = np.asarray(pixels, dtype=np.float64)
        rx = (pixels[..., 0] * SURFACE_W / self.width - CAR_SURFACE_X) / zoom
        ry = (SURFACE_H - pixels[..., 1] * SURFACE_H / self.height - CAR_SURFACE_Y) / zoom
        c, s = np.cos(heading), np.sin(heading)  # rotate back by +θ
        x = rx * c - ry * s
        y = rx * s + ry * c
        return np.stack([x, y], -1) + np.asarray(car_xy, dtype=np.float64)

    def in_view(self, pixels: np.ndarray, exclude_hud: bool = True) -> np.ndarray:
        """Boolean mask of pixel coordinates inside the frame (and above the HUD)."""
        bottom = self.height - (self.hud_rows if exclude_hud else 0)
        return (
            (pixels[..., 0] >= 0)
            & (pixels[..., 0] < self.width)
            & (pixels[..., 1] >= 0)
            & (pixels[..., 1] < bottom)
        )
