"""The sizes of a reproduction: `test` (seconds, for CI), `quick` (minutes), `default`, `paper`.

`paper` uses the paper's sizes where it gives them: about 28,000 saliency frames (frames with
gaze plus central-bias crops) and RoadSal's batch of 300. The paper gives no epochs, driver
hyper-parameters or seed counts; ours are in the table and in `gazedrive train --help`.
Its epochs are chosen for the data size, not copied from anywhere: with Keras decay 0.005 per
iteration, RoadSal's learning rate is down to a fifth after 10 epochs of ~80 batches, and 30
epochs would add about half again the total step size for three times the time; the drivers
get 5 epochs of ~400 batches (8× the default scale's iterations). 3 seeds are the fewest for
which the report calls a difference; `paper` took 1 h 26 min on 2 CPU cores (BENCHMARKS.md)
before SalFCN and the driving section joined it (several hours with them).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from gazedrive.config import StageConfig
from gazedrive.machine import usable_cores
from gazedrive.train.dagger_config import SCALE_FIELDS

DRIVING_MODELS = ("model1", "model2", "model3")  # the Table 1 drivers a driving section takes


def driving_models(models: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """``models`` as a driving section's tuple (each once, in order), or a ValueError."""
    models = tuple(dict.fromkeys(models))
    if not models or any(m not in DRIVING_MODELS for m in models):
        raise ValueError(
            f"driving models must be some of {', '.join(DRIVING_MODELS)}, got "
            f"{', '.join(models) or 'none'}"
        )
    return models


@dataclass(frozen=True)
class Scale(StageConfig):
    name: str
    # Every fifth is a held-out test track: a reproduction needs one at least.
    episodes: int = field(metadata={"range": (5, None)})
    max_steps: int
    noise: float  # steering perturbation while recording, for recoveries
    seeds: int = field(metadata={"positive": True})  # training seeds per model
    roadsal_epochs: int
    roadsal_batch: int
    driver_epochs: int
    driver_batch: int
    net1_epochs: int
    closed_loop_tracks: int
    closed_loop_steps: int
    camera: str = "hood"  # the paper's front-facing view; --camera top for CarRacing's own
    # The expert that drives the collection and labels DAgger (gazedrive.sim.oracles): the
    # racing oracle since 2026-12-20; --oracle pursuit continues a reproduction made before.
    oracle: str = "racing"
    # Simulator processes (collect, DAgger's drives, the closed loop): a speed setting only,
    # hashed into no stage (the drives and episodes do not depend on it), so a run resumed
    # with another count redoes nothing. Default: the cores this process may use.
    workers: int = field(default_factory=usable_cores, metadata={"positive": True})
    # SalFCN (beyond the paper: the saliency model that beats the mean map) for the first
    # this many seeds; its saliency scores need no interval, and the fusion study falls back
    # on seed 0's. None: every seed.
    salfcn_seeds: int | None = None
    # The driving section (beyond the paper): drivers given the speed, then DAgger rounds.
    driving_seeds: int = 0  # seeds of it (0: no driving section)
    driving_models: tuple[str, ...] = DRIVING_MODELS
    dagger_rounds: int = 3
    dagger_drives: int = 8  # tracks driven per round
    dagger_epochs: int = 2  # fine-tuning epochs per round
    dagger_steps: int = 1000
    dagger_curve_tracks: int = 2  # validation tracks driven after every round (the curve)
    driving_tracks: int = 20  # held-out tracks for the driving section (and the oracle)

    def dagger_settings(self) -> dict[str, int]:
        """This scale's DAgger as DaggerConfig's fields (less the run's seed and workers)."""
        return {option: getattr(self, name) for name, option in SCALE_FIELDS.items()}

    def __post_init__(self) -> None:
        object.__setattr__(self, "driving_models", driving_models(self.driving_models))
        if not 0 <= self.driving_seeds <= self.seeds:
            raise ValueError("driving_seeds must be between 0 and seeds")
        if self.salfcn_seeds is not None and not 0 <= self.salfcn_seeds <= self.seeds:
            raise ValueError("salfcn_seeds must be between 0 and seeds")


SCALES = {
    "test": Scale(
        "test",
        episodes=5,
        max_steps=60,
        noise=0.2,
        seeds=1,
        roadsal_epochs=1,
        roadsal_batch=32,
        driver_epochs=1,
        driver_batch=32,
        net1_epochs=1,
        closed_loop_tracks=1,
        closed_loop_steps=40,
        salfcn_seeds=1,
        driving_seeds=1,
        driving_models=("model1",),
        dagger_rounds=1,
        dagger_drives=1,
        dagger_epochs=1,
        dagger_steps=40,
        dagger_curve_tracks=1,
        driving_tracks=1,
    ),
    "quick": Scale(
        "quick",
        episodes=10,
        max_steps=400,
        noise=0.2,
        seeds=2,
        roadsal_epochs=4,
        roadsal_batch=100,
        driver_epochs=4,
        driver_batch=64,
        net1_epochs=2,
        closed_loop_tracks=2,
        closed_loop_steps=400,
        salfcn_seeds=1,
        driving_seeds=1,
        driving_models=("model1",),
        dagger_rounds=2,
        dagger_drives=4,
        dagger_epochs=1,
        dagger_steps=400,
        driving_tracks=4,
    ),
    # Sized for 15 minutes on 2 quiet CPU cores (BENCHMARKS.md: 874–1039 s): 3 seeds,
    # the fewest for which the report calls a difference; SalFCN and the driving section
    # (Model1 given the speed, then DAgger) on seed 0. The attention drivers' driving
    # section costs about 8 more minutes (Model2 runs RoadSal on every closed-loop frame) and
    # at one seed cannot rank them: `--driving-models model1,model2,model3` adds it, and
    # `paper` runs it over 3 seeds. RoadSal's batch is 100, not the paper's 300: with
    # ~6,000 training maps, batch 300 gives too few SGD steps to learn.
    "default": Scale(
        "default",
        episodes=10,
        max_steps=1000,
        noise=0.2,
        seeds=3,
        roadsal_epochs=3,
        roadsal_batch=100,
        driver_epochs=3,
        driver_batch=64,
        net1_epochs=2,
        closed_loop_tracks=3,
        closed_loop_steps=1000,
        salfcn_seeds=1,
        driving_seeds=1,
        driving_models=("model1",),
        dagger_rounds=3,
        dagger_drives=6,
        dagger_epochs=1,
    ),
    "paper": Scale(
        "paper",
        episodes=40,
        max_steps=1000,
        noise=0.2,
        seeds=3,
        roadsal_epochs=10,
        roadsal_batch=300,
        driver_epochs=5,
        driver_batch=64,
        net1_epochs=3,
        closed_loop_tracks=10,
        closed_loop_steps=1000,
        driving_seeds=3,
        dagger_rounds=4,
        dagger_drives=8,
        dagger_epochs=1,
        dagger_curve_tracks=4,
    ),
}


# The closed-loop sizes a scale gives `gazedrive evaluate` (its EvaluateConfig fields).
EVALUATE_FIELDS = ("closed_loop_tracks", "driving_tracks", "closed_loop_steps")


def evaluation_sizes(scale: dict) -> dict[str, int]:
    """The EvaluateConfig values of a scale (``Scale.to_dict()``, as in reproduce.json)."""
    return {k: int(scale[k]) for k in EVALUATE_FIELDS if k in scale}
