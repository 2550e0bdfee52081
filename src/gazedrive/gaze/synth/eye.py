"""The synthetic eye: where its fixations land on the road, and its path through the saccades.

The model and its sources are described in gazedrive.gaze.synth.episodes; the live env
(gazedrive.gaze.synth.online) draws from the same code, one frame at a time.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from gazedrive.gaze.synth.config import SynthGazeConfig
from gazedrive.gaze.synth.road import KINDS, RoadView
from gazedrive.sim.base import Camera


def road_view(
    table: pd.DataFrame, track: np.ndarray, camera: Camera, config: SynthGazeConfig
) -> RoadView:
    """The road geometry of an episode (or of one frame) as the model's settings see it."""
    return RoadView(
        table,
        track,
        camera,
        max_lookahead=config.max_lookahead,
        min_distance=config.min_distance,
        margin_px=config.margin_px,
        tangent_inset=config.tangent_inset,
        bend_deg=config.bend_deg,
    )


def draw_fixations(
    view: RoadView,
    frame_of,
    t0: float,
    t1: float,
    config: SynthGazeConfig,
    rng: np.random.Generator,
) -> pd.DataFrame:
    """Fixations and the saccades between them over [t0, t1] on the simulator clock.

    One row per fixation: ``start``, ``end`` (seconds; the saccade before a fixation is the
    gap since the previous one ended), ``kind`` (a code: an index into ``KINDS``) and
    ``distance`` (world units ahead). ``frame_of`` maps a time to a row of ``view``.
    """
    rows, t, prev_end = [], t0, None
    med = math.log(config.fixation_median_ms / 1e3)
    while t < t1:
        f = frame_of(t)
        u = rng.random()
        if u < config.p_guiding:
            tangent = view.bend[f] and rng.random() < config.p_tangent
            kind, headway = ("tangent" if tangent else "path"), config.headway_s
        elif u < config.p_guiding + config.p_near:
            kind, headway = "near", config.near_headway_s
        else:
            kind, headway = "far", config.far_headway_s
        # The distance is fixed when the fixation starts, clamped to the road visible then,
        # so the point stays put on the screen while the road ahead keeps its shape.
        distance = max(view.speed[f] * rng.uniform(*headway), config.min_distance)
        distance = min(distance, view.k_vis[f] * view.step)
        code = KINDS.index(kind)
        start_pix = view.target(code, distance, f)
        saccade = 0.0
        if prev_end is not None:
            amplitude = float(np.linalg.norm(start_pix - prev_end)) / config.px_per_degree
            saccade = (21.0 + 2.2 * amplitude) / 1e3
        duration = float(np.clip(math.exp(med + config.fixation_sigma * rng.normal()), 0.1, 1.0))
        start = t + saccade
        rows.append((start, start + duration, code, distance))
        prev_end = view.target(code, distance, frame_of(start + duration))
        t = start + duration
    return pd.DataFrame(rows, columns=["start", "end", "kind", "distance"])


def min_jerk(tau: np.ndarray) -> np.ndarray:
    """The minimum-jerk position profile: 0 at ``tau`` = 0, 1 at ``tau`` = 1."""
    return tau**3 * (10 - 15 * tau + 6 * tau**2)


def sample_positions(view: RoadView, events: pd.DataFrame, ts: np.ndarray, frame_of):
    start, end = events["start"].to_numpy(), events["end"].to_numpy()
    kind, distance = events["kind"].to_numpy(), events["distance"].to_numpy()
    j = np.clip(np.searchsorted(start, ts, side="right") - 1, 0, len(start) - 1)
    frames = frame_of(ts)
    fixating = (ts < end[j]) | (j == len(start) - 1) | (ts < start[0])
    pos = view.target(kind[j], distance[j], frames)
    # Saccade samples: minimum-jerk path from where fixation j ended to where j+1 begins.
    s = np.flatnonzero(~fixating)
    if len(s):
        a = view.target(kind[j[s]], distance[j[s]], frame_of(end[j[s]]))
        b = view.target(kind[j[s] + 1], distance[j[s] + 1], frame_of(start[j[s] + 1]))
        tau = (ts[s] - end[j[s]]) / np.maximum(start[j[s] + 1] - end[j[s]], 1e-9)
        pos[s] = a + min_jerk(np.clip(tau, 0, 1))[:, None] * (b - a)
    return pos
