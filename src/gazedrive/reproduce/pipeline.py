"""collect → gaze synth → sync → salmaps → train (per seed) → evaluate → video → report.

With a user's dataset (``--data DS``: :mod:`gazedrive.reproduce.user_data`) the first two
stages are ``dataset`` (DS linked in as OUT/data, its split set) and, only where the data has
no gaze of its own, ``gaze synth``; everything after is the same.

Layout of a reproduction folder::

    OUT/data/                 the dataset (episodes, gaze, sync, salmaps)
    OUT/runs/seed_<s>/        roadsal, model1 (= Net2), net1, model2, model3; and for the
                              driving section modelN_speed (given the speed, round 0) and
                              modelN_dagger (its DAgger folder, a driver run)
    OUT/eval/                 results.json, samples.npz
    OUT/report/               report.md, report.html, figures/, best_drive.mp4 + .json (the
                              best driver on the first held-out track: reproduce/best_drive.py)
    OUT/stages/               one marker per finished stage (what makes reruns resume)
    OUT/reproduce.json        the resolved scale, written first
"""

from __future__ import annotations

from pathlib import Path
from typing import TextIO

from gazedrive import constants
from gazedrive.errors import GazedriveError
from gazedrive.io import write_json
from gazedrive.parallel import require_ray
from gazedrive.reproduce.scales import Scale, evaluation_sizes
from gazedrive.reproduce.stages import Stage, run_stages
from gazedrive.reproduce.user_data import UserData

REPRODUCE_FILE = "reproduce.json"  # written first: it marks a folder as a reproduction

# The runs of one seed, in training order: (folder, task, options, upstream runs): the
# paper's five, then SalFCN (beyond the paper: the saliency model that beats the mean map).
RUNS = (
    ("roadsal", "roadsal", {}, {}),
    ("model1", "driver", {"input": "raw"}, {}),
    ("net1", "autotasksal", {}, {"net2": "model1"}),
    ("model2", "driver", {"input": "roadsal"}, {"roadsal": "roadsal"}),
    ("model3", "driver", {"input": "autotasksal"}, {"net1": "net1"}),
    ("salfcn", "salfcn", {}, {}),
)


def _collect(scale: Scale, data: Path, ray: str | None) -> None:
    from gazedrive.sim.collect import CollectConfig, collect

    config = CollectConfig(
        episodes=scale.episodes,
        max_steps=scale.max_steps,
        noise=scale.noise,
        camera=scale.camera,
        oracle_name=scale.oracle,
    )
    resume = (data / constants.META_DIR / constants.INFO_FILE).is_file()
    collect(config, data, workers=scale.workers, resume=resume, overwrite=False, ray=ray)


def _gaze(data: Path) -> None:
    from gazedrive.gaze.synth.episodes import SynthGazeConfig, synth_dataset

    synth_dataset(data, SynthGazeConfig(), overwrite=True)


def _sync(data: Path) -> None:
    from gazedrive.gaze.sync.dataset import SyncConfig, sync_dataset

    sync_dataset(data, SyncConfig())


def _salmaps(data: Path) -> None:
    from gazedrive.gaze.maps.saliency import SaliencyConfig, salmaps_dataset

    salmaps_dataset(data, SaliencyConfig())


def _train(
    scale: Scale, data: Path, seed_dir: Path, folder: str, task: str, options: dict, upstream: dict
) -> None:
    from gazedrive.train.checkpoint import has_checkpoint
    from gazedrive.train.config import resolve_config
    from gazedrive.train.loop import fit

    epochs = {
        "roadsal": scale.roadsal_epochs,
        "driver": scale.driver_epochs,
        "autotasksal": scale.net1_epochs,
        "salfcn": scale.roadsal_epochs,
    }[task]
    batch = {"roadsal": scale.roadsal_batch}.get(task, scale.driver_batch)
    links = {key: str(seed_dir / run) for key, run in upstream.items()}
    seed = int(seed_dir.name.split("_")[1])
    config = resolve_config(
        task, str(data), epochs=epochs, batch_size=batch, seed=seed, **options, **links
    )
    run = seed_dir / folder
    resume = has_checkpoint(run)
    fit(config, run, resume=resume, overwrite=run.exists() and not resume)


