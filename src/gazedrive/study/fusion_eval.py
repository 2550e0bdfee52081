"""One fusion-study run's evaluation, computed once and kept beside it in ``study_eval.json``.

The file holds the evaluated driver's offline MSE (eq. 6 on the test episodes), its clean
closed-loop summary and every drive (each held-out track's reward and lap: what CarRacing's
mean ± std over tracks and the drops paired by track are computed from, without driving
again), and under ``shifts`` the same per visual shift it was driven under::

    {"dagger": false, "mse": ..., "reward": ..., "lap_fraction": ..., "laps_finished": ...,
     "tracks": 20, "max_steps": 1000, "drives": [{"seed": 900000, "reward": ...}, ...],
     "shifts": {"blur": {"reward": ..., ..., "drives": [...]}, ...}}

Every drive in it is of the closed-loop sizes it records (tracks, max_steps): a study with
other sizes drives the run again, clean and shifted (the offline MSE does not depend on
them and is kept); a study with more shifts drives only the shifts the file lacks, and one
with another ``--shift-tracks`` (each shift is driven on the first N held-out tracks,
recorded as the shift's ``tracks``) drives its shifts again. The drives still to do are
queued on one pool (:func:`gazedrive.sim.lockstep.run_jobs`): the shifts together, and with
the clean drives where those are to do as well (a file of other sizes, or one written
before it kept its drives, which a clean-only study reads as it is).
"""

from __future__ import annotations

from pathlib import Path

from gazedrive.eval.closed_loop import drive_specs, held_out_seeds, summarise
from gazedrive.eval.offline import evaluate_run
from gazedrive.io import read_json, write_json
from gazedrive.sim.lockstep import run_jobs
from gazedrive.sim.shifts import variant_name
from gazedrive.train.policy import policy_for

EVAL_FILE = "study_eval.json"
# The closed-loop sizes a run's study_eval.json was driven with.
EVAL_SETTINGS = ("tracks", "max_steps")
CLOSED_KEYS = ("reward", "lap_fraction", "laps_finished", "tracks")


def evaluated(
    run: Path,
    driver: Path,
    reader,
    test: list[int],
    config,
    shifts: list[tuple[str, ...]] = (),
    legacy: dict | None = None,
) -> dict:
    """The evaluation of ``driver`` (the run itself, or its DAgger folder under ``--dagger``)
    kept in ``run/study_eval.json``, with whatever it lacks driven first: the clean drives
    when missing or of other sizes than ``config``'s, and each of ``shifts`` not in it.
    ``legacy``: what a file written before it recorded a setting was made with."""
    cache = run / EVAL_FILE
    kept = read_json(cache, "a study evaluation") if cache.is_file() else {}
    if kept.get("dagger", False) != config.dagger:  # another driver's numbers: none kept
        kept = {}
    driven = {**(legacy or {}), **kept}
    same_sizes = all(driven.get(k) == getattr(config, k) for k in EVAL_SETTINGS)
    # Shifted drives of another --shift-tracks are redone; those of the asked size are kept.
    shift_tracks = shift_track_count(config)
    done = {
        name: entry
        for name, entry in (kept.get("shifts", {}) if kept and same_sizes else {}).items()
        if entry.get("tracks") == shift_tracks
    }
    todo = [v for v in shifts if variant_name(v) not in done]
    # A file written before the drives were kept still gives the clean numbers (its table
    # has no per-track columns); the drops from clean need them: driven again with the shifts.
    clean = bool(kept) and same_sizes and ("drives" in kept or not todo)
    if clean and not todo:
        return kept
    seeds = held_out_seeds(config.tracks)
    make_policy = policy_for(driver)
    jobs = [] if clean else [(drive_specs(seeds, config.max_steps), make_policy)]
    shifted_seeds = seeds[:shift_tracks]
    jobs += [(drive_specs(shifted_seeds, config.max_steps, v), make_policy) for v in todo]
    info = reader.dataset_info
    results = run_jobs(
        jobs, info.camera, info.width, config.workers, progress=False, desc="study closed loop"
    )
    if clean:
        row = dict(kept)
    else:
        mse = kept["mse"] if "mse" in kept else evaluate_run(driver, reader, test)["mean"]
        drives = results.pop(0)
        row = {
            "dagger": config.dagger,
            "mse": mse,
            **_closed(drives),
            "max_steps": config.max_steps,
            "drives": drives,
        }
    row["shifts"] = {
        **done,
        **{
            variant_name(v): {**_closed(d), "drives": d} for v, d in zip(todo, results, strict=True)
        },
    }
    write_json(cache, row)
    return row


def shift_track_count(config) -> int:
    """How many held-out tracks each shift is driven on: the first ``shift_tracks`` (0: all
    of ``tracks``)."""
    return config.shift_tracks or config.tracks


def study_row(seed: int, evaluation: dict, shifts: list[tuple[str, ...]], legacy: dict) -> dict:
    """What the study's table keeps of a run's evaluation: its numbers and per-track rewards
    and laps, clean and under each of ``shifts`` it was driven under (not the whole drives).
    Each shift's ``clean`` is the clean drives' numbers on the tracks that shift was driven
    on (the first ones: all of them, or ``--shift-tracks``'), which its drop is paired with."""
    row = {"seed": seed, "mse": evaluation["mse"]}
    row.update({k: evaluation[k] for k in CLOSED_KEYS})
    row["max_steps"] = evaluation.get("max_steps", legacy.get("max_steps"))
    row.update(_per_track(evaluation))
    kept = evaluation.get("shifts", {})
    row["shifts"] = {}
    for v in shifts:
        if variant_name(v) not in kept:
            continue
        under = kept[variant_name(v)]
        entry = {**{k: under[k] for k in CLOSED_KEYS}, **_per_track(under)}
        if "drives" in evaluation:
            entry["clean"] = _closed(evaluation["drives"][: under["tracks"]])
        row["shifts"][variant_name(v)] = entry
    return row


def _per_track(evaluation: dict) -> dict:
    """The per-track rewards and laps (in held-out track order); none for a file written
    before it kept its drives."""
    if "drives" not in evaluation:
        return {}
    drives = evaluation["drives"]
    return {
        "track_rewards": [float(d["reward"]) for d in drives],
        "track_laps": [int(d["lap_finished"]) for d in drives],
    }


def _closed(drives: list[dict]) -> dict:
    closed = summarise(drives)
    return {k: closed[k] for k in CLOSED_KEYS}
