"""The fusion study's numbers from its runs' rows: what ``study.json`` holds.

Per variant: each metric's mean and 95 % Student t interval over training seeds, the paired
difference to Model1 (same seed) with its two-sided paired t p-value, and the reward as
published CarRacing results give it: mean ± std over the drives, every (seed, track) drive
of the variant pooled. Per visual shift: reward and laps under it, the drop from clean
(clean − shifted, paired by seed and track) and the paired difference to Model1 under the
shift. Every paired comparison the table calls (variant − Model1 per metric, clean and per
shift, and the perfect-gaze bounds) is corrected together with Holm–Bonferroni: a study of
12 variants makes some 36 clean comparisons, and at α = 0.05 each, two would come out
"significant" by chance alone.

A row (one run, as :func:`gazedrive.study.fusion_eval.study_row` makes it) holds the seed,
``mse``, ``reward``, ``lap_fraction``, ``laps_finished`` (laps finished of the ``tracks``
driven), and where driven the per-track ``track_rewards`` / ``track_laps`` and ``shifts``
(shift name → the same closed-loop keys under that shift).
"""

from __future__ import annotations

from dataclasses import asdict
from typing import Any

import numpy as np

from gazedrive.eval.rank_correlation import spearman_bootstrap
from gazedrive.eval.stats import holm, paired_difference, paired_p_value, t_interval
from gazedrive.models.attention import TRAINING_ONLY_FUSIONS

BASELINE = "Model1"
METRICS = ("mse", "reward", "lap_fraction", "laps_finished")
# The metrics a shift changes (the offline MSE is of the test episodes: no drive, no shift).
SHIFT_METRICS = ("reward", "lap_fraction", "laps_finished")
# The metrics the table calls better or worse: each comparison, Holm-corrected.
CALLED = ("mse", "reward", "laps_finished")
SHIFT_CALLED = ("reward", "laps_finished")
ALPHA = 0.05
MIN_CALL_SEEDS = 3  # fewer seeds: no call (a t test on 2 differences has 1 degree of freedom)
MAP_RUNS = ("roadsal", "autotasksal", "salfcn")  # the attention nets' maps (fusion.MAP_RUNS)
# The bootstrap of ρ(offline MSE, reward): resamples and seed, fixed so a rerun gives the
# same interval.
RHO_RESAMPLES, RHO_SEED = 10_000, 0


def summarise_study(
    results: dict[str, list[dict]],
    config: Any,
    rows: list | None = None,
    dagger: dict | None = None,
    progress: dict | None = None,
    precision: str | None = None,
) -> dict:
    """Per variant: the seeds' rows, mean and t interval per metric, paired difference to
    Model1 (same seeds). ``bounds``: for each fusion studied with both the true gaze map and
    an attention net's map, the paired difference true gaze − net (how much the perfect map
    would add: the attention model's share of the gap). ``shifts``: per visual shift of
    ``config.shift``, the same under the shift and the drop from clean. ``holm``: how many
    comparisons were corrected together. Variants with no run yet are left out (a partial
    study: ``progress`` says how far it got); ``dagger``: the DAgger settings, when used."""
    results = {name: per_seed for name, per_seed in results.items() if per_seed}
    base = {r["seed"]: r for r in results.get(BASELINE, [])}
    table = {}
    for name, per_seed in results.items():
        entry: dict[str, Any] = {"per_seed": per_seed}
        for key in METRICS:
            entry[key] = t_interval(np.array([r[key] for r in per_seed], float)).as_dict()
        entry["reward_tracks"] = over_drives([r.get("track_rewards") for r in per_seed])
        if name != BASELINE and _common(per_seed, base):
            entry["minus_model1"] = _paired(per_seed, base, METRICS)
        table[name] = entry
    bounds = {}
    for bound in rows or []:
        if bound.options.get("input") != "gaze" or bound.options["fusion"] in TRAINING_ONLY_FUSIONS:
            continue
        for net in rows:
            same_fusion = net.options.get("fusion") == bound.options["fusion"]
            if same_fusion and net.options["input"] in MAP_RUNS:
                net_rows = {r["seed"]: r for r in results.get(net.name, [])}
                if _common(results.get(bound.name, []), net_rows):
                    pair = _paired(results[bound.name], net_rows, METRICS)
                    bounds[f"{bound.name} − {net.name}"] = pair
    # The drivers' training precision (the study's settings: decided once, at its start).
    precision_entry = {} if precision is None else {"precision": precision}
    summary = {
        "config": {**asdict(config), **precision_entry},
        "seeds": config.seeds,
        "dagger": dagger,
        "progress": progress,
        "table": table,
        "bounds": bounds,
        "shifts": shift_summary(results, getattr(config, "shift", ())),
        "mse_vs_reward": mse_vs_reward(results),
    }
    summary["holm"] = correct(summary)
    return summary


