"""The tracker clock → simulator clock line, fitted on the markers both logged (sync step 1)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gazedrive.errors import GazedriveError


@dataclass(frozen=True)
class ClockFit:
    offset: float  # sim = offset + scale * (tracker - tracker_ref)
    scale: float
    tracker_ref: float
    markers: tuple[str, ...]

    def to_sim(self, t: np.ndarray) -> np.ndarray:
        return self.offset + self.scale * (np.asarray(t, dtype=np.float64) - self.tracker_ref)

    @property
    def drift_ppm(self) -> float:
        return (self.scale - 1.0) * 1e6


def fit_clock(
    tracker_markers: dict[str, float],
    sim_markers: dict[str, float],
    where: str = "stream",
    max_drift_ppm: float = 20000.0,
) -> ClockFit:
    """Map tracker time to simulator time from the markers both clocks logged."""
    common = tuple(sorted(set(tracker_markers) & set(sim_markers)))
    if not common:
        raise GazedriveError(
            f"{where}: no sync marker in common (gaze stream has {sorted(tracker_markers)}, "
            f"episode has {sorted(sim_markers)}); the stream cannot be aligned to the frames"
        )
    tk = np.array([tracker_markers[m] for m in common], dtype=np.float64)
    sm = np.array([sim_markers[m] for m in common], dtype=np.float64)
    ref = float(tk.mean())
    if len(common) == 1 or np.ptp(tk) == 0:
        fit = ClockFit(float(sm.mean()), 1.0, ref, common)
    else:
        scale, offset = np.polyfit(tk - ref, sm, 1)
        fit = ClockFit(float(offset), float(scale), ref, common)
    if not (fit.scale > 0 and abs(fit.drift_ppm) <= max_drift_ppm):
        raise GazedriveError(
            f"{where}: markers {', '.join(common)} imply a clock drift of {fit.drift_ppm:.0f} ppm "
            f"(limit {max_drift_ppm:.0f}); they do not mark the same moments on both clocks"
        )
    return fit
