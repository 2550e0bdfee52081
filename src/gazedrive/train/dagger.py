"""DAgger with the oracle as expert (Ross, Gordon and Bagnell 2011).

Plain behavioral cloning trains on the oracle's own states only; its driver never sees the
states its own mistakes lead to, and small errors compound. Each DAgger round

1. drives the current driver on fresh *training* track seeds (never the held-out ones),
   with the mixture policy of the paper: per step, the oracle's action is executed with
   probability β_i, the driver's otherwise;
2. records every visited frame with the oracle's clean action for that true state as the
   label (the oracle is a path follower on the car's pose, so it can label any state);
3. appends those drives to the run's dataset as ordinary episodes (``source: "dagger"``,
   ``round``, ``beta`` in episodes.parquet; split ``train``);
4. fine-tunes the driver on the whole aggregated dataset from the previous round's weights.

β schedule: β_i = β0^i (β0 = 0.5: 0.5, 0.25, 0.125, ...). Round 1 keeps the car near the
oracle's line half the time, so its drives stay on states the next policy will meet
instead of the far-off grass an untrained-for recovery ends on; later rounds give the driver
the wheel. Drives that leave the road by more than ``stop_off_road`` end early: frames of a
car stranded in the grass teach nothing about driving the lap.

Attention drivers (Model2/3) work unchanged: their RoadSal or Net1 is frozen and computes
its map from the frames, so DAgger needs no new gaze.

Drivers that train on the dataset's true gaze maps (``input: gaze``: the training-only
fusions coverage-loss, gaze-dropout and gaze-reg, and the perfect-gaze bound) need a map for
every frame they train on, DAgger's drives included (:mod:`gazedrive.train.dagger_gaze`).
Each drive's gaze is the synthetic driver's, made *offline* from the recorded true states:
``synthesize`` on the drive's table, track and metadata with the base dataset's own
``gaze/config.json`` and the episode's index as seed, then synced and mapped into the sync
and salmaps folders the base run trained with, with their saved settings. That is exactly
the eye model, tracker noise, blinks, clock and sync window that made the base dataset's
maps, so a DAgger frame's map is the same kind of map as a dataset frame's. The env's
online ``info["gaze"]`` (which a perfect-gaze driver's policy drives with) is the eye
alone, without the tracker and sync that every training map went through; training on it
would give DAgger's frames cleaner maps than the rest. A dataset whose gaze is a person's
(mouse, Tobii, OGAMA, EyeLink) is refused before anything is written: nobody watched
DAgger's drives, so its episodes would have no maps.

Folder ``OUT``::

    OUT/data/                    the aggregated dataset: the base dataset's episodes (hard
                                 links, nothing copied) + every round's drives; for a
                                 gaze-map driver also gaze/, its sync/<hash>/ and
                                 salmaps/<hash>/ (links + every drive's gaze)
    OUT/rounds/round_NN/         the training run of round NN (round_00 is the base run's copy)
    OUT/dagger.json              config, and one entry per completed round (the commit point)
    OUT/config.json, weights...  the picked round's run (OUT is a driver run folder): by
                                 default the best of the per-round curve on the validation
                                 tracks 800000+ (``--pick last``: the last round's), as
                                 Ross et al. return the best policy on validation data

A killed run resumes from its last completed round: a half-done round's episodes are
deleted and the round is driven again (its drives are deterministic).
"""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path
from typing import Any

from gazedrive import constants
from gazedrive.config import check_resume
from gazedrive.data.folders import episode_name
from gazedrive.data.info import DatasetInfo
from gazedrive.data.reader import DatasetReader
from gazedrive.data.writer import rebuild_index
from gazedrive.errors import GazedriveError
from gazedrive.io import atomic_write, read_json, write_json
from gazedrive.models.io import ATTENTION_FILE, WEIGHTS_FILE
from gazedrive.models.run_info import CONFIG_FILE, RunInfo
from gazedrive.parallel import require_ray
from gazedrive.sim.lockstep import DriveSpec, run_groups, summarise
from gazedrive.sim.oracles import dataset_oracle
from gazedrive.train.dagger_config import CURVE_SEED_BASE, DAGGER_RESUME, DaggerConfig
from gazedrive.train.dagger_gaze import (
    GazeFolders,
    add_gaze,
    check_gaze,
    gaze_files,
    link_file,
    link_gaze,
)
from gazedrive.train.policy import policy_for

