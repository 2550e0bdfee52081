"""SyncConfig: the settings of the gaze → frame sync (gazedrive.gaze.sync.dataset), checked, and their
description."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from gazedrive.config import StageConfig

# A window reaches back in the stream; n_samples (int8) counts its samples, so 127 at most:
# 2 s at 60 Hz, far past any fixation. It also keeps the (frames × window) arrays small.
MAX_WINDOW = int(np.iinfo(np.int8).max)
MAX_AGE_S = 3600.0  # a reference an hour old is no longer "the gaze at this frame"
MAX_OUTLIER_RADIUS_FRAC = 2.0  # beyond the frame's diagonal (√2 widths) nothing is an outlier
MAX_DRIFT_PPM = 1e6  # a drift of 100 %: one clock running at twice the other's rate


@dataclass(frozen=True)
class SyncConfig(StageConfig):
    window: int = field(
        default=5,
        metadata={
            "help": "samples averaged per frame: the reference and the ones just before it",
            "range": (1, MAX_WINDOW),
        },
    )
    weight_decay: float = field(
        default=0.8,
        metadata={
            "help": "weight of the k-th sample back is decay**k (0.8: 1, .8, .64, ...)",
            "range": (0, 1),
            "open": "low",
        },
    )
    outlier_radius_frac: float = field(
        default=10 / 227,
        metadata={
            "help": "drop samples farther than this fraction of the frame width from the "
            "reference (the paper's 10 px of 227)",
            "metavar": "FRACTION",
            "range": (0, MAX_OUTLIER_RADIUS_FRAC),
            "open": "low",
        },
    )
    max_age_s: float = field(
        default=0.1,
        metadata={
            "help": "how old a frame's reference sample may be",
            "range": (0, MAX_AGE_S),
            "open": "low",
        },
    )
    drop_off_frame: bool = field(
        default=True, metadata={"help": "drop samples that fall outside the frame"}
    )
    max_drift_ppm: float = field(
        default=20000.0,
        metadata={
            "help": "largest clock drift the markers may imply, in ppm (2 %: catches "
            "mismatched markers, tolerates key jitter)",
            "range": (0, MAX_DRIFT_PPM),
            "open": "low",
        },
    )

    @property
    def weights(self) -> np.ndarray:
        return self.weight_decay ** np.arange(self.window, dtype=np.float64)


def weights_description(config: SyncConfig) -> str:
    return ", ".join(f"{w:.3g}" for w in config.weights) + (
        ""
        if math.isclose(config.weight_decay, 1.0)
        else f" (geometric, decay {config.weight_decay})"
    )
