"""Where the road is in each frame, for the synthetic gaze model.

For every frame of an episode: centre-line points every world unit ahead of the car projected
into the picture (through the dataset's own camera, top-down or hood), the last visible one,
whether a bend is coming, and the tangent point of its inner edge (the point of the inner
kerb the line of sight grazes; Land & Lee 1994). :meth:`RoadView.target` turns a fixation
kind and distance into a pixel. The model's few settings it needs come as arguments
(:func:`gazedrive.gaze.synth.eye.road_view` passes them from a ``SynthGazeConfig``), so this
module sits below the model and imports nothing of it.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from gazedrive import constants
from gazedrive.sim.base import Camera
from gazedrive.sim.env import ROAD_HALF_WIDTH

KINDS = ("path", "tangent", "near", "far")  # fixation targets, in the events' "kind" codes


class RoadView:
    """Per-frame road geometry in the picture: path points ahead, visibility, tangent points.

    ``max_lookahead``: how far ahead the path is followed (world units); ``min_distance``:
    the nearest point ahead a target may be; ``margin_px``: how far inside the picture the
    last visible path point must be; ``tangent_inset``: how far inside the road edge the
    tangent points lie (world units); ``bend_deg``: the heading change of the visible road
    that makes it a bend.
    """

    def __init__(
        self,
        table: pd.DataFrame,
        track: np.ndarray,
        camera: Camera,
        *,
        max_lookahead: float,
        min_distance: float,
        margin_px: float,
        tangent_inset: float,
        bend_deg: float,
    ) -> None:
        self.step = 1.0  # world units between grid points ahead of the car
        pose = table[["x", "y", "heading"]].to_numpy(np.float64)
        zoom = table[constants.ZOOM].to_numpy(np.float64) if constants.ZOOM in table else None
        self.speed = table["speed"].to_numpy(np.float64)
        centre = _path_ahead(track[:, -2:], pose, max_lookahead, self.step)  # (T,K,2)
        tangent = np.gradient(centre, axis=1)
        tangent /= np.maximum(np.linalg.norm(tangent, axis=-1, keepdims=True), 1e-9)
        left = np.stack([-tangent[..., 1], tangent[..., 0]], -1)
        inset = ROAD_HALF_WIDTH - tangent_inset
        grids = np.stack([centre, centre + inset * left, centre - inset * left], 1)  # (T,3,K,2)
        pix = np.empty_like(grids)
        for f in range(len(pose)):  # one projection call per frame keeps the camera generic
            z = {} if zoom is None else {"zoom": float(zoom[f])}
            pix[f] = camera.project(grids[f], pose[f, :2], float(pose[f, 2]), **z)
        self.pix = pix
        inside = _inside(camera, pix[:, 0], margin_px)
        self.k_min = round(min_distance / self.step)
        outside = ~inside
        outside[:, : self.k_min + 1] = False
        first_out = np.where(outside.any(1), outside.argmax(1), inside.shape[1])
        self.k_vis = np.maximum(first_out - 1, self.k_min)  # last visible grid index
        self._tangent_points(pose, centre, left, tangent, bend_deg)

    def _tangent_points(self, pose, centre, left, tangent, bend_deg: float) -> None:
        frames = np.arange(len(pose))
        heading = np.unwrap(np.arctan2(tangent[..., 1], tangent[..., 0]), axis=1)
        turn = heading[frames, self.k_vis] - heading[:, 0]
        self.bend = np.abs(turn) >= math.radians(bend_deg)
        side = np.where(turn > 0, 1.0, -1.0)  # +1: bend to the left, inner edge on the left
        edge = centre + ROAD_HALF_WIDTH * side[:, None, None] * left
        rel = edge - pose[:, None, :2]
        fwd = np.stack([-np.sin(pose[:, 2]), np.cos(pose[:, 2])], -1)[:, None, :]
        bearing = (
            np.arctan2(fwd[..., 0] * rel[..., 1] - fwd[..., 1] * rel[..., 0], (fwd * rel).sum(-1))
            * side[:, None]
        )
        k = np.arange(bearing.shape[1])
        bearing[(k[None, :] < self.k_min) | (k[None, :] > self.k_vis[:, None])] = -np.inf
        self.k_tangent = bearing.argmax(1)
        grid = np.where(side > 0, 1, 2)
        self.tangent_pix = self.pix[frames, grid, self.k_tangent]

    def target(self, kind: np.ndarray, distance: np.ndarray, frame: np.ndarray) -> np.ndarray:
        """Pixel (col, row) of each fixation target, vectorised over (kind, distance, frame)."""
        kind, frame = np.asarray(kind), np.asarray(frame)
        k = np.clip(np.asarray(distance) / self.step, self.k_min, self.k_vis[frame])
        i0 = np.minimum(np.floor(k).astype(int), self.pix.shape[2] - 2)
        w = (k - i0)[..., None]
        path = (1 - w) * self.pix[frame, 0, i0] + w * self.pix[frame, 0, i0 + 1]
        on_tangent = (kind == KINDS.index("tangent")) & self.bend[frame]
        return np.where(on_tangent[..., None], self.tangent_pix[frame], path)


def _path_ahead(points: np.ndarray, pose: np.ndarray, ahead: float, step: float) -> np.ndarray:
    """Centre-line points every ``step`` units ahead of each car pose, shape (T, K, 2)."""
    seg = np.roll(points, -1, 0) - points
    length = np.linalg.norm(seg, axis=1)
    arc = np.concatenate([[0.0], np.cumsum(length)])
    lap = arc[-1]
    fwd = np.stack([-np.sin(pose[:, 2]), np.cos(pose[:, 2])], -1)
    # Nearest centre-line point among those running the way the car faces (a lap can pass
    # close to itself going the other way).
    dist = np.linalg.norm(points[None] - pose[:, None, :2], axis=-1)
    aligned = (seg[None] * fwd[:, None]).sum(-1) > 0
    nearest = np.where(aligned, dist, dist + 1e6).argmin(1)
    along = ((pose[:, :2] - points[nearest]) * seg[nearest]).sum(-1) / length[nearest]
    start = arc[nearest] + np.clip(along, 0.0, length[nearest])
    query = (start[:, None] + np.arange(0.0, ahead + step / 2, step)[None]) % lap
    closed = np.vstack([points, points[:1]])
    return np.stack([np.interp(query, arc, closed[:, 0]), np.interp(query, arc, closed[:, 1])], -1)


def _inside(camera: Camera, pix: np.ndarray, margin: float) -> np.ndarray:
    hud = getattr(camera, "hud_rows", 0)
    return (
        (pix[..., 0] >= margin)
        & (pix[..., 0] < camera.width - margin)
        & (pix[..., 1] >= margin)
        & (pix[..., 1] < camera.height - hud - margin)
    )