EPISODE_BASE = 100_000  # DAgger episodes are numbered from here, round·1000 + drive
RUN_FILES = (CONFIG_FILE, WEIGHTS_FILE, ATTENTION_FILE, "metrics.jsonl")


def link_dataset(source: Path, target: Path) -> None:
    """``target`` holds every episode of ``source`` as hard links (copies across devices)."""
    for sub in (constants.META_DIR, constants.DATA_DIR, constants.FRAMES_DIR):
        (target / sub).mkdir(parents=True, exist_ok=True)
    info = source / constants.META_DIR / constants.INFO_FILE
    atomic_write(
        target / constants.META_DIR / constants.INFO_FILE, lambda tmp: shutil.copy2(info, tmp)
    )
    for sub in (constants.DATA_DIR, constants.FRAMES_DIR):
        for path in (source / sub).glob("ep_*"):
            link_file(path, target / sub / path.name)
    rebuild_index(target)


def round_episodes(config: DaggerConfig, round_: int) -> list[int]:
    return [EPISODE_BASE + round_ * 1000 + j for j in range(config.drives_per_round)]


def drop_episodes(data: Path, indices: list[int]) -> None:
    """Remove a half-done round's episodes and the gaze derived from them.

    The data file goes first: it is the episode's commit point (the drive writes frames,
    then it), so once it is gone the episode is not in the dataset whatever a kill leaves.
    Then the frames, then what ``add_gaze`` made from the episode, in the order it made it
    (stream, synced gaze, maps). A dropped episode's clock.json entry stays: the round drives
    the same episode again, and its sync replaces the entry."""
    for i in indices:
        (data / constants.DATA_DIR / f"{episode_name(i)}.parquet").unlink(missing_ok=True)
        (data / constants.FRAMES_DIR / f"{episode_name(i)}.npz").unlink(missing_ok=True)
        for path in gaze_files(data, i):
            path.unlink(missing_ok=True)


def dagger(
    base_run: str | Path,
    out: str | Path,
    config: DaggerConfig | None = None,
    progress: bool = True,
    ray: str | None = None,
) -> dict[str, Any]:
    """Run (or resume) DAgger from the trained driver ``base_run``; returns dagger.json.
    ``ray`` (auto, an address or local) drives the rollouts on a Ray cluster instead of
    ``config.workers`` processes; it is not a setting of the run (a resume may change it)."""
    config = config or DaggerConfig()
    if ray is not None:
        require_ray()
    base_run, out = Path(base_run), Path(out)
    base = RunInfo.read(base_run)
    if base.task != "driver":
        raise GazedriveError(
            f"{base_run / CONFIG_FILE}: task is {base.task!r}; DAgger needs a trained driver "
            "run (task 'driver': gazedrive train driver)"
        )
    if not (base_run / WEIGHTS_FILE).is_file():
        raise GazedriveError(
            f"{base_run}: no {WEIGHTS_FILE}; DAgger needs a trained driver run (train it first)"
        )
    if not (Path(base.data) / constants.META_DIR).is_dir():  # before anything is written to out
        raise GazedriveError(
            f"{base_run / CONFIG_FILE}: field 'data' is {base.data!r}, not a dataset folder from "
            f"here (a run saved before folders were stored absolute names it relative to the "
            "folder it was trained from: run dagger from there)"
        )
    # Also before anything is written to out (a retry is refused for the same reason): a
    # gaze-map driver's dataset must hold the synthetic model's gaze only.
    gaze = check_gaze(base_run, base)
    state_path = out / "dagger.json"
    state = read_json(state_path, "DAgger progress") if state_path.is_file() else None
    if state is None and out.is_dir() and any(out.iterdir()):
        raise GazedriveError(
            f"{out}: exists and is not a DAgger run (no dagger.json); choose another --out"
        )
    if state is not None:
        _check_base(state_path, state, base_run)
        check_resume(state_path, state["config"], config.to_dict(), DAGGER_RESUME)
    if state is None:
        # dagger.json before anything else: it marks OUT as this DAgger run, so a run killed
        # during round 0 (the base run's copy and curve) resumes instead of being refused.
        out.mkdir(parents=True, exist_ok=True)
        state = {"config": config.to_dict(), "base_run": str(base_run.absolute()), "rounds": []}
        write_json(state_path, state)
    if not state["rounds"]:
        state["rounds"].append(_start(base_run, out, base, config, gaze, progress, ray))
        write_json(state_path, state)
    for round_ in range(len(state["rounds"]), config.rounds + 1):
        state["rounds"].append(_round(out, base, config, gaze, round_, progress, ray))
        write_json(state_path, state)  # the round's commit point
    # The run is the picked round's driver: its files first, then dagger.json says whose
    # they are (a kill between the two leaves "picked" naming the old ones: copied again).
    picked = config.picked_round(state["rounds"])
    _copy_run(out / "rounds" / f"round_{picked:02d}", out)
    state["picked"] = picked
    write_json(state_path, state)
    return state


