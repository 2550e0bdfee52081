"""Record oracle driving: one episode per track seed, in parallel worker processes or on Ray."""

from __future__ import annotations

import contextlib
import math
import shutil
import signal
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd
from tqdm import tqdm

from gazedrive import constants
from gazedrive.config import ResumeRule, StageConfig, check_resume, option_names
from gazedrive.data.episode import Episode
from gazedrive.data.folders import episode_indices_in, episode_name
from gazedrive.data.info import DatasetInfo
from gazedrive.data.reader import episode_data_files
from gazedrive.data.writer import DatasetWriter, rebuild_index, write_episode
from gazedrive.errors import GazedriveError
from gazedrive.parallel import Executor, require_folder
from gazedrive.sim.cameras import camera_params, make_camera
from gazedrive.sim.env import ENV_ID, FPS
from gazedrive.sim.gym_env import camera_env
from gazedrive.sim.oracles import (
    DEFAULT_ORACLE,
    LEGACY_ORACLE,
    ORACLES,
    default_params,
    make_oracle,
    oracle_params,
)
from gazedrive.sim.recorder import EpisodeRecorder

TRACK_SEED_LIMIT = 2**31


@dataclass(frozen=True)
class CollectConfig(StageConfig):
    episodes: int = field(default=10, metadata={"help": "episodes to record", "positive": True})
    seed: int = field(
        default=0,
        metadata={
            "help": "base seed of the tracks: episode i drives track seed seed·10000 + i",
            "range": (0, None),
        },
    )
    max_steps: int = field(
        default=1000, metadata={"help": "step limit per episode", "positive": True}
    )
    noise: float = field(
        default=0.0,
        metadata={
            "help": "std of a correlated steering perturbation the car executes; labels stay "
            "the oracle's clean action, so the data shows recoveries",
            # Steering lives in [-1, 1]: a perturbation std above 10 is no longer noise.
            "range": (0, 10),
        },
    )
    noise_correlation: float = field(
        default=0.9,
        metadata={
            "help": "AR(1) coefficient of the perturbation per step: it lasts ~10 steps",
            "range": (0, 1),
            "open": "high",
        },
    )
    camera: str = field(
        default="top",
        metadata={
            "help": "top: CarRacing's top-down chase view; hood: a first-person road view "
            "drawn from the same world (sim/hood_camera.py, no HUD)",
            "choices": constants.CAMERAS,
        },
    )
    frame_size: int = field(
        default=96,
        metadata={
            "help": "frame width and height in pixels, hood camera only (227 like Deepdrive)",
            "range": (constants.MIN_FRAME_SIZE, constants.MAX_FRAME_SIZE),
        },
    )
    oracle_name: str = field(
        default=DEFAULT_ORACLE,
        metadata={
            "help": "the expert that drives and labels: racing (racing line, braking "
            "planned, recovers off the line: sim/racing_oracle.py) or pursuit (centre line, "
            "cautious speeds; every dataset before 2026-12-20)",
            "choices": ORACLES,
            "flag": "--oracle",
        },
    )
    oracle: dict = field(
        default_factory=lambda: default_params(DEFAULT_ORACLE),
        metadata={
            "help": "the oracle's parameters (RacingParams for racing, OracleParams for pursuit)"
        },
    )

    def __post_init__(self) -> None:
        # Each field's bounds are its metadata's (checked by StageConfig); here the rules
        # across fields. Track seeds seed·10000 + i must stay below 2**31 (the simulator's).
        if self.track_seed(self.episodes - 1) >= TRACK_SEED_LIMIT:
            raise ValueError(
                f"seed must be between 0 and {(TRACK_SEED_LIMIT - self.episodes) // 10_000} "
                f"for {self.episodes} episodes (track seeds seed·10000 + i must be below 2**31), "
                f"got {self.seed}"
            )
        if self.camera == "top" and self.frame_size != 96:
            raise ValueError(
                "the top-down camera renders 96×96 only; use --camera hood for other sizes"
            )
        if self.oracle_name != DEFAULT_ORACLE and self.oracle == default_params(DEFAULT_ORACLE):
            # The field's default is the default oracle's parameters; another oracle left at
            # that default gets its own.
            object.__setattr__(self, "oracle", default_params(self.oracle_name))
        oracle_params(self.oracle_name, self.oracle)

    def track_seed(self, episode: int) -> int:
        return self.seed * 10_000 + episode


