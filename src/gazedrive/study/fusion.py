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
Every run folder, and every run's evaluation, is kept under ``OUT/``, so a killed study
continues where it stopped; a study rerun with more rows or seeds reuses the runs it already
has, and one with other closed-loop sizes (--tracks, --max-steps) drives its runs again
without retraining them. A rerun that would train differently (--epochs, --batch-size,
--no-speed-input, another RUN_DIR) is refused: its runs would not be the ones it asks for.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from gazedrive.config import StageConfig
from gazedrive.data.reader import DatasetReader
from gazedrive.data.reproduction import require_reproduction
from gazedrive.errors import GazedriveError
from gazedrive.eval.closed_loop import evaluate_closed_loop, held_out_seeds, summarise
from gazedrive.eval.offline import evaluate_run
from gazedrive.eval.rank_correlation import spearman_bootstrap
from gazedrive.eval.stats import paired_difference, t_interval
from gazedrive.io import atomic_write, read_json, write_json
from gazedrive.models.attention import FUSIONS, TRAINING_ONLY_FUSIONS
from gazedrive.parallel import workers_field
from gazedrive.report.study_table import study_markdown
from gazedrive.study.resume import check_study_folder, check_trained_run
from gazedrive.train.checkpoint import last_complete_epoch
from gazedrive.train.policy import policy_for

BASELINE = "Model1"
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
# The bootstrap of ρ(offline MSE, reward): resamples and seed, fixed so a rerun gives the
# same interval.
RHO_RESAMPLES, RHO_SEED = 10_000, 0
EVAL_FILE = "study_eval.json"
METRICS = ("mse", "reward", "lap_fraction", "laps_finished")
# The closed-loop sizes a run's study_eval.json was driven with.
EVAL_SETTINGS = ("tracks", "max_steps")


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
    workers: int = workers_field("closed-loop processes (the drives do not depend on it)")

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


def study_fusion(
    root: str | Path, out: str | Path, config: FusionStudyConfig, progress: bool = True
) -> dict:
    """Train and evaluate every variant over the seeds; writes OUT/study.json and study.md."""
    from gazedrive.report.plots import mse_reward_scatter  # matplotlib: not at CLI start
    from gazedrive.train.config import resolve_config
    from gazedrive.train.loop import fit

    root, out = Path(root), Path(out)
    data = root / "data"
    if not (data / "meta" / "info.json").is_file():  # a dataset or a run handed over: say which
        require_reproduction(root, "study fusion")
    reader = DatasetReader(data)  # fails here, with its file named, on a bad dataset
    test = reader.episode_indices("test")
    if not test:
        raise GazedriveError(f"{data}: no test episodes to evaluate offline")
    seeds = held_out_seeds(config.tracks)
    rows = variants(config)
    jobs = [(s, v) for s in range(config.seeds) for v in rows]
    results: dict[str, list[dict]] = {v.name: [] for v in rows}
    settings = {"study": "fusion", "root": str(root.absolute()), **asdict(config)}
    earlier = check_study_folder(out, settings)
    write_json(out / "config.json", settings)
    # study_eval.json files written before they recorded max_steps were driven with the
    # earlier config's: read so, an unchanged study does not drive every run again.
    legacy = {"max_steps": earlier.get("max_steps")}
    for seed, variant in tqdm(jobs, desc="fusion study", unit="run", disable=not progress):
        run = out / f"seed_{seed}" / variant.folder
        if (run / "config.json").is_file():  # started in an earlier sitting: as this study trains?
            check_trained_run(run, settings)
        trained = last_complete_epoch(run)
        if trained is None or trained < config.epochs:
            # Not finished (weights.safetensors is there from epoch 0 on, the best so far):
            # training resumes from its last checkpoint, and an evaluation kept beside it
            # was of unfinished weights.
            (run / EVAL_FILE).unlink(missing_ok=True)
            links = attention_links(root, seed, variant.options["input"])
            options = {**variant.options, **links, "speed_input": config.speed_input}
            train = resolve_config(
                "driver",
                str(data),
                epochs=config.epochs,
                batch_size=config.batch_size,
                seed=seed,
                **options,
            )
            fit(train, run, resume=True, progress=False)
        row = _evaluated(run, reader, test, seeds, config, legacy)
        results[variant.name].append({"seed": seed, **row})
    summary = summarise_study(results, config, rows)
    write_json(out / STUDY_FILE, summary)
    mse_reward_scatter(out / SCATTER_FILE, summary["mse_vs_reward"])
    table = study_markdown(summary)
    atomic_write(out / "study.md", lambda tmp: tmp.write_text(table))  # never half a table
    return summary