def picked_round(state: dict) -> int:
    """Whose files a DAgger folder holds, by its dagger.json: the round it picked (one
    written before DAgger picked: the last round)."""
    return int(state.get("picked", state["rounds"][-1]["round"]))


def _check_base(path: Path, state: dict, base_run: Path) -> None:
    """A DAgger folder continues only the base run it started from: its data/ holds that
    run's episodes and round_00 is that run. Compared as real absolute paths (a folder saved
    before they were stored absolute holds one relative to the working directory, as
    train.config.absolute_paths reads it), so another spelling of the same folder resumes."""
    saved = state.get("base_run")
    if saved is not None and os.path.realpath(saved) != os.path.realpath(base_run):
        raise GazedriveError(
            f"{path}: a DAgger run of the base run {saved}, not of {base_run.absolute()}; "
            "resume it from that base run or choose another --out"
        )


def _start(
    base_run: Path,
    out: Path,
    base: RunInfo,
    config: DaggerConfig,
    gaze: GazeFolders | None,
    progress: bool,
    ray: str | None = None,
) -> dict[str, Any]:
    """Round 0: the base dataset linked into ``out/data`` (with the gaze a gaze-map driver
    trained on), the base driver and its curve; its dagger.json row. Safe to run again
    after a kill: every step redoes or skips."""
    laps = Laps()
    link_dataset(Path(base.data), out / "data")
    if gaze is not None:
        link_gaze(Path(base.data), out / "data", gaze)
    _copy_run(base_run, out / "rounds" / "round_00")
    laps.lap("link")
    curve = _curve(out / "rounds" / "round_00", base, config, progress, ray)
    laps.lap("curve")
    return {"round": 0, "beta": 1.0, "episodes": [], "curve": curve, "seconds": laps.seconds}