# The driving section: (speed run, DAgger run, input, attention links) per Table 1 driver.
DRIVING = {
    "model1": ("model1_speed", "model1_dagger", {"input": "raw"}, {}),
    "model2": ("model2_speed", "model2_dagger", {"input": "roadsal"}, {"roadsal": "roadsal"}),
    "model3": ("model3_speed", "model3_dagger", {"input": "autotasksal"}, {"net1": "net1"}),
}


def _dagger(scale: Scale, seed_dir: Path, base: str, folder: str, ray: str | None) -> None:
    from gazedrive.train.dagger import DaggerConfig, dagger

    config = DaggerConfig(
        **scale.dagger_settings(), workers=scale.workers, seed=int(seed_dir.name.split("_")[1])
    )
    dagger(seed_dir / base, seed_dir / folder, config, ray=ray)


def _driving_stages(
    scale: Scale, data: Path, out: Path, base: dict, ray: str | None
) -> list[Stage]:
    stages = []
    for seed in range(scale.driving_seeds):
        seed_dir = out / "runs" / f"seed_{seed}"
        for model in scale.driving_models:
            speed_run, dagger_run, options, upstream = DRIVING[model]
            options = {**options, "speed_input": True}

            def train(seed_dir=seed_dir, run=speed_run, options=options, upstream=upstream):
                _train(scale, data, seed_dir, run, "driver", options, upstream)

            def improve(seed_dir=seed_dir, run=speed_run, folder=dagger_run):
                _dagger(scale, seed_dir, run, folder, ray)

            settings = {**base, "seed": seed}
            stages.append(Stage(f"train {speed_run} seed {seed}", train, settings))
            stages.append(Stage(f"dagger {dagger_run} seed {seed}", improve, settings))
    return stages


def _evaluate(scale: Scale, out: Path, ray: str | None) -> None:
    from gazedrive.eval.evaluate import EvaluateConfig, evaluate_all

    sizes = evaluation_sizes(scale.to_dict())
    evaluate_all(out, EvaluateConfig(**sizes, workers=scale.workers), ray=ray)


def _video(scale: Scale, out: Path) -> None:
    # The evaluation's step limit: 1000 (a full lap) at default and paper, 40 at test.
    from gazedrive.reproduce.best_drive import render_best_drive

    render_best_drive(out, scale.closed_loop_steps)


def _report(out: Path) -> None:
    from gazedrive.report.build import build_report

    build_report(out)


def _data_stages(
    scale: Scale, data: Path, base: dict, user: UserData | None, ray: str | None
) -> list[Stage]:
    """Where the data and its gaze come from: collect + the synthetic model, or the user's
    dataset (+ the synthetic model only where asked or where the data has no gaze)."""
    if user is None:
        return [
            Stage("collect", lambda: _collect(scale, data, ray), base),
            Stage("gaze synth", lambda: _gaze(data), base),
        ]
    from gazedrive.reproduce.user_data import link_dataset

    stages = [Stage("dataset", lambda: link_dataset(user, data), base)]
    if user.gaze == "synthetic":
        stages.append(Stage("gaze synth", lambda: _gaze(data), base))
    return stages


