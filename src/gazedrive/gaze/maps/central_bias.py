"""The central-bias translation heuristic of section 2.2 (Fig. 4), as we read it.

Drivers mostly look near the end of the road, close to the image centre, so most maps peak
there. For a frame whose gaze point lies inside the *central square* (side 2σ, centred on
the frame centre c), four crops are added to the dataset, one per frame corner. Fig. 4(b)
shows the crop for the first corner as the region from that corner to the far side of the
*4σ square* around the centre (side 4σ, i.e. reaching 2σ past the centre), the rest being
discarded. So, with c = (W/2, H/2):

    corner 0 tl: x ∈ [0, cx + 2σ],   y ∈ [0, cy + 2σ]
    corner 1 tr: x ∈ [cx − 2σ, W],   y ∈ [0, cy + 2σ]
    corner 2 bl: x ∈ [0, cx + 2σ],   y ∈ [cy − 2σ, H]
    corner 3 br: x ∈ [cx − 2σ, W],   y ∈ [cy − 2σ, H]

Each crop is rescaled to the full frame size (bilinear, pixel centres at i + 0.5) and the gaze
point is moved with the same map, p' = (p − origin) · (W / crop width, H / crop height): for a
96-px frame (σ = 8.46) the crop is 64.9 px wide, the scale 1.479, and a gaze point at the
centre lands at (71.0, 71.0) for the tl crop: 23 px from the centre, outside the central
square. Any point of the central square leaves it (the nearest one lands 1.24σ from the
centre), which is what removes the bias. Its map is then eq. 1 around the moved point with
the same σ, as for every other frame.

The HUD rows at the bottom show the action; a rescaled HUD would reach above the 12 rows that
training masks, so crops are cut from HUD-masked frames by default.
"""

from __future__ import annotations

import numpy as np


def central_mask(
    gaze: np.ndarray, width: int, height: int, sigma: float, side_sigmas: float = 2.0
) -> np.ndarray:
    """True where a gaze point (N, 2) lies in the central square of side ``side_sigmas``·σ."""
    gaze = np.asarray(gaze, dtype=np.float64)
    half = side_sigmas * sigma / 2
    with np.errstate(invalid="ignore"):
        return (np.abs(gaze[:, 0] - width / 2) <= half) & (np.abs(gaze[:, 1] - height / 2) <= half)


def corner_boxes(width: int, height: int, sigma: float, reach_sigmas: float = 2.0) -> np.ndarray:
    """Crop boxes (4, 4) as x0, y0, x1, y1 for corners tl, tr, bl, br (continuous pixels)."""
    cx, cy, r = width / 2, height / 2, reach_sigmas * sigma
    left, right = (0.0, cx + r), (cx - r, float(width))
    top, bottom = (0.0, cy + r), (cy - r, float(height))
    return np.array(
        [
            [left[0], top[0], left[1], top[1]],
            [right[0], top[0], right[1], top[1]],
            [left[0], bottom[0], left[1], bottom[1]],
            [right[0], bottom[0], right[1], bottom[1]],
        ]
    )


def transform_points(points: np.ndarray, box: np.ndarray, width: int, height: int) -> np.ndarray:
    """Where points (..., 2) of the frame land in the crop ``box`` rescaled to full size."""
    x0, y0, x1, y1 = box
    scale = np.array([width / (x1 - x0), height / (y1 - y0)])
    return (np.asarray(points, dtype=np.float64) - np.array([x0, y0])) * scale


def crop_resize(frames: np.ndarray, box: np.ndarray, chunk: int = 16) -> np.ndarray:
    """Crop every frame (M, H, W, C) to ``box`` and rescale to (M, H, W, C), bilinear.

    Separable: rows are interpolated first (gathering whole uint8 rows is cheap), then
    columns. Chunks of frames keep the float32 temporaries in cache.
    """
    m, height, width = frames.shape[:3]
    x0, y0, x1, y1 = box
    # Output pixel centre u + 0.5 comes from source coordinate x0 + (u + 0.5)·(crop / full);
    # in array-index space (centres at integers) that is minus 0.5.
    sx = x0 + (np.arange(width) + 0.5) * (x1 - x0) / width - 0.5
    sy = y0 + (np.arange(height) + 0.5) * (y1 - y0) / height - 0.5
    ix0, wx = _taps(sx, width)
    iy0, wy = _taps(sy, height)
    wx = wx.astype(np.float32)[None, None, :, None]
    wy = wy.astype(np.float32)[None, :, None, None]
    out = np.empty(frames.shape, dtype=np.float32 if frames.dtype != np.uint8 else np.uint8)
    for a in range(0, m, chunk):
        part = frames[a : a + chunk]
        top = part[:, iy0].astype(np.float32)
        top += (part[:, iy0 + 1] - top) * wy
        left = top[:, :, ix0]
        left += (top[:, :, ix0 + 1] - left) * wx
        if out.dtype == np.uint8:
            np.rint(left, out=left)  # bilinear weights keep values within 0..255
        out[a : a + chunk] = left
    return out


def _taps(coord: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    coord = np.clip(coord, 0, size - 1)
    i0 = np.minimum(np.floor(coord).astype(np.int64), size - 2)
    return i0, coord - i0


def central_bias_crops(
    frames: np.ndarray,
    gaze: np.ndarray,
    valid: np.ndarray,
    sigma: float,
    side_sigmas: float = 2.0,
    reach_sigmas: float = 2.0,
) -> dict[str, np.ndarray]:
    """The four corner crops of every valid frame whose gaze is central (section 2.2).

    Returns ``aug_frames`` (M, H, W, C), ``aug_gaze`` (M, 2), ``aug_source`` (M,) source frame
    index and ``aug_corner`` (M,) 0..3, ordered by source frame then corner.
    """
    _n, height, width = frames.shape[:3]
    source = np.flatnonzero(
        np.asarray(valid, dtype=bool) & central_mask(gaze, width, height, sigma, side_sigmas)
    )
    boxes = corner_boxes(width, height, sigma, reach_sigmas)
    crops = np.empty((len(source), 4, *frames.shape[1:]), dtype=frames.dtype)
    moved = np.empty((len(source), 4, 2), dtype=np.float64)
    for c, box in enumerate(boxes):  # four corners; each is one vectorised call over frames
        crops[:, c] = crop_resize(frames[source], box)
        moved[:, c] = transform_points(gaze[source], box, width, height)
    return {
        "aug_frames": crops.reshape(-1, *frames.shape[1:]),
        "aug_gaze": moved.reshape(-1, 2).astype(np.float32),
        "aug_source": np.repeat(source, 4).astype(np.int32),
        "aug_corner": np.tile(np.arange(4), len(source)).astype(np.int8),
    }
