"""Colour classes of CarRacing's default palette, for checking where projections land."""

from __future__ import annotations

import numpy as np


def is_road(rgb: np.ndarray) -> np.ndarray:
    """Grey road tiles: road colour (102, 102, 102) plus up to +5 per tile, smoothed edges."""
    rgb = rgb.astype(int)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return (abs(r - g) < 15) & (abs(g - b) < 15) & (r > 85) & (r < 130)


def is_grass(rgb: np.ndarray) -> np.ndarray:
    """Green grass: bg (102, 204, 102) and patches (102, 230, 102)."""
    rgb = rgb.astype(int)
    return (rgb[..., 1] - rgb[..., 0] > 60) & (rgb[..., 1] - rgb[..., 2] > 60)
