"""`gazedrive evaluate`: every comparison of the paper and more, into one results.json.

Reads a reproduction folder (``data/`` from collect → salmaps, ``runs/seed_<s>/`` with the
five trained runs per seed) and writes ``eval/results.json`` and ``eval/samples.npz``:

- offline: Table 1 (eq. 6 per action and mean) on the held-out test episodes, per seed,
  with 95 % bootstrap intervals over seeds and paired differences against Model1;
- saliency: NSS, CC, KLD, SIM, AUC-Judd of RoadSal and Net1 on test frames with gaze,
  beside the uniform, centre-prior and mean-training-map baselines; Net1's kept pixels;
- closed loop: each driver on K held-out tracks (reward, lap fraction, time off road,
  laps finished), the oracle as the reference row; with ``shift``, every driver again on the
  same tracks under each visual shift (:mod:`gazedrive.sim.shifts`), and the drop from its
  clean drives, paired by track and seed.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from gazedrive.config import StageConfig
from gazedrive.data.reader import DatasetReader
from gazedrive.data.reproduction import require_reproduction
from gazedrive.data.salmaps import SalmapsReader
from gazedrive.errors import GazedriveError
from gazedrive.eval import saliency_eval
from gazedrive.eval.closed_loop import drive_specs, held_out_seeds
from gazedrive.eval.offline import ACTIONS, evaluate_run
from gazedrive.eval.stats import bootstrap_ci, paired_difference
from gazedrive.io import atomic_path, write_json
from gazedrive.models.pipeline import Pipeline
from gazedrive.parallel import require_ray, workers_field
from gazedrive.sim.lockstep import Job, run_jobs
from gazedrive.sim.oracles import dataset_oracle
from gazedrive.sim.shifts import SHIFTS, shift_variants, variant_name
from gazedrive.train.policy import policy_for

DRIVERS = {"Model1": "model1", "Model2": "model2", "Model3": "model3"}
# The driving section (beyond the paper): the same drivers given the speed, after DAgger.
DRIVING = {
    "Model1 speed+DAgger": "model1_dagger",
    "Model2 speed+DAgger": "model2_dagger",
    "Model3 speed+DAgger": "model3_dagger",
}
ATTENTION = {"RoadSal": "roadsal", "Net1": "net1", "SalFCN": "salfcn"}  # SalFCN: where trained
PAPER_TABLE1 = {"Model1": 0.01369, "Model2": 0.01145, "Model3": 0.034}
CLOSED_LOOP_BACKENDS = ("torch", "onnx")  # exact ones only: int8 changes the actions


@dataclass(frozen=True)
class EvaluateConfig(StageConfig):
    closed_loop_tracks: int = field(
        default=5, metadata={"help": "held-out tracks driven in closed loop", "positive": True}
    )
    closed_loop_steps: int = field(
        default=1000, metadata={"help": "step limit per closed-loop drive", "positive": True}
    )
    driving_tracks: int = field(
        default=20,
        metadata={
            "help": "held-out tracks for the driving section's drivers (speed + DAgger) and "
            "the oracle; the paper's drivers drive the first --tracks of them",
            "positive": True,
        },
    )
    workers: int = workers_field("parallel closed-loop processes (the drives do not depend on it)")
    backend: str = field(
        default="torch",
        metadata={
            "help": "the drivers' closed-loop backend: torch (fp32, the reference) or onnx "
            "(ONNX Runtime fp32: ~1.4x faster per frame on 2 AVX2 cores, each run checked "
            "within 1e-5 of torch's actions first; its last bits differ, and 1000-step "
            "drives amplify that, so compare runs on one backend)",
            "choices": CLOSED_LOOP_BACKENDS,
        },
    )
    saliency_stride: int = field(
        default=5,
        metadata={
            "help": "score every n-th held-out frame for saliency metrics (neighbours are "
            "near-copies)",
            "positive": True,
        },
    )
    samples: int = field(
        default=4,
        metadata={"help": "held-out frames kept for the report's attention figure"},
    )
    shift: tuple[str, ...] = field(
        default=(),
        metadata={
            "help": "visual shifts to drive every driver under as well, each a variant "
            f"beside clean driving: {', '.join(SHIFTS)}; a+b composes two into one variant, "
            "all stands for each one on its own (gazedrive.sim.shifts; the physics is "
            "untouched); results.json's closed_loop.shifts gives reward and laps under each "
            "and the drop from clean, paired by track and seed",
            "metavar": "NAME",
        },
    )

    def __post_init__(self) -> None:
        shift_variants(self.shift)  # an unknown name fails here, in one line


def discover_runs(runs_root: Path) -> dict[int, dict[str, Path]]:
    """{seed: {"roadsal": path, "model1": path, ...}} of the complete runs found."""
    found: dict[int, dict[str, Path]] = {}
    for folder in sorted(runs_root.glob("seed_*")):
        match = re.fullmatch(r"seed_(\d+)", folder.name)
        if not match:
            continue
        runs = {p.name: p for p in folder.iterdir() if (p / "weights.safetensors").is_file()}
        if runs:
            found[int(match.group(1))] = runs
    if not found:
        raise GazedriveError(
            f"{runs_root}: no trained runs (expected seed_<n>/<model>/weights.safetensors)"
        )
    return found


def _ci_rows(per_seed: list[dict], keys) -> dict:
    return {k: bootstrap_ci([r[k] for r in per_seed]).as_dict() for k in keys}


def offline(reader: DatasetReader, runs: dict[int, dict[str, Path]], test: list[int]) -> dict:
    table: dict[str, dict] = {}
    for name, folder in DRIVERS.items():
        per_seed = [
            {"seed": s, **evaluate_run(r[folder], reader, test)}
            for s, r in sorted(runs.items())
            if folder in r
        ]
        if per_seed:
            keys = (*ACTIONS, "mean")
            if all("oracle_mean" in r for r in per_seed):  # a person's labels: + the oracle's
                keys += tuple(f"oracle_{k}" for k in keys)
            table[name] = {"per_seed": per_seed, "ci": _ci_rows(per_seed, keys)}
    paired = {}
    if "Model1" in table:
        base = {r["seed"]: r["mean"] for r in table["Model1"]["per_seed"]}
        for other in ("Model2", "Model3"):
            if other in table:
                rows = [r for r in table[other]["per_seed"] if r["seed"] in base]
                a = [r["mean"] for r in rows]
                b = [base[r["seed"]] for r in rows]
                if rows:
                    paired[f"{other} - Model1"] = paired_difference(a, b).as_dict()
    return {"table": table, "paired": paired, "test_episodes": test}


def saliency(
    reader: DatasetReader,
    salmaps: SalmapsReader,
    runs: dict[int, dict[str, Path]],
    test: list[int],
    train: list[int],
    config: EvaluateConfig,
) -> tuple[dict, dict]:
    # Every saliency_stride-th test frame with gaze, picked while reading: a large test set
    # is never held whole.
    frames, maps, fix = saliency_eval.ground_truth(reader, salmaps, test, config.saliency_stride)
    hud = reader.dataset_info.hud_rows
    results = {"frames": len(maps), "models": {}, "baselines": {}}
    results["baselines"] = saliency_eval.baseline_scores(
        maps, fix, saliency_eval.mean_training_map(salmaps, train)
    )
    pick = np.linspace(0, len(frames) - 1, config.samples).round().astype(int)
    samples = {"frames": frames[pick], "gaze_maps": maps[pick], "fixations": fix[pick]}
    for name, folder in ATTENTION.items():
        per_seed = []
        for seed, r in sorted(runs.items()):
            if folder not in r:
                continue
            pred = saliency_eval.attention_maps(r[folder], frames, hud)
            row = {"seed": seed, **saliency_eval.score_maps(pred, maps, fix)}
            row["kept_fraction"] = float((pred > 0.5).mean())
            per_seed.append(row)
            if name.lower() not in samples:
                samples[name.lower()] = pred[pick]
        if per_seed:
            keys = [k for k in per_seed[0] if k != "seed"]
            results["models"][name] = {"per_seed": per_seed, "ci": _ci_rows(per_seed, keys)}
    return results, samples


def closed_loop(
    runs: dict[int, dict[str, Path]],
    config: EvaluateConfig,
    camera: str,
    frame_size: int,
    ray: str | None = None,
    collect: dict | None = None,
) -> dict:
    """Every driver (and the oracle) on held-out tracks, seeing ``camera``'s frames: the
    paper's drivers on ``closed_loop_tracks`` of them, the driving section's drivers (and
    the oracle) on ``driving_tracks`` (20 by default: a lap score needs many tracks). The
    oracle is the one the dataset's ``collect`` config names (the expert of the data)."""
    driving = any(folder in r for r in runs.values() for folder in DRIVING.values())
    n_oracle = max(config.closed_loop_tracks, config.driving_tracks if driving else 0)
    seeds = held_out_seeds(n_oracle)
    steps = config.closed_loop_steps
    out = {
        "track_seeds": seeds,
        "max_steps": steps,
        "drivers": {},
        "camera": camera,
        "frame_size": frame_size,
    }
    # Every (driver, seed) and the oracle in one pool: the workers stay busy across drivers.
    keys: list[tuple[str, int | None]] = [("Oracle", None)]
    jobs: list[Job] = [(drive_specs(seeds, steps), None)]
    for name, folder in {**DRIVERS, **DRIVING}.items():
        tracks = seeds[: config.driving_tracks if name in DRIVING else config.closed_loop_tracks]
        for seed, r in sorted(runs.items()):
            if folder in r:
                keys.append((name, seed))
                jobs.append((drive_specs(tracks, steps), policy_for(r[folder], config.backend)))
    # The same drivers on the same tracks under each shift, queued in the same pool.
    variants = shift_variants(config.shift)
    shifted: list[tuple[str, str, int]] = []
    drivers = list(zip(keys[1:], jobs[1:], strict=True))  # not the oracle: it reads the state
    for variant in variants:
        for (name, seed), (specs, make_policy) in drivers:
            shifted.append((variant_name(variant), name, seed))
            jobs.append((drive_specs([s.seed for s in specs], steps, variant), make_policy))
    oracle_name, oracle_params = dataset_oracle(collect)
    results = run_jobs(
        jobs,
        camera,
        frame_size,
        config.workers,
        oracle=oracle_params,
        ray=ray,
        desc="closed loop",
        oracle_name=oracle_name,
    )
    results, shifted_results = results[: len(keys)], results[len(keys) :]
    for (name, seed), drives in zip(keys, results, strict=True):
        if seed is None:
            out["drivers"][name] = {
                "per_seed": [{"seed": None, **_mean(drives)}],
                "drives": drives,
                "tracks": len(drives),
            }
            continue
        entry = out["drivers"].setdefault(name, {"per_seed": [], "tracks": len(drives)})
        entry["per_seed"].append({"seed": seed, **_mean(drives), "drives": drives})
    for name, entry in out["drivers"].items():
        if name != "Oracle":
            keys_ci = ("reward", "lap_fraction", "off_road_fraction", "laps_finished")
            entry["ci"] = _ci_rows(entry["per_seed"], keys_ci)
    if variants:
        clean = dict(zip(keys, results, strict=True))
        out["shifts"] = _shift_section(variants, shifted, shifted_results, clean)
    return out


