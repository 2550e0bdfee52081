"""`gazedrive study fusion RUN_DIR`: how should attention enter a driver? (issue 15)

Every fusion variant of the one driver (:data:`gazedrive.models.attention.FUSIONS`) is
trained over the same seeds on the same data and data order as a plain Model1 — the batch
order is a function of (seed, epoch) only, so two variants with one seed see the same
batches — and each is evaluated offline (Table 1's eq. 6 on the held-out test episodes) and
in closed loop on the held-out tracks 900000+. The table gives every variant's mean and 95 %
t interval over seeds and its paired difference to Model1 (same seed), with Student's t:
the honest interval at 5 seeds (:mod:`gazedrive.eval.stats`).

A variant is a fusion and the map it uses: the input-time fusions (multiply, floor,
channel, two-stream) take each of ``--maps``: the reproduction's RoadSal, Net1 or SalFCN,
or ``gaze``, the true gaze map — in closed loop the synthetic driver's map of the true
state (:mod:`gazedrive.eval.perfect_gaze`): the perfect-gaze upper bound. The training-only
ones (coverage-loss, gaze-dropout, gaze-reg) take the true gaze maps by default, as their
papers do, and drive from raw frames. ``--rows fusion:map ...`` adds single rows beyond that grid.
With ``--dagger`` every run, once trained, is DAgger'd with the reproduction's own
driving-section settings (:mod:`gazedrive.study.dagger_settings`; the training seed picks
the DAgger tracks, so the variants of one seed drive the same ones) in
``OUT/seed_<s>/<variant>/dagger/``, and the DAgger'd driver is the one evaluated. With
``--shift`` every run is driven again on the same held-out tracks under each visual shift
(:mod:`gazedrive.sim.shifts`, no retraining). The numbers, their Holm–Bonferroni correction
and CarRacing's mean ± std over tracks: :mod:`gazedrive.study.fusion_summary`.

Order of work: first every run's training, DAgger and clean evaluation, variant by variant
(Model1 over every seed, then the next variant over every seed, ...), writing study.json
and study.md after each (a partial table that says how many runs it holds), then every
run's shifted drives (on the first ``--shift-tracks`` held-out tracks where given), writing
after each again: a study stopped after hours leaves a readable table, whose finished
variants are compared with Model1 over all their seeds. Every run folder, and every run's evaluation (``study_eval.json``:
:mod:`gazedrive.study.fusion_eval`), is kept under ``OUT/``, so a killed study continues
where it stopped (training and DAgger resume from their last checkpoint or round); a study
rerun with more rows, seeds or shifts reuses what it already has, and one with other
closed-loop sizes (--tracks, --max-steps; --shift-tracks for the shifted drives) drives its
runs again without retraining them. A
rerun that would train differently (--epochs, --batch-size, --no-speed-input, --dagger on
or off, other DAgger settings in RUN_DIR, another RUN_DIR) is refused: its runs would not
be the ones it asks for.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

from tqdm import tqdm

from gazedrive.config import StageConfig, check_resume
from gazedrive.data.reader import DatasetReader
from gazedrive.data.reproduction import require_reproduction
from gazedrive.errors import GazedriveError
from gazedrive.io import atomic_write, read_json, write_json
from gazedrive.models.attention import FUSIONS, TRAINING_ONLY_FUSIONS
from gazedrive.parallel import Executor, require_folder, workers_field
from gazedrive.report.study_table import study_markdown
from gazedrive.sim.shifts import SHIFTS, shift_variants
from gazedrive.study.dagger_settings import MAX_SEEDS, study_dagger
from gazedrive.study.fusion_eval import EVAL_FILE, evaluated, study_row
from gazedrive.study.fusion_summary import (  # noqa: F401 (the study's API, re-exported)
    BASELINE,
    METRICS,
    mse_vs_reward,
    summarise_study,
)
from gazedrive.study.resume import check_study_folder, check_trained_run, study_precision
from gazedrive.train.checkpoint import last_complete_epoch
from gazedrive.train.dagger import RUN_FILES, picked_round
from gazedrive.train.dagger_config import DAGGER_RESUME, DaggerConfig

MAP_SOURCES = ("roadsal", "autotasksal", "salfcn", "gaze")
MAP_LABELS = {"roadsal": "RoadSal", "autotasksal": "Net1", "salfcn": "SalFCN", "gaze": "true gaze"}
# The reproduction's run folder (runs/seed_<s>/<name>) and TrainConfig option of each net.
MAP_RUNS = {
    "roadsal": ("roadsal", "roadsal"),
    "autotasksal": ("net1", "net1"),
    "salfcn": ("salfcn", "salfcn"),
}
STUDY_FILE = "study.json"
SCATTER_FILE = "mse_vs_reward.png"
DAGGER_DIR = "dagger"  # a run's DAgger folder under --dagger: OUT/seed_<s>/<variant>/dagger


@dataclass(frozen=True)
class FusionStudyConfig(StageConfig):
    seeds: int = field(
        default=5,
        metadata={
            "help": "training seeds per variant (the t intervals need ≥ 3)",
            "positive": True,
        },
    )
    epochs: int = field(default=3, metadata={"help": "training epochs per run", "positive": True})
    batch_size: int = field(default=64, metadata={"help": "training batch", "positive": True})
    fusions: tuple[str, ...] = field(
        default=FUSIONS,
        metadata={"help": "the fusion variants to train beside Model1", "choices": FUSIONS},
    )
    maps: tuple[str, ...] = field(
        default=("roadsal",),
        metadata={
            "help": "the maps of the input-time fusions, one row per fusion and map: the "
            "reproduction's RoadSal, Net1 or SalFCN, or gaze: the true gaze map (the "
            "perfect-gaze upper bound, driving with the synthetic driver's map of the true state)",
            "choices": MAP_SOURCES,
        },
    )
    rows: tuple[str, ...] = field(
        default=(),
        metadata={
            "metavar": "FUSION:MAP",
            "help": "extra rows beyond --fusions × --maps, each FUSION:MAP "
            "(e.g. multiply:gaze two-stream:salfcn)",
        },
    )
    training_map: str = field(
        default="gaze",
        metadata={
            "help": "the map of the training-only fusions: the true gaze maps, or each of --maps'",
            "choices": ("gaze", "same"),
        },
    )
    speed_input: bool = field(
        default=True,
        metadata={
            "help": "give every driver the car's speed (the closed-loop issue's best setting)"
        },
    )
    tracks: int = field(
        default=20, metadata={"help": "held-out tracks in closed loop", "positive": True}
    )
    max_steps: int = field(
        default=1000, metadata={"help": "step limit per closed-loop drive", "positive": True}
    )
    workers: int = workers_field(
        "closed-loop and DAgger processes (the drives do not depend on it)"
    )
    dagger: bool = field(
        default=False,
        metadata={
            "help": "DAgger every run after training, with the reproduction's driving-section "
            "settings (its runs/seed_0/model1_dagger/dagger.json, else its scale, else "
            "DAgger's defaults), the training seed picking the DAgger tracks, and evaluate "
            "the DAgger'd driver; costs a DAgger run per training run (rounds × drives of "
            "driving and fine-tuning each). A study folder is one with DAgger or one without"
        },
    )
    shift: tuple[str, ...] = field(
        default=(),
        metadata={
            "help": "visual shifts to drive every run under as well, on the same held-out "
            f"tracks, no retraining: {', '.join(SHIFTS)}; a+b composes two into one, all "
            "stands for each on its own (gazedrive.sim.shifts); reward and laps under each, "
            "the drop from clean paired by seed and track, and each variant − Model1 under it",
            "metavar": "NAME",
        },
    )

    shift_tracks: int = field(
        default=0,
        metadata={
            "help": "drive each shift on the first N of the --tracks held-out tracks only "
            "(0: on all of them); the drop from clean pairs them with the same tracks' clean "
            "drives. A shift costs a clean evaluation's drives: 6 shifts × 100 tracks are 6 "
            "evaluations more per run",
            "metavar": "N",
        },
    )

    def __post_init__(self) -> None:
        # Each fusion and map is checked against its field's choices by StageConfig; here
        # the rows' FUSION:MAP form and that some map is asked for.
        object.__setattr__(self, "fusions", tuple(self.fusions))
        object.__setattr__(self, "maps", tuple(self.maps))
        object.__setattr__(self, "rows", tuple(self.rows))
        for row in self.rows:
            fusion, _, source = row.partition(":")
            if fusion not in FUSIONS or source not in MAP_SOURCES:
                raise ValueError(
                    f"rows must be FUSION:MAP with a fusion among {', '.join(FUSIONS)} and a "
                    f"map among {', '.join(MAP_SOURCES)}, got {row!r}"
                )
        if not self.maps:
            raise ValueError(f"maps must name at least one of {', '.join(MAP_SOURCES)}")
        object.__setattr__(self, "shift", tuple(self.shift))
        shift_variants(self.shift)  # an unknown name fails here, in one line
        if not 0 <= self.shift_tracks <= self.tracks:
            raise ValueError(
                f"shift_tracks must be between 0 (all of --tracks) and tracks ({self.tracks}), "
                f"got {self.shift_tracks}"
            )
        if self.dagger and self.seeds > MAX_SEEDS:
            # DAgger's tracks are 500000 + seed·10000 + ...: seeds 0–39 keep them apart.
            raise ValueError(
                f"seeds must be at most {MAX_SEEDS} with dagger (DAgger's seed, the training "
                f"seed, picks its tracks and ranges over 0–{MAX_SEEDS - 1}), got {self.seeds}"
            )


@dataclass(frozen=True)
class Variant:
    name: str  # the table's row
    folder: str  # the run folder's name under OUT/seed_<s>/
    options: dict  # TrainConfig options beyond the common ones


def variants(config: FusionStudyConfig) -> list[Variant]:
    """Model1, then one row per input-time fusion and map, then the training-only fusions
    (with the true gaze maps, or with each of the maps), then ``rows`` not already there."""
    rows = [Variant(BASELINE, "model1", {"input": "raw"})]
    pairs = [(f, m) for m in config.maps for f in config.fusions if f not in TRAINING_ONLY_FUSIONS]
    for fusion in config.fusions:
        if fusion in TRAINING_ONLY_FUSIONS:
            nets = [m for m in config.maps if m != "gaze"]
            sources = nets if config.training_map == "same" and nets else ["gaze"]
            pairs += [(fusion, source) for source in sources]
    for row in config.rows:
        fusion, _, source = row.partition(":")
        if (fusion, source) not in pairs:
            pairs.append((fusion, source))
    for fusion, source in pairs:
        label = MAP_LABELS[source]
        if source == "gaze" and fusion not in TRAINING_ONLY_FUSIONS:
            label = "true gaze: upper bound"
        rows.append(
            Variant(
                f"{fusion} ({label})", f"{fusion}_{source}", {"input": source, "fusion": fusion}
            )
        )
    return rows


def attention_links(root: Path, seed: int, source: str) -> dict[str, str]:
    """The reproduction's RoadSal / Net1 / SalFCN run for a seed (its own, else seed 0's)."""
    if source not in MAP_RUNS:
        return {}
    name, option = MAP_RUNS[source]
    for candidate in (root / "runs" / f"seed_{seed}" / name, root / "runs" / "seed_0" / name):
        if (candidate / "weights.safetensors").is_file():
            return {option: str(candidate)}
    raise GazedriveError(
        f"{root / 'runs'}: no trained {name} run for seed {seed} or seed 0 "
        "(run `gazedrive reproduce` first, or study with --maps of a model it trained)"
    )


@dataclass(frozen=True)
class RunJob:
    """One run of the study as a worker does it (this process, or a Ray task on any node of
    a cluster sharing the folders): train it and DAgger it if not yet done, then evaluate it
    clean and under ``shifts``. Everything it needs travels in it, so it pickles."""

    root: str
    out: str
    config: FusionStudyConfig
    settings: dict  # the study's settings (config.json): each kept run is checked against them
    seed: int
    variant: Variant
    legacy: dict  # what study_eval.json files written before a setting existed were made with
    shifts: tuple[tuple[str, ...], ...] = ()


def study_run(job: RunJob) -> dict:
    """Train (resuming), DAgger (resuming) and evaluate one run: its ``study_eval.json``."""
    from gazedrive.train.config import resolve_config
    from gazedrive.train.dagger import dagger
    from gazedrive.train.loop import fit

    root, config, seed, variant = Path(job.root), job.config, job.seed, job.variant
    data = root / "data"
    reader = DatasetReader(data)
    test = reader.episode_indices("test")
    run = require_folder(job.out) / f"seed_{seed}" / variant.folder
    if (run / "config.json").is_file():  # started in an earlier sitting: as this study trains?
        check_trained_run(run, job.settings)
    trained = last_complete_epoch(run)
    if trained is None or trained < config.epochs:
        # Not finished (weights.safetensors is there from epoch 0 on, the best so far):
        # training resumes from its last checkpoint, and an evaluation kept beside it was
        # of unfinished weights.
        (run / EVAL_FILE).unlink(missing_ok=True)
        links = attention_links(root, seed, variant.options["input"])
        options = {**variant.options, **links, "speed_input": config.speed_input}
        # Threads as the run's CPUs (--workers): the same here and in a Ray task, whose
        # torch would take the CPUs Ray gave it, and a float sum over other thread counts
        # changes the weights in their last bits.
        train = resolve_config(
            "driver",
            str(data),
            epochs=config.epochs,
            batch_size=config.batch_size,
            seed=seed,
            threads=config.workers,
            precision=job.settings["precision"],
            **options,
        )
        fit(train, run, resume=True, progress=False)
    driver = run
    if config.dagger:
        driver = run / DAGGER_DIR
        dagger_config = study_dagger(root).config(seed, config.workers)
        if not _dagger_complete(driver, dagger_config):
            # Resumes a killed DAgger run from its last round; an evaluation kept beside it
            # was of other weights.
            (run / EVAL_FILE).unlink(missing_ok=True)
            dagger(run, driver, dagger_config, progress=False)
    return evaluated(run, driver, reader, test, config, list(job.shifts), job.legacy)


def study_fusion(
    root: str | Path,
    out: str | Path,
    config: FusionStudyConfig,
    progress: bool = True,
    ray: str | None = None,
) -> dict:
    """Train (and with ``--dagger`` DAgger) and evaluate every variant over the seeds, then
    drive each run under the shifts; writes OUT/study.json and study.md after every run, so
    a study stopped after hours leaves the table of the runs done so far.

    ``ray`` (auto, an address or local): whole runs (:func:`study_run`) are the Ray tasks,
    each given ``config.workers`` CPUs for its own training threads and drive processes, so
    a cluster runs as many runs at once as it has room for; the numbers are those of the
    runs done here one after the other (each run depends on its seed and variant only)."""
    root, out = Path(root), Path(out)
    data = root / "data"
    if not (data / "meta" / "info.json").is_file():  # a dataset or a run handed over: say which
        require_reproduction(root, "study fusion")
    reader = DatasetReader(data)  # fails here, with its file named, on a bad dataset
    if not reader.episode_indices("test"):
        raise GazedriveError(f"{data}: no test episodes to evaluate offline")
    rows = variants(config)
    # Variant by variant, each over every seed: Model1's seeds come first (the headline's
    # interval over seeds), and each variant's paired comparison is whole once its seeds are.
    jobs = [(s, v) for v in rows for s in range(config.seeds)]
    improve = study_dagger(root) if config.dagger else None
    settings = {"study": "fusion", "root": str(root.absolute()), **asdict(config)}
    settings["dagger_settings"] = improve.settings if improve else None
    settings["dagger_from"] = improve.source if improve else None  # informative: not compared
    settings["precision"] = study_precision(out, config.workers)
    earlier = check_study_folder(out, settings)
    write_json(out / "config.json", settings)
    # study_eval.json files written before they recorded max_steps were driven with the
    # earlier config's: read so, an unchanged study does not drive every run again.
    legacy = {"max_steps": earlier.get("max_steps")}
    shifts = shift_variants(config.shift)
    evaluations: dict[tuple[int, str], dict] = {}
    # Runs of one process each, here one after the other, or whole runs as Ray tasks.
    executor = Executor(1, ray=ray, cpus_per_job=config.workers)

    def run_jobs(phase_shifts: list[tuple[str, ...]]) -> list[RunJob]:
        common = {"root": str(root.absolute()), "out": str(out.absolute())}
        return [
            RunJob(
                **common,
                config=config,
                settings=settings,
                seed=seed,
                variant=variant,
                legacy=legacy,
                shifts=tuple(phase_shifts),
            )
            for seed, variant in jobs
        ]

    def write(phase: str, done: int) -> dict:
        results: dict[str, list[dict]] = {v.name: [] for v in rows}
        for (seed, name), evaluation in evaluations.items():
            results[name].append(study_row(seed, evaluation, shifts, legacy))
        for per_seed in results.values():
            per_seed.sort(key=lambda r: r["seed"])
        state = {"phase": phase, "runs_done": done, "runs": len(jobs)}
        state["complete"] = done == len(jobs) and (phase == "shifts" or not shifts)
        dagger_info = {"settings": improve.settings, "source": improve.source} if improve else None
        summary = summarise_study(
            results,
            config,
            rows,
            dagger=dagger_info,
            progress=state,
            precision=settings["precision"],
        )
        _write_study(out, summary)
        return summary

    # First every run's training, DAgger and clean evaluation; then the shifted drives.
    summary: dict = {}
    phases = [("clean", []), ("shifts", shifts)] if shifts else [("clean", [])]
    for phase, phase_shifts in phases:
        desc = "fusion study" + (", shifts" if phase == "shifts" else "")
        done = executor.map(study_run, run_jobs(phase_shifts))
        bar = tqdm(done, total=len(jobs), desc=desc, unit="run", disable=not progress)
        for count, ((seed, variant), evaluation) in enumerate(zip(jobs, bar, strict=True), 1):
            evaluations[(seed, variant.name)] = evaluation
            summary = write(phase, count)
    return summary


def _dagger_complete(folder: Path, config: DaggerConfig) -> bool:
    """Whether ``folder`` holds a finished DAgger run of ``config`` (every round in its
    dagger.json; one of other settings is refused, in one line, as DAgger refuses it)."""
    path = folder / "dagger.json"
    if not path.is_file():
        return False
    state = read_json(path, "DAgger progress")
    check_resume(path, state.get("config", {}), config.to_dict(), DAGGER_RESUME)
    if len(state.get("rounds", [])) != config.rounds + 1:
        return False
    # The round ``config`` picks is the one whose run the folder holds, copied whole (a kill
    # mid-copy leaves files out; a folder of another pick copies the right round again).
    picked = config.picked_round(state["rounds"])
    if picked_round(state) != picked:
        return False
    chosen = folder / "rounds" / f"round_{picked:02d}"
    return all((folder / name).is_file() for name in RUN_FILES if (chosen / name).is_file())


def _write_study(out: Path, summary: dict) -> None:
    """study.json, its table study.md (never half a table) and the MSE-against-reward figure."""
    from gazedrive.report.plots import mse_reward_scatter  # matplotlib: not at CLI start

    write_json(out / STUDY_FILE, summary)
    mse_reward_scatter(out / SCATTER_FILE, summary["mse_vs_reward"])
    table = study_markdown(summary)
    atomic_write(out / "study.md", lambda tmp: tmp.write_text(table))
