"""The DAgger settings a fusion study with ``--dagger`` gives every run: the reproduction's own.

The study compares fusions after DAgger as the reproduction's driving section runs it, so it
takes the driving section's settings rather than options of its own, from the first of

1. ``RUN_DIR/runs/seed_0/model1_dagger/dagger.json``: the reproduction's own DAgger run (its
   ``config``, as :func:`gazedrive.train.dagger.dagger` wrote it);
2. ``RUN_DIR/reproduce.json``: the scale the reproduction recorded (``Scale.to_dict()``,
   whose ``dagger_*`` fields ``reproduce/pipeline.py::_dagger`` turns into a DaggerConfig);
3. :class:`gazedrive.train.dagger_config.DaggerConfig`'s defaults (a folder assembled by
   hand).

The seed (which DAgger tracks) is each run's training seed, so the variants of one seed
drive the same DAgger tracks (paired), and the worker count is the study's (the drives do
not depend on it): neither is a setting of the study.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from gazedrive.errors import GazedriveError
from gazedrive.io import read_json
from gazedrive.train.dagger_config import SCALE_FIELDS, DaggerConfig

DAGGER_RUN = Path("runs") / "seed_0" / "model1_dagger" / "dagger.json"
REPRODUCE_FILE = "reproduce.json"
# The settings a study records and keeps: every DaggerConfig field but these two.
PER_RUN = ("seed", "workers")
# DaggerConfig's seed range: the study's training seed s drives tracks 500000 + s·10000 + ...
MAX_SEEDS = DaggerConfig.__dataclass_fields__["seed"].metadata["range"][1] + 1


@dataclass(frozen=True)
class StudyDagger:
    settings: dict  # DaggerConfig's fields less seed and workers
    source: str  # where they were read from, for the table's caption

    def config(self, seed: int, workers: int) -> DaggerConfig:
        """The DAgger run of the training run of ``seed``."""
        return DaggerConfig(**self.settings, seed=seed, workers=workers)


def study_dagger(root: Path) -> StudyDagger:
    """The reproduction ``root``'s DAgger settings (see the module's docstring for the order)."""
    run = root / DAGGER_RUN
    if run.is_file():
        config = read_json(run, "the reproduction's DAgger run").get("config")
        if not isinstance(config, dict):
            raise GazedriveError(f"{run}: field 'config' is missing; expected DAgger's settings")
        given = {k: v for k, v in config.items() if k not in PER_RUN}
        return StudyDagger(_settings(given, run), str(run))
    record = root / REPRODUCE_FILE
    if record.is_file():
        scale = read_json(record, "the reproduction settings").get("scale")
        if not isinstance(scale, dict):
            raise GazedriveError(
                f"{record}: field 'scale' is missing; expected the scale's settings"
            )
        given = {field: scale[key] for key, field in SCALE_FIELDS.items() if key in scale}
        name = scale.get("name", "?")
        return StudyDagger(_settings(given, record), f"{record} (scale {name})")
    return StudyDagger(_settings({}, root), "DaggerConfig's defaults (RUN_DIR records none)")


def _settings(given: dict, source: Path) -> dict:
    """``given`` completed with DaggerConfig's defaults and checked by it, less seed and
    workers; a one-line error naming ``source`` for a value DaggerConfig refuses."""
    config = DaggerConfig.from_dict(given, source=str(source))
    return {k: v for k, v in config.to_dict().items() if k not in PER_RUN}