def _shift_section(
    variants: list[tuple[str, ...]],
    keys: list[tuple[str, str, int]],
    results: list[list[dict]],
    clean: dict[tuple[str, int | None], list[dict]],
) -> dict:
    """Per variant and driver: reward and laps under the shift per training seed, and the
    drop from the same driver's clean drives on the same tracks (clean − shifted: positive
    is worse under the shift), per track, per seed and over every (seed, track) pair (t
    interval). The oracle is left out: it reads the state, so a shift cannot change it."""
    section: dict = {
        "variants": {variant_name(v): list(v) for v in variants},
        "note": "drop = clean - shifted, paired by track and training seed; the oracle reads "
        "the state and drives the same under any shift (tested), so it has no row",
        "results": {},
    }
    for (variant, name, seed), drives in zip(keys, results, strict=True):
        before = clean[(name, seed)]
        by_track = [
            {
                "track": a["seed"],
                "reward": a["reward"],
                "clean_reward": b["reward"],
                "reward_drop": b["reward"] - a["reward"],
                "lap_finished": a["lap_finished"],
                "clean_lap_finished": b["lap_finished"],
                "laps_drop": float(b["lap_finished"]) - float(a["lap_finished"]),
            }
            for a, b in zip(drives, before, strict=True)
        ]
        mean, clean_mean = _mean(drives), _mean(before)
        row = {
            "seed": seed,
            **mean,
            "reward_drop": clean_mean["reward"] - mean["reward"],
            "laps_drop": clean_mean["laps_finished"] - mean["laps_finished"],
            "by_track": by_track,
            "drives": drives,
        }
        drivers = section["results"].setdefault(variant, {"drivers": {}})["drivers"]
        drivers.setdefault(name, {"per_seed": [], "tracks": len(drives)})["per_seed"].append(row)
    for variant in section["results"].values():
        for entry in variant["drivers"].values():
            rows = entry["per_seed"]
            keys_ci = ("reward", "laps_finished", "reward_drop", "laps_drop")
            entry["ci"] = _ci_rows(rows, keys_ci)
            pairs = [t for r in rows for t in r["by_track"]]
            entry["paired_drop"] = {
                "reward": paired_difference(
                    [t["clean_reward"] for t in pairs], [t["reward"] for t in pairs]
                ).as_dict(),
                "laps_finished": paired_difference(
                    [float(t["clean_lap_finished"]) for t in pairs],
                    [float(t["lap_finished"]) for t in pairs],
                ).as_dict(),
            }
    return section


