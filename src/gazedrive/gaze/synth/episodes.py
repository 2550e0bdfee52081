"""Synthetic driver gaze: what an eye tracker would have recorded while a person watched a drive.

No eye tracker at hand is where every user starts. This model reads an episode's recorded
car pose and track centre line and writes the raw stream a Tobii-class tracker would have
produced, through the same :func:`gazedrive.gaze.stream.write_stream` as a real recording,
so sync, maps and training are exercised exactly as with a human. Parameters and sources:

Where the eyes go (chosen per fixation):
- Guiding fixations on the future path, ``headway_s`` = 1–2 s ahead (Land 2006, "Eye
  movements and the control of actions in everyday life", Prog. Retin. Eye Res.; Lappi 2014, "Future path and tangent point models in the
  visual control of locomotion in curve driving", J. Vision): probability ``p_guiding``.
- On bends, a guiding fixation goes to the tangent point with probability ``p_tangent``
  (Land & Lee 1994, "Where we look when we steer", Nature): the point of the inner road
  edge where the line of sight is tangent to it, i.e. the inner-edge point of largest
  bearing towards the turn. We aim ``tangent_inset`` units inside the edge (a modelling
  choice: measured TP fixations scatter around the TP, and on a 96-px top-down frame the
  edge itself is one anti-aliased pixel wide).
- Glances at the near road, ``near_headway_s`` ≈ 0.3–0.6 s ahead (Land & Horwood 1995,
  "Which parts of the road guide steering?", Nature): probability ``p_near``.
- Longer look-aheads towards the far point (Salvucci & Gray 2004, "A two-point visual
  control model of steering", Perception), ``far_headway_s`` = 2.5–4 s: the remainder.
- A point ahead is never nearer than ``min_distance`` units (the car sprite is there) and
  never beyond the last point of the path still ``margin_px`` = 8 px inside the picture: a
  viewer can only look at what the screen shows (and, our assumption, rarely fixates its
  outermost tenth). In CarRacing's top-down view only ~37 units of road ahead are visible,
  so at racing speed the 1–2 s headway is clamped to the visible end of the road; a hood
  camera (same ``project`` signature) gets the full headway. The distance is fixed when a
  fixation starts, so the point stays put on the screen while the road keeps its shape.

How the eyes move:
- Fixations last a log-normal time, median ``fixation_median_ms`` = 280 ms, shape
  ``fixation_sigma`` = 0.35, clipped to 100–1000 ms: the bulk falls in 200–400 ms (mean
  fixation ~330 ms in scene perception, Rayner 1998, Psychol. Bull.; fixations of a few
  hundred ms on driving scenes, Chapman & Underwood 1998, Perception). During a fixation the eye stays on its road point
  (the point at a fixed distance ahead, re-projected every frame, so it follows the road).
- Saccades between fixations take 21 + 2.2·A ms for an amplitude of A degrees (the saccadic
  main sequence, Carpenter 1988, "Movements of the Eyes"; Baloh et al. 1975) with a
  minimum-jerk position profile; the tracker records them as valid samples.
- Blinks: a Poisson process of ``blink_rate_per_min`` = 12 per minute (spontaneous rate
  ~17/min at rest, lower under visual load: Bentivoglio et al. 1997; Stern, Boyer &
  Schroeder 1994), each log-normal with median ``blink_median_ms`` = 150 ms (blink
  durations of 100–400 ms, Caffier, Erdmann & Ullsperger 2003). Samples inside a blink are
  written invalid, as a tracker does.

What the tracker adds (Tobii Pro X2-60 product specification: 60 Hz, accuracy 0.4°,
precision 0.34° RMS sample-to-sample, both under ideal conditions):
- ``rate_hz`` = 60 sampling with ``jitter_ms`` = 0.5 ms Gaussian timing jitter.
- A per-episode systematic offset of ``accuracy_deg`` = 0.4° in a random direction
  (calibration error) plus white noise whose RMS sample-to-sample distance is
  ``precision_deg`` (per-axis std = precision / 2 for white noise).
- ``px_per_degree`` = 5.1 frame pixels per degree: the 96-px frame shown 768 px wide (8×)
  on a 1920-px, 53-cm-wide monitor viewed from 65 cm (1° = 1.13 cm = 41 screen px = 5.1
  frame px). Change it for another display.
- Its own clock: tracker time = offset + (1 + drift)·sim time, offset drawn from
  ``clock_offset_range_s``, drift uniform within ±``drift_ppm`` (quartz clocks: tens of
  ppm). The "start" and "end" markers (sim times from the episode's ``sync_markers``) are
  logged on the tracker clock with ``marker_jitter_ms`` key-logging jitter, and recording
  runs ``lead_s`` before the start and ``tail_s`` after the end.

Everything is drawn from ``numpy.random.default_rng([seed, episode])``: same seed, same stream.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from gazedrive import constants
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.gaze.stream import (
    GazeStream,
    refuse_existing,
    refuse_mixed_sources,
    stream_path,
    write_stream,
)
from gazedrive.gaze.synth.config import SynthGazeConfig
from gazedrive.gaze.synth.eye import draw_fixations, min_jerk, road_view, sample_positions
from gazedrive.gaze.synth.road import KINDS
from gazedrive.sim.base import Camera
from gazedrive.sim.cameras import camera_for

__all__ = [
    "SynthGazeConfig",
    "draw_fixations",
    "min_jerk",
    "road_view",
    "synth_dataset",
    "synthesize",
]


def synthesize(
    table: pd.DataFrame,
    track: np.ndarray,
    meta: dict,
    camera: Camera,
    config: SynthGazeConfig,
    episode: int = 0,
) -> tuple[GazeStream, pd.DataFrame]:
    """The raw stream for one episode and the fixation events behind it (sim clock)."""
    markers = meta.get("sync_markers") or {}
    if "start" not in markers or "end" not in markers:
        raise GazedriveError(f"episode {episode}: metadata has no sync_markers start/end")
    rng = np.random.default_rng([config.seed, episode])
    view = road_view(table, track, camera, config)
    times = table[constants.TIMESTAMP].to_numpy(np.float64)

    def frame_of(t):
        return np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 1)

    t0, t1 = markers["start"] - config.lead_s, markers["end"] + config.tail_s
    events = draw_fixations(view, frame_of, t0, t1, config, rng)
    n = math.floor((t1 - t0) * config.rate_hz) + 1
    jitter = np.clip(
        rng.normal(0, config.jitter_ms / 1e3, n), -0.2 / config.rate_hz, 0.2 / config.rate_hz
    )
    ts = t0 + np.arange(n) / config.rate_hz + jitter
    gaze = sample_positions(view, events, ts, frame_of)
    # Tracker error: a calibration offset for the session plus white sample noise.
    ppd = config.px_per_degree
    angle = rng.uniform(0, 2 * math.pi)
    offset = config.accuracy_deg * ppd * np.array([math.cos(angle), math.sin(angle)])
    gaze = gaze + offset + rng.normal(0, config.precision_deg / 2 * ppd, gaze.shape)
    valid = ~_blinks(ts, t0, t1, config, rng)
    clock_offset = rng.uniform(*config.clock_offset_range_s)
    drift = rng.uniform(-config.drift_ppm, config.drift_ppm) * 1e-6

    def tracker_clock(t):
        return clock_offset + (1.0 + drift) * np.asarray(t)

    tracker_markers = {
        name: float(tracker_clock(value) + rng.normal(0, config.marker_jitter_ms / 1e3))
        for name, value in markers.items()
    }
    stream = GazeStream(
        t=tracker_clock(ts),
        x=gaze[:, 0],
        y=gaze[:, 1],
        valid=valid,
        source="synthetic",
        rate_hz=config.rate_hz,
        markers=tracker_markers,
        extra={"config": config.to_dict(), "clock_offset_s": clock_offset, "drift": drift},
    )
    events["kind"] = [KINDS[k] for k in events["kind"]]
    return stream, events


def _blinks(ts: np.ndarray, t0: float, t1: float, config: SynthGazeConfig, rng) -> np.ndarray:
    count = rng.poisson(config.blink_rate_per_min / 60.0 * (t1 - t0))
    onsets = np.sort(rng.uniform(t0, t1, count))
    durations = np.exp(math.log(config.blink_median_ms / 1e3) + 0.3 * rng.normal(size=count))
    durations = np.clip(durations, 0.08, 0.4)
    if count == 0:
        return np.zeros(len(ts), dtype=bool)
    i = np.searchsorted(onsets, ts, side="right") - 1
    return (i >= 0) & (ts < onsets[np.maximum(i, 0)] + durations[np.maximum(i, 0)])


def synth_dataset(
    root: str | Path,
    config: SynthGazeConfig,
    episodes: list[int] | None = None,
    camera: Camera | None = None,
    overwrite: bool = False,
    progress: bool = True,
) -> list[Path]:
    """Write a synthetic stream for each episode of a dataset (all of them by default).

    Every stream is built before the first is written: an episode that cannot be read stops
    the run with nothing written, so a rerun after the repair needs no --overwrite."""
    reader = DatasetReader(root)
    # An episode named twice is synthesised once (same seed, same stream): in the order given.
    chosen = reader.episode_indices() if episodes is None else list(dict.fromkeys(episodes))
    missing = sorted(set(chosen) - set(reader.episode_indices()))
    if missing:
        raise GazedriveError(
            f"{root}: no episode(s) {', '.join(map(str, missing))} in this dataset"
        )
    if not chosen:
        raise GazedriveError(f"{root}: the dataset has no episodes; run gazedrive collect first")
    refuse_existing(root, chosen, overwrite)
    refuse_mixed_sources(root, chosen, config)
    camera = camera or camera_for(reader.dataset_info)
    streams: dict[int, GazeStream] = {}
    for i in tqdm(chosen, desc="gaze synth", unit="ep", disable=not progress):
        streams[i], _ = synthesize(
            reader.load_table(i),
            reader.load_track(i),
            reader.load_meta(i),
            camera,
            config,
            episode=i,
        )
        streams[i].check(str(stream_path(root, i)))  # write_stream's check, before any write
    written = [write_stream(root, i, stream) for i, stream in streams.items()]
    config.save(Path(root) / constants.GAZE_DIR / "config.json")
    return written
