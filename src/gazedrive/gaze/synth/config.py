"""SynthGazeConfig: the synthetic gaze model's parameters (sourced in gazedrive.gaze.synth.episodes)."""

from __future__ import annotations

from dataclasses import dataclass, field

from gazedrive.config import StageConfig

# What the model is meant for: a tracker sampling at 1 Hz to 2 kHz (EyeLink's top rate), and
# a frame between 0.1 and 1000 px per degree (a 96-px frame spans 960° to 0.1° of view).
RATE_RANGE_HZ = (1.0, 2000.0)
PX_PER_DEGREE_RANGE = (0.1, 1000.0)


@dataclass(frozen=True)
class SynthGazeConfig(StageConfig):
    seed: int = field(default=0, metadata={"help": "seed of the model", "range": (0, None)})
    rate_hz: float = field(
        default=60.0,
        metadata={"help": "sampling rate in Hz", "flag": "--rate", "range": RATE_RANGE_HZ},
    )
    jitter_ms: float = 0.5
    px_per_degree: float = field(
        default=5.1,
        metadata={
            "help": "frame pixels per degree of visual angle; 5.1 is a 96-px frame shown 768 "
            "px wide on a 53-cm 1920-px screen at 65 cm",
            "range": PX_PER_DEGREE_RANGE,
        },
    )
    accuracy_deg: float = 0.4
    precision_deg: float = 0.34
    fixation_median_ms: float = field(default=280.0, metadata={"positive": True})
    fixation_sigma: float = 0.35
    # Probabilities of a fixation's kind (the rest are look-aheads) and of a bend's tangent.
    p_guiding: float = field(default=0.75, metadata={"range": (0, 1)})
    p_near: float = field(default=0.10, metadata={"range": (0, 1)})
    p_tangent: float = field(default=0.6, metadata={"range": (0, 1)})
    headway_s: tuple = (1.0, 2.0)
    near_headway_s: tuple = (0.3, 0.6)
    far_headway_s: tuple = (2.5, 4.0)
    min_distance: float = 8.0
    tangent_inset: float = 2.5
    bend_deg: float = 15.0  # heading change of the visible road that makes it a bend
    margin_px: float = 8.0
    max_lookahead: float = field(default=120.0, metadata={"positive": True})
    blink_rate_per_min: float = 12.0
    blink_median_ms: float = field(default=150.0, metadata={"positive": True})
    clock_offset_range_s: tuple = (100.0, 5000.0)
    drift_ppm: float = 40.0
    marker_jitter_ms: float = 2.0
    lead_s: float = 0.5
    tail_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("headway_s", "near_headway_s", "far_headway_s", "clock_offset_range_s"):
            pair = tuple(float(v) for v in getattr(self, name))
            if len(pair) != 2 or pair[0] > pair[1]:
                raise ValueError(f"{name} must be (low, high) with low ≤ high, got {pair}")
            object.__setattr__(self, name, pair)
        if self.p_guiding + self.p_near > 1:
            raise ValueError("p_guiding + p_near must not exceed 1 (the rest are look-aheads)")
        if self.jitter_ms * 1e-3 * self.rate_hz > 0.2:
            raise ValueError(
                f"jitter_ms {self.jitter_ms:g} must stay below a fifth of the sampling interval "
                f"(at most {0.2 / (self.jitter_ms * 1e-3):g} Hz with this jitter)"
            )