class Laps:
    """A round's wall seconds per part, to 0.1 s (where DAgger's time goes): each
    :meth:`lap` closes the part since the previous one. Measured, so they are the one part
    of dagger.json a rerun does not repeat exactly."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = {}
        self._since = time.perf_counter()

    def lap(self, part: str) -> None:
        now = time.perf_counter()
        self.seconds[part] = round(now - self._since, 1)
        self._since = now


def _round(
    out: Path,
    base: RunInfo,
    config: DaggerConfig,
    gaze: GazeFolders | None,
    round_: int,
    progress: bool,
    ray: str | None = None,
) -> dict[str, Any]:
    """One round: drive the previous round's driver, aggregate, fine-tune; its dagger.json row."""
    from gazedrive.train.config import TrainConfig
    from gazedrive.train.loop import fit

    data = out / "data"
    previous = out / "rounds" / f"round_{round_ - 1:02d}"
    episodes = round_episodes(config, round_)
    laps = Laps()
    drop_episodes(data, episodes)  # leftovers of a killed attempt at this round
    drives = _drive_round(previous, data, base, config, round_, episodes, progress, ray)
    rebuild_index(data)
    laps.lap("drive")
    if gaze is not None:  # the drives' gaze, so that fine-tuning has a map for each frame
        add_gaze(data, gaze, episodes, progress)
        laps.lap("gaze")
    run = out / "rounds" / f"round_{round_:02d}"
    train = TrainConfig.from_dict(
        {
            **{k: v for k, v in base.config.items() if k in TrainConfig.__dataclass_fields__},
            "data": str(data),
            "epochs": config.epochs_per_round,
            "init": str(previous),
            # The round's driver is the one trained on its data, not the best on a
            # validation split that is mostly the oracle's own states.
            "select": "last",
        },
        source=base.source,
    )
    # Always resume: a round killed after its config.json but before its first checkpoint
    # starts afresh (fit's rule), one killed later goes on from its newest checkpoint.
    fit(train, run, resume=True, overwrite=False, progress=progress)
    laps.lap("train")  # with the attention maps of a Model2/3 (its frozen net over every frame)
    curve = _curve(run, base, config, progress, ray)
    laps.lap("curve")
    return {
        "round": round_,
        "beta": config.beta(round_),
        "episodes": episodes,
        "drives": summarise(drives),
        "frames": int(sum(d["steps"] for d in drives)),
        "curve": curve,
        "seconds": laps.seconds,
    }


def _drive(
    specs: list[DriveSpec],
    run: Path,
    base: RunInfo,
    config: DaggerConfig,
    progress: bool,
    desc: str,
    ray: str | None = None,
) -> list[dict]:
    """The run's driver on ``specs``, through the camera its dataset was recorded with;
    the expert (labels, β's executed actions) is the oracle that recorded that dataset."""
    camera, size = base.camera, base.frame_shape[0]
    name, params = dataset_oracle(DatasetInfo.read(base.data).collect)
    return run_groups(
        specs,
        policy_for(run),
        camera,
        size,
        config.workers,
        oracle=params,
        progress=progress,
        desc=desc,
        ray=ray,
        oracle_name=name,
    )


def _drive_round(
    run: Path,
    data: Path,
    base: RunInfo,
    config: DaggerConfig,
    round_: int,
    episodes: list[int],
    progress: bool,
    ray: str | None = None,
) -> list[dict]:
    beta = config.beta(round_)
    specs = [
        DriveSpec(
            seed=config.track_seed(round_, j),
            max_steps=config.max_steps,
            beta=beta,
            mix_seed=config.seed,
            stop_off_road=config.stop_off_road,
            record_to=str(data),
            episode_index=index,
            meta={
                "source": "dagger",
                "round": round_,
                "beta": beta,
                "split": constants.SPLIT_TRAIN,
            },
        )
        for j, index in enumerate(episodes)
    ]
    return _drive(specs, run, base, config, progress, f"DAgger round {round_} (β={beta:.3g})", ray)


def _curve(
    run: Path, base: RunInfo, config: DaggerConfig, progress: bool, ray: str | None = None
) -> dict | None:
    """The round's driver alone on the validation tracks: the per-round curve."""
    if not config.curve_tracks:
        return None
    seeds = [CURVE_SEED_BASE + i for i in range(config.curve_tracks)]
    specs = [DriveSpec(seed=s, max_steps=config.max_steps) for s in seeds]
    drives = _drive(specs, run, base, config, progress, f"DAgger curve {run.name}", ray)
    return {**summarise(drives), "seeds": seeds}


def _copy_run(run: Path, target: Path) -> None:
    target.mkdir(parents=True, exist_ok=True)
    for name in RUN_FILES:  # each whole or not at all (a SIGTERM mid-copy leaves no torn file)
        if (run / name).is_file():
            atomic_write(target / name, lambda tmp, name=name: shutil.copy2(run / name, tmp))


def dagger_episodes(reader: DatasetReader) -> list[int]:
    eps = reader.episodes
    if "source" not in eps.columns:
        return []
    return [int(i) for i in eps[eps["source"] == "dagger"][constants.EPISODE_INDEX]]