def _evaluated(
    run: Path, reader, test, seeds, config: FusionStudyConfig, legacy: dict | None = None
) -> dict:
    """A run's offline MSE and closed-loop summary, computed once and kept beside it; the
    closed loop is driven again when the study's tracks or step limit differ from the ones
    it was driven with (the offline MSE does not depend on them and is kept)."""
    cache = run / EVAL_FILE
    kept = read_json(cache, "a study evaluation") if cache.is_file() else {}
    driven = {**(legacy or {}), **kept}
    if kept and all(driven.get(k) == getattr(config, k) for k in EVAL_SETTINGS):
        return kept
    offline = {"mean": kept["mse"]} if "mse" in kept else evaluate_run(run, reader, test)
    drives = evaluate_closed_loop(
        policy_for(run),
        seeds,
        config.max_steps,
        config.workers,
        progress=False,
        camera=reader.dataset_info.camera,
        frame_size=reader.dataset_info.width,
    )
    closed = summarise(drives)
    row = {
        "mse": offline["mean"],
        "reward": closed["reward"],
        "lap_fraction": closed["lap_fraction"],
        "laps_finished": closed["laps_finished"],
        "tracks": closed["tracks"],
        "max_steps": config.max_steps,
    }
    write_json(cache, row)
    return row


def summarise_study(
    results: dict[str, list[dict]],
    config: FusionStudyConfig,
    rows: list[Variant] | None = None,
) -> dict:
    """Per variant: the seeds' rows, mean and t interval per metric, paired difference to
    Model1 (same seeds). ``bounds``: for each fusion studied with both the true gaze map and
    an attention net's map, the paired difference true gaze − net (how much the perfect map
    would add: the attention model's share of the gap)."""
    base = {r["seed"]: r for r in results[BASELINE]}
    table = {}
    for name, per_seed in results.items():
        entry = {"per_seed": per_seed}
        for key in METRICS:
            entry[key] = t_interval(np.array([r[key] for r in per_seed], float)).as_dict()
        if name != BASELINE:
            entry["minus_model1"] = _paired(per_seed, base)
        table[name] = entry
    bounds = {}
    for bound in rows or []:
        if bound.options.get("input") != "gaze" or bound.options["fusion"] in TRAINING_ONLY_FUSIONS:
            continue
        for net in rows:
            same_fusion = net.options.get("fusion") == bound.options["fusion"]
            if same_fusion and net.options["input"] in MAP_RUNS:
                net_rows = {r["seed"]: r for r in results[net.name]}
                bounds[f"{bound.name} − {net.name}"] = _paired(results[bound.name], net_rows)
    return {
        "config": asdict(config),
        "seeds": config.seeds,
        "table": table,
        "bounds": bounds,
        "mse_vs_reward": mse_vs_reward(results),
    }


def mse_vs_reward(results: dict[str, list[dict]]) -> dict:
    """Does offline MSE predict driving? Spearman's ρ of offline MSE with closed-loop mean
    reward over every run (variant × seed) and its percentile bootstrap interval over runs,
    with the points themselves (for the scatter figure). A negative ρ: lower MSE, more
    reward. Resampling runs treats them as independent, which runs of one variant (or one
    seed) are not quite: the interval is descriptive."""
    points = [
        {"variant": name, "seed": r["seed"], "mse": r["mse"], "reward": r["reward"]}
        for name, per_seed in results.items()
        for r in per_seed
    ]
    rho = spearman_bootstrap(
        np.array([p["mse"] for p in points], float),
        np.array([p["reward"] for p in points], float),
        resamples=RHO_RESAMPLES,
        seed=RHO_SEED,
    )
    return {**rho.as_dict(), "variants": len(results), "points": points}


def _paired(rows: list[dict], reference: dict[int, dict]) -> dict:
    """Per metric, the t interval of the per-seed differences rows − reference."""
    pairs = [(r, reference[r["seed"]]) for r in rows if r["seed"] in reference]
    return {
        key: paired_difference(
            np.array([a[key] for a, _ in pairs], float),
            np.array([b[key] for _, b in pairs], float),
        ).as_dict()
        for key in METRICS
    }