def shift_summary(results: dict[str, list[dict]], shifts: tuple[str, ...]) -> dict:
    """Per shift variant (``shift_variants`` order, names as ``variant_name`` gives them)
    and study variant: reward and laps under the shift (t over seeds; mean ± std over
    drives), the drop from clean — per drive, paired by seed and track (``reward``), and
    per seed (every metric) — and the paired difference to Model1 under the shift."""
    from gazedrive.sim.shifts import shift_variants, variant_name

    section: dict[str, dict] = {}
    for variant in shift_variants(shifts):
        name = variant_name(variant)
        under = {
            study: [
                {"seed": r["seed"], **r["shifts"][name]}
                for r in per_seed
                if name in r.get("shifts", {})
            ]
            for study, per_seed in results.items()
        }
        base = {r["seed"]: r for r in under.get(BASELINE, [])}
        entries = {}
        for study, per_seed in under.items():
            if not per_seed:
                continue
            clean = {r["seed"]: r for r in results[study]}
            # The per-track rewards stay in the rows (table → per_seed → shifts): once.
            shown = [{k: r[k] for k in ("seed", *SHIFT_METRICS)} for r in per_seed]
            entry: dict[str, Any] = {"per_seed": shown}
            for key in SHIFT_METRICS:
                entry[key] = t_interval(np.array([r[key] for r in per_seed], float)).as_dict()
            entry["reward_tracks"] = over_drives([r.get("track_rewards") for r in per_seed])
            # Paired with the clean drives of the same tracks (the row's ``clean``: the first
            # ones, under --shift-tracks; rows written before it kept them drove them all).
            entry["drop"] = _paired(
                [{**r.get("clean", clean[r["seed"]]), "seed": r["seed"]} for r in per_seed],
                {r["seed"]: r for r in per_seed},
                SHIFT_METRICS,
            )
            entry["drop_per_drive"] = _drop_per_drive(per_seed, clean)
            if study != BASELINE and _common(per_seed, base):
                entry["minus_model1"] = _paired(per_seed, base, SHIFT_METRICS)
            entries[study] = entry
        if entries:
            section[name] = {"shifts": list(variant), "variants": entries}
    return section


def _drop_per_drive(per_seed: list[dict], clean: dict[int, dict]) -> dict | None:
    """clean − shifted reward over every (seed, track) pair (t interval over drives);
    None where a row lacks its per-track rewards (a study written before they were kept)."""
    a, b = [], []
    for row in per_seed:
        shifted, before = row.get("track_rewards"), clean[row["seed"]].get("track_rewards")
        if shifted is None or before is None:
            return None
        a += before[: len(shifted)]  # the shift's tracks are the first held-out ones
        b += shifted
    return {"reward": paired_difference(np.array(a), np.array(b)).as_dict()}


def over_drives(track_rewards: list[list[float] | None]) -> dict | None:
    """CarRacing's protocol: mean ± std of the reward over every drive (each seed's tracks
    pooled; std as numpy's, ddof 0, as published CarRacing scores give it); None where a
    run's per-track rewards are missing (a study written before they were kept)."""
    if not track_rewards or any(t is None for t in track_rewards):
        return None
    pooled = np.array([x for t in track_rewards for x in t], float)
    return {"mean": float(pooled.mean()), "std": float(pooled.std()), "n": int(pooled.size)}


def correct(summary: dict) -> dict:
    """Holm–Bonferroni over every paired comparison the table calls (variant − Model1 per
    metric, clean and per shift, and the bounds) with ≥ 3 seeds; writes each one's
    ``p_holm`` beside its ``p`` and returns how many were corrected together."""
    family = []
    for entry in summary["table"].values():
        family += [entry["minus_model1"][k] for k in CALLED if "minus_model1" in entry]
    for diff in summary["bounds"].values():
        family += [diff[k] for k in CALLED]
    for shift in summary["shifts"].values():
        for entry in shift["variants"].values():
            family += [entry["minus_model1"][k] for k in SHIFT_CALLED if "minus_model1" in entry]
    called = [d for d in family if d["n"] >= MIN_CALL_SEEDS and d.get("p") is not None]
    for diff, adjusted in zip(called, holm([d["p"] for d in called]), strict=True):
        diff["p_holm"] = adjusted
    return {"comparisons": len(called), "alpha": ALPHA, "min_seeds": MIN_CALL_SEEDS}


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


def _common(rows: list[dict], reference: dict[int, dict]) -> bool:
    return any(r["seed"] in reference for r in rows)


def _paired(rows: list[dict], reference: dict[int, dict], metrics: tuple[str, ...]) -> dict:
    """Per metric, the t interval of the per-seed differences rows − reference and the
    two-sided paired t p-value (None with one pair)."""
    pairs = [(r, reference[r["seed"]]) for r in rows if r["seed"] in reference]
    out = {}
    for key in metrics:
        a = np.array([a[key] for a, _ in pairs], float)
        b = np.array([b[key] for _, b in pairs], float)
        out[key] = {**paired_difference(a, b).as_dict(), "p": paired_p_value(a, b)}
    return out