def record_episode(config: CollectConfig, episode: int) -> Episode:
    """Drive one track with the oracle and return everything the recorder keeps.

    The drive goes through the Gymnasium camera env (:func:`gazedrive.sim.gym_env.camera_env`,
    what ``gymnasium.make("gazedrive/CarRacingHood-v0")`` builds), recording its frames as
    rendered (the HUD masked only when learning)."""
    seed = config.track_seed(episode)
    env = camera_env(config.camera, config.frame_size, max_steps=config.max_steps)
    try:
        env.reset(seed=seed)
        track = env.track
        oracle = make_oracle(track, config.oracle_name, config.oracle)
        rng = np.random.default_rng([config.seed, episode, 1])
        recorder, perturbation, lap_finished = EpisodeRecorder(), 0.0, False
        innovation = config.noise * math.sqrt(1 - config.noise_correlation**2)
        while True:
            car = env.car_state()
            decision = oracle.act(car)
            executed = decision.action.copy()
            if config.noise > 0:
                perturbation = config.noise_correlation * perturbation + innovation * rng.normal()
                executed[0] = np.clip(executed[0] + perturbation, -1.0, 1.0)
            recorder.record(
                env.frame, env.sim_time, decision.action, executed, car, decision.target, env.zoom
            )
            _, reward, terminated, truncated, info = env.step(executed)
            recorder.reward(reward)
            if terminated or truncated:
                lap_finished = bool(info["lap_finished"])
                break
        tiles = env.tiles_visited()
    finally:
        env.close()
    return recorder.episode(
        track,
        seed,
        lap_finished,
        tiles,
        config.camera,
        FPS,
        hud_rows=make_camera(config.camera, config.frame_size).hud_rows,
    )


def _worker_init() -> None:
    # Ctrl-C goes to the parent, which stops the pool; workers never die mid-rename.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _collect_one(args: tuple[dict, str, int]) -> dict:
    config_dict, root, episode = args
    config = CollectConfig(**config_dict)
    require_folder(Path(root) / constants.META_DIR)  # on a Ray node: the shared dataset folder
    ep = record_episode(config, episode)
    write_episode(root, episode, ep)
    return {"episode": episode, "frames": len(ep.table), **ep.meta}


# More episodes may be added on resume (and --episodes may name fewer than it holds);
# anything else would mix two kinds of data in one dataset.
COLLECT_RESUME = ResumeRule(
    "collect",
    ignored=frozenset({"episodes"}),
    option_names=option_names(CollectConfig, exclude=("oracle",)),
    hint="use the original ones or --overwrite",
)


def prepare_output(out: Path, config: CollectConfig, resume: bool, overwrite: bool) -> list[int]:
    """Check the output folder and return the episode indices still to record."""
    info_path = out / constants.META_DIR / constants.INFO_FILE
    if resume and overwrite:
        raise GazedriveError("choose one of --resume and --overwrite, not both")
    if out.exists() and not out.is_dir():
        raise GazedriveError(f"{out}: exists and is not a folder")
    existing = out.is_dir() and any(out.iterdir())
    if existing and overwrite:
        if not info_path.is_file():
            raise GazedriveError(
                f"{out}: not a gazedrive dataset; refusing to delete it with --overwrite"
            )
        shutil.rmtree(out)
        existing = False
    if existing and not resume:
        raise GazedriveError(
            f"{out}: folder is not empty; pass --resume to continue it or --overwrite to replace it"
        )
    if existing and resume:
        _check_resumable(info_path, config)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-probe"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise GazedriveError(f"{out}: cannot write there ({exc.strerror or exc})") from exc
    # An episode is done when both its files are there: one whose frames file is gone (or
    # never renamed into place) is recorded again, not left half in the dataset.
    done = (
        set(episode_indices_in(out / constants.DATA_DIR, ".parquet"))
        & set(episode_indices_in(out / constants.FRAMES_DIR, ".npz"))
        if resume
        else set()
    )
    return [i for i in range(config.episodes) if i not in done]