def build_stages(
    scale: Scale, out: Path, ray: str | None = None, user: UserData | None = None
) -> list[Stage]:
    """The stages of a reproduction; ``ray`` runs the simulator stages (collect, DAgger
    rollouts, closed loop) on a Ray cluster. It is no setting of a stage: the outputs are
    the same, so a rerun with or without it resumes the same stages. ``user``: the
    reproduction of a user's dataset instead of collected data."""
    data = out / "data"
    # What a stage's marker hashes: the scale less the workers (a speed setting: the same
    # outputs with any count), and less the driving models for every stage but evaluate →
    # report, so adding a model (--driving-models) runs only its own stages and the ones
    # after, never the paper's training again. A user's dataset is hashed in (its files'
    # fingerprint): a changed dataset reruns everything.
    every = {k: v for k, v in scale.to_dict().items() if k != "workers"}
    if user is not None:
        every = {**every, "data": user.to_dict()}
    base = {k: v for k, v in every.items() if k != "driving_models"}
    stages = [
        *_data_stages(scale, data, base, user, ray),
        Stage("sync", lambda: _sync(data), base),
        Stage("salmaps", lambda: _salmaps(data), base),
    ]
    for seed in range(scale.seeds):
        seed_dir = out / "runs" / f"seed_{seed}"
        for folder, task, options, upstream in RUNS:
            salfcn_seeds = scale.seeds if scale.salfcn_seeds is None else scale.salfcn_seeds
            if task == "salfcn" and seed >= salfcn_seeds:
                continue

            def run(
                seed_dir=seed_dir, folder=folder, task=task, options=options, upstream=upstream
            ):
                _train(scale, data, seed_dir, folder, task, options, upstream)

            stages.append(Stage(f"train {folder} seed {seed}", run, {**base, "seed": seed}))
    stages += _driving_stages(scale, data, out, base, ray)
    stages.append(Stage("evaluate", lambda: _evaluate(scale, out, ray), every))
    stages.append(Stage("video", lambda: _video(scale, out), every))
    stages.append(Stage("report", lambda: _report(out), every))
    return stages


def check_reproduction_folder(out: Path, user: UserData | None = None) -> None:
    """``out`` is new, empty or a reproduction (reproduce.json, written first, says so): the
    stages would otherwise add data/, runs/ and stages/ to some other folder's files. A
    reproduction continues only from the same kind of data: collected, or the same --data
    folder (collect must never add episodes to a user's data, nor a user's data replace a
    collected dataset)."""
    if out.exists() and not out.is_dir():
        raise GazedriveError(f"{out}: exists and is not a folder; choose another --out")
    record = out / REPRODUCE_FILE
    if out.is_dir() and not record.is_file() and any(out.iterdir()):
        raise GazedriveError(
            f"{out}: exists and is not a reproduction (no {REPRODUCE_FILE}); choose another --out"
        )
    if not record.is_file():
        return
    from gazedrive.io import read_json

    earlier = read_json(record, "the reproduction settings").get("data")
    earlier_source = earlier.get("source") if isinstance(earlier, dict) else None
    now_source = user.source if user else None
    if earlier_source != now_source:
        was = f"--data {earlier_source}" if earlier_source else "collected data (no --data)"
        now = f"--data {now_source}" if now_source else "no --data"
        raise GazedriveError(
            f"{out}: a reproduction of {was}, continued with {now}; give the same data or "
            "choose another --out"
        )


def reproduce(
    scale: Scale,
    out: str | Path,
    stream: TextIO | None = None,
    ray: str | None = None,
    user: UserData | None = None,
) -> dict[str, dict]:
    """Run every stage not yet complete; return seconds per stage (also in OUT/timings.json).
    ``ray`` (auto, an address or local) runs the simulator stages on a Ray cluster; ``user``
    (:func:`gazedrive.reproduce.user_data.plan_user_data`) reproduces from a user's dataset."""
    if ray is not None:
        require_ray()
    out = Path(out)
    check_reproduction_folder(out, user)
    out.mkdir(parents=True, exist_ok=True)
    record = {"scale": scale.to_dict()}
    if user is not None:
        record["data"] = user.to_dict()
    write_json(out / REPRODUCE_FILE, record)
    timings = run_stages(build_stages(scale, out, ray, user), out, stream=stream)
    write_json(out / "timings.json", timings)
    return timings
