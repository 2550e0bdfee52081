"""What a fusion study's ``--out`` must hold to be resumed: the same RUN_DIR and training
settings (``config.json``), and runs trained as it says (each run's own config.json)."""

from __future__ import annotations

import os
from pathlib import Path

from gazedrive.config import ResumeRule, check_resume
from gazedrive.errors import GazedriveError
from gazedrive.io import read_json
from gazedrive.models.run_info import CONFIG_FILE
from gazedrive.train.dagger_config import RESUME_FREE

# What every run of the study was trained with, beyond its variant and seed: a resumed study
# must keep these and its RUN_DIR. The rest may change: which rows and seeds the table has (a
# run it already has is reused as it is), the closed-loop sizes (each run's evaluation
# records its own and is redone when they differ) and the worker count. Named as what must
# match, not what may change, so a setting added or dropped later does not lock old studies.
TRAINING_SETTINGS = ("epochs", "batch_size", "speed_input", "precision")
# With --dagger every run is DAgger'd too, with the settings the study read from RUN_DIR: a
# study folder is one with DAgger or one without, and its DAgger runs all ran alike.
DAGGER_SETTINGS = ("dagger", "dagger_settings")
MUST_MATCH = ("root", *TRAINING_SETTINGS, *DAGGER_SETTINGS)
# What a study saved before a setting existed ran with (a driver's `--precision auto` was
# fp32 on every CPU then: drivers were not validated in bf16).
BEFORE = {"dagger": False, "dagger_settings": None, "precision": "fp32"}
# As `gazedrive study fusion` takes them (FusionStudyConfig's fields; this module is below it).
OPTION_NAMES = {
    "root": "RUN_DIR",
    "epochs": "--epochs",
    "batch_size": "--batch-size",
    "dagger": "--dagger",
    "dagger_settings": "the DAgger settings read from RUN_DIR",
    "precision": "the drivers' training precision",
}
STUDY_RESUME = ResumeRule("fusion study", must_match=MUST_MATCH, option_names=OPTION_NAMES)
# Each run the study kept must have been trained as the study trains.
TRAINED_RUN = ResumeRule(
    "fusion study",
    must_match=TRAINING_SETTINGS,
    option_names=OPTION_NAMES,
    refusal="trained with other settings than the study's",
)


def study_precision(out: Path, threads: int) -> str:
    """The precision every driver of the study at ``out`` trains in: the one it was started
    with, else what ``--precision auto`` gives a driver on this machine now, timed on the
    ``threads`` its runs train with. Decided once, so
    that a study resumed after an upgrade that changed auto's choice, or run on Ray nodes of
    other CPUs, does not train its later runs otherwise than its first."""
    from gazedrive.train.precision import resolve_precision

    path = out / "config.json"
    saved = read_json(path, "a fusion study's config") if path.is_file() else None
    if isinstance(saved, dict) and saved.get("study") == "fusion":
        return str(saved.get("precision", BEFORE["precision"]))
    return resolve_precision("driver", "auto", threads=threads)


def check_study_folder(out: Path, settings: dict) -> dict:
    """``out`` is new, empty, or a fusion study of the same RUN_DIR trained the same way;
    returns its saved settings ({} for a new one)."""
    path = out / "config.json"
    saved = read_json(path, "a fusion study's config") if path.is_file() else None
    if saved is None or saved.get("study") != "fusion":
        if out.is_dir() and any(out.iterdir()):
            raise GazedriveError(
                f"{out}: exists and is not a fusion study (no config.json with study "
                "'fusion'); choose another --out"
            )
        return {}
    # A study saved before its root was stored absolute holds the name it was given,
    # relative to the working directory (as train.config.absolute_paths reads such names).
    same_root = os.path.realpath(saved.get("root", "")) == os.path.realpath(settings["root"])
    before = {**BEFORE, **saved, "root": settings["root"] if same_root else saved.get("root")}
    if before["dagger"] != settings["dagger"]:  # DAgger on → off (or back): that one change says it
        before["dagger_settings"] = settings["dagger_settings"]
    now = dict(settings)
    # DAgger settings its runs resume with changed (which round's driver a run is: every
    # round is kept, and each run's evaluation is redone for another) are not the study's.
    before["dagger_settings"] = _fixed(before["dagger_settings"])
    now["dagger_settings"] = _fixed(now["dagger_settings"])
    check_resume(path, before, now, STUDY_RESUME)
    return saved


def _fixed(dagger_settings: dict | None) -> dict | None:
    if dagger_settings is None:
        return None
    return {k: v for k, v in dagger_settings.items() if k not in RESUME_FREE}


def check_trained_run(run: Path, settings: dict) -> None:
    """A run kept from an earlier sitting was trained as this study trains (a study resumed
    with other settings before they were checked may hold runs its config.json denies)."""
    path = run / CONFIG_FILE
    check_resume(path, read_json(path, "a run's config"), settings, TRAINED_RUN)
