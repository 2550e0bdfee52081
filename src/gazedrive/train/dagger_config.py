"""The settings of a DAgger run (:mod:`gazedrive.train.dagger`) and the track seeds they pick."""

from __future__ import annotations

from dataclasses import dataclass, field

from gazedrive.config import ResumeRule, StageConfig, option_names
from gazedrive.parallel import workers_field
from gazedrive.sim.env import ROAD_HALF_WIDTH

DAGGER_SEED_BASE = 500_000  # training tracks only: far from collect seeds and held-out 900000+
CURVE_SEED_BASE = 800_000  # validation tracks for the per-round curve (not the held-out ones)
# No car gets farther than this off the centre line: CarRacing's playfield is 2000/6 ≈ 333
# units from the centre each way, so a larger stop_off_road never ends a drive.
MAX_OFF_ROAD = 1000.0
# Which round's driver a DAgger run ends as. Ross et al. (2011) return the best policy on
# validation; the last round is not always it: a round's fine-tuning can undo the one
# before (seen on 1 of 5 seeds of the after-DAgger study: curve 929 → 541).
PICKS = ("best", "last")
# Rounds whose curve reward is within this of the best count as tied, and a tie goes to the
# later round (it has trained on more of its own states). The curve's 2 tracks tell a round
# that undid the one before (hundreds of points: 929 → 541) from the rest, not a lap driven
# a few seconds faster: in the study a round 3 points below the one before did better on the
# 100 held-out tracks (914.5 against 810.7), which is what set this margin (~5 % of a lap).
PICK_TOLERANCE = 50.0


@dataclass(frozen=True)
class DaggerConfig(StageConfig):
    rounds: int = field(
        default=3, metadata={"help": "DAgger rounds after round 0", "range": (1, 50)}
    )
    drives_per_round: int = field(
        default=6, metadata={"help": "fresh training tracks driven per round", "range": (1, 99)}
    )
    max_steps: int = field(
        default=1000, metadata={"help": "step limit of each drive", "positive": True}
    )
    beta0: float = field(
        default=0.5,
        metadata={
            "help": "β_i = beta0^i: per-step probability of executing the oracle's action",
            "range": (0, 1),
        },
    )
    epochs_per_round: int = field(
        default=1,
        metadata={"help": "fine-tuning epochs on the aggregated data per round", "positive": True},
    )
    stop_off_road: float = field(
        default=3 * ROAD_HALF_WIDTH,
        metadata={
            "help": "end a drive once the car is this far (world units) off the centre line",
            "range": (0, MAX_OFF_ROAD),
            "open": "low",
        },
    )
    curve_tracks: int = field(
        default=2,
        metadata={
            "help": "validation tracks (800000+) each round's driver drives alone (0: none)",
            "range": (0, 100),
        },
    )
    pick: str = field(
        default="best",
        metadata={
            "help": "whose driver the run is, of the rounds' (round 0 = the base run): best = "
            "the latest round whose mean reward on the validation tracks of the per-round curve "
            f"is within {PICK_TOLERANCE:g} of the best round's (with --curve-tracks 0: the "
            "last), last = the last round's",
            "choices": PICKS,
        },
    )
    workers: int = workers_field("simulator processes (the drives do not depend on it)")
    seed: int = field(
        default=0,
        metadata={
            "help": "which DAgger tracks: 500000 + seed·10000 + round·100 + drive",
            "range": (0, 39),
        },
    )

    def beta(self, round_: int) -> float:
        return self.beta0**round_

    def track_seed(self, round_: int, drive: int) -> int:
        return DAGGER_SEED_BASE + self.seed * 10_000 + round_ * 100 + drive

    def picked_round(self, rounds: list[dict]) -> int:
        """The round whose driver the run is, of the completed ``rounds`` (dagger.json's)."""
        last = rounds[-1]["round"]
        if self.pick == "last" or any(r.get("curve") is None for r in rounds):
            return last
        best = max(r["curve"]["reward"] for r in rounds)
        tied = [r["round"] for r in rounds if r["curve"]["reward"] >= best - PICK_TOLERANCE]
        return int(max(tied))


# A reproduction scale's field (reproduce/scales.py) → the DaggerConfig field it sets: the
# one mapping the reproduction, the fusion study (from a reproduce.json) and the benchmarks use.
SCALE_FIELDS = {
    "dagger_rounds": "rounds",
    "dagger_drives": "drives_per_round",
    "dagger_steps": "max_steps",
    "dagger_epochs": "epochs_per_round",
    "dagger_curve_tracks": "curve_tracks",
}
# Settings a DAgger folder resumes with changed: the drives do not depend on the worker
# count, and every round's run is kept, so another pick only copies another round's.
RESUME_FREE = frozenset({"workers", "pick"})
# A DAgger folder resumes with those changed and nothing else; one saved before a setting
# existed ran with its default (pick: only the last round's run was the folder's, which
# its dagger.json's missing "picked" records).
DAGGER_RESUME = ResumeRule(
    "DAgger", ignored=RESUME_FREE, missing="default", option_names=option_names(DaggerConfig)
)