def _check_resumable(info_path: Path, config: CollectConfig) -> None:
    try:
        previous = DatasetInfo.read(info_path.parent.parent).collect
    except GazedriveError as exc:
        raise GazedriveError(f"cannot resume: {exc}") from exc
    # A dataset recorded before collect named its oracle was recorded by the pursuit one.
    previous = {"oracle_name": LEGACY_ORACLE, **previous}
    check_resume(info_path, previous, config.to_dict(), COLLECT_RESUME)


def simulator_info(camera: str, frame_size: int, **extra) -> DatasetInfo:
    """meta/info.json of a dataset recorded in the embedded simulator through ``camera``
    (``collect`` and ``drive --human``); ``extra`` adds the writer's own fields."""
    return DatasetInfo(
        env_id=ENV_ID,
        fps=FPS,
        frame_shape=(frame_size, frame_size, 3),
        camera=camera,
        camera_params=camera_params(camera, frame_size),
        # Bottom rows that show the action (CarRacing's HUD) and must be masked for learning.
        hud_rows=make_camera(camera, frame_size).hud_rows,
        extra={"timestamp_clock": "simulator seconds since the first frame", **extra},
    )


def dataset_info(config: CollectConfig) -> DatasetInfo:
    return simulator_info(config.camera, config.frame_size, collect=config.to_dict())


def collect(
    config: CollectConfig,
    out: str | Path,
    workers: int = 1,
    resume: bool = False,
    overwrite: bool = False,
    progress: bool = True,
    ray: str | None = None,
) -> pd.DataFrame:
    """Record ``config.episodes`` episodes into ``out`` and return the episode index.

    The episodes are recorded by ``workers`` processes, or with ``ray`` (auto, an address
    or local) as tasks on a Ray cluster (:class:`gazedrive.parallel.Executor`); the files
    are the same either way. Interrupting it (Ctrl-C) keeps every finished episode;
    ``resume=True`` records the rest.
    """
    if isinstance(workers, bool) or not isinstance(workers, int) or workers <= 0:
        raise GazedriveError(f"--workers must be a positive whole number, got {workers}")
    executor = Executor(workers, ray, initializer=_worker_init)
    out = Path(out)
    created_out = not out.exists()
    todo = prepare_output(out, config, resume, overwrite)
    fresh = not any(out.iterdir())  # nothing of a previous run to keep
    jobs = [(config.to_dict(), str(out), i) for i in todo]
    bar = tqdm(total=len(jobs), desc="collect", unit="ep", disable=not progress)
    committed = False
    recorded = config
    if resume and (out / constants.META_DIR / constants.INFO_FILE).is_file():
        # A resume asking for fewer episodes than the dataset holds keeps them all: info.json
        # must still count them (prepare_output checked everything else matches).
        before = int(DatasetInfo.read(out).collect.get("episodes", 0))
        recorded = replace(config, episodes=max(config.episodes, before))
    try:
        DatasetWriter(out, dataset_info(recorded))
        for result in executor.map(_collect_one, jobs):
            _update(bar, result)
        committed = True
    finally:
        bar.close()
        if not committed and fresh and not episode_data_files(out):
            # Failed before any episode was written: leave no meta/ data/ frames/ behind.
            _remove_new_dataset(out, created_out)
        else:
            index = rebuild_index(out)
    return index


def _remove_new_dataset(out: Path, created_out: bool) -> None:
    """Undo what this run created in a folder that was new or empty before it."""
    for sub in (constants.META_DIR, constants.DATA_DIR, constants.FRAMES_DIR):
        shutil.rmtree(out / sub, ignore_errors=True)
    if created_out:
        with contextlib.suppress(OSError):
            out.rmdir()  # only if nothing else appeared in it


def _update(bar: tqdm, result: dict) -> None:
    bar.set_postfix_str(f"{episode_name(result['episode'])} return {result['return']:.0f}")
    bar.update(1)