def _mean(drives: list[dict]) -> dict:
    """One driver's drives summed up; ``reward_std`` is the standard deviation over its
    tracks (population, ddof 0), the ± of published CarRacing results."""
    return {
        "reward": float(np.mean([d["reward"] for d in drives])),
        "reward_std": float(np.std([d["reward"] for d in drives])),
        "lap_fraction": float(np.mean([d["lap_fraction"] for d in drives])),
        "off_road_fraction": float(np.mean([d["off_road_fraction"] for d in drives])),
        "laps_finished": float(np.mean([d["lap_finished"] for d in drives])),
    }


def evaluate_all(
    root: str | Path, config: EvaluateConfig | None = None, ray: str | None = None
) -> dict:
    """Evaluate the reproduction folder ``root``; write root/eval/{results.json, samples.npz}.
    ``ray`` (auto, an address or local) drives the closed loop on a Ray cluster."""
    config = config or EvaluateConfig()
    if ray is not None:
        require_ray()  # before the offline part, not after it
    root = require_reproduction(root, "evaluate")
    reader = DatasetReader(root / "data")
    runs = discover_runs(root / "runs")
    test = reader.episode_indices("test")
    if not test:
        raise GazedriveError(f"{reader.root}: no test episodes (every fifth episode is one)")
    train = reader.episode_indices("train")
    torch.set_num_threads(max(1, torch.get_num_threads()))
    results = {"config": config.to_dict(), "paper_table1": PAPER_TABLE1, "seeds": sorted(runs)}
    results["offline"] = offline(reader, runs, test)
    salmaps = SalmapsReader(reader.root)
    results["saliency"], samples = saliency(reader, salmaps, runs, test, train, config)
    samples.update(_driver_inputs(runs, samples["frames"]))
    info = reader.dataset_info
    results["closed_loop"] = closed_loop(
        runs, config, info.camera, info.height, ray, collect=info.collect
    )
    out = root / "eval"
    write_json(out / "results.json", results)
    with atomic_path(out / "samples.npz") as tmp:
        np.savez_compressed(tmp, **samples)
    return results


def _driver_inputs(runs: dict[int, dict[str, Path]], frames: np.ndarray) -> dict:
    """What Model2 and Model3 of the first seed see for the sample frames (for the figures)."""
    first = runs[min(runs)]
    inputs = {}
    for name in ("model2", "model3"):
        if name in first:
            pipeline = Pipeline.from_run(first[name])
            with torch.inference_mode():
                x = pipeline.model_input(torch.from_numpy(np.ascontiguousarray(frames)))
            inputs[f"{name}_input"] = x.permute(0, 2, 3, 1).clamp(0, 1).numpy()
    return inputs
