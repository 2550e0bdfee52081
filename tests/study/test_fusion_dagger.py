"""`gazedrive study fusion --dagger --shift` (issue 28, items 1, 4, 5, 7): every run DAgger'd
with the reproduction's settings and evaluated after it, driven again under visual shifts,
the reward as CarRacing gives it, and the table's calls Holm-corrected; on a tiny
reproduction (the test scale's DAgger: 1 round of 1 drive of 40 steps)."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import shutil

import numpy as np
import pandas as pd
import pytest
from scipy.stats import ttest_rel

from fixtures.training import salmaps_dataset, trained
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.eval.closed_loop import evaluate_closed_loop, held_out_seeds
from gazedrive.eval.offline import evaluate_run
from gazedrive.io import write_json
from gazedrive.report.document import Document
from gazedrive.report.run_sections import study_section
from gazedrive.report.study_table import study_markdown
from gazedrive.reproduce.scales import SCALES
from gazedrive.study.dagger_settings import study_dagger
from gazedrive.study.fusion import FusionStudyConfig, study_fusion, summarise_study, variants
from gazedrive.train.dagger_config import DaggerConfig
from gazedrive.train.policy import policy_for

TINY = {
    "seeds": 1,
    "epochs": 1,
    "fusions": (),
    "rows": ("multiply:roadsal",),
    "tracks": 1,
    "max_steps": 30,
    "workers": 1,
}
RUNS = ("model1", "multiply_roadsal")
# The test scale's DAgger (1 round of 1 drive of 40 steps, 1 epoch) without its per-round
# validation drive: two drives fewer per run, same code path.
SCALE = dataclasses.replace(SCALES["test"], dagger_curve_tracks=0)


@pytest.fixture(scope="module")
def reproduction(tiny_dataset, tmp_path_factory):
    """A reproduction folder as `gazedrive reproduce --scale test` lays it out: data/,
    runs/seed_0/roadsal and reproduce.json recording its scale (whose DAgger settings the
    study takes)."""
    data = salmaps_dataset(tiny_dataset, tmp_path_factory)
    root = tmp_path_factory.mktemp("repro_dagger")
    (root / "runs" / "seed_0").mkdir(parents=True)
    os.symlink(data, root / "data")
    os.symlink(trained("roadsal", data, tmp_path_factory), root / "runs" / "seed_0" / "roadsal")
    write_json(root / "reproduce.json", {"scale": SCALE.to_dict()})
    return root


@pytest.fixture(scope="module")
def dagger_study(reproduction, tmp_path_factory):
    out = tmp_path_factory.mktemp("dagger_study") / "study"
    config = FusionStudyConfig(**TINY, dagger=True)
    return out, config, study_fusion(reproduction, out, config, progress=False)


def dagger_tracks(run) -> list[int]:
    """The track seeds a run's DAgger drove (its aggregated dataset's DAgger episodes)."""
    episodes = pd.read_parquet(run / "dagger" / "data" / "meta" / "episodes.parquet")
    return sorted(int(s) for s in episodes[episodes["source"] == "dagger"]["seed"])


def check_daggered(reproduction, out, summary, seeds: int) -> dict:
    """Every run of the study was DAgger'd with the reproduction's settings and its training
    seed, and its evaluation is of the DAgger'd driver; the DAgger tracks of each run."""
    expected = {
        "rounds": SCALE.dagger_rounds,
        "drives_per_round": SCALE.dagger_drives,
        "max_steps": SCALE.dagger_steps,
        "epochs_per_round": SCALE.dagger_epochs,
        "curve_tracks": SCALE.dagger_curve_tracks,
    }
    assert {k: summary["dagger"]["settings"][k] for k in expected} == expected
    saved = json.loads((out / "config.json").read_text())
    assert saved["dagger"] is True and saved["dagger_settings"] == summary["dagger"]["settings"]
    reader = DatasetReader(reproduction / "data")
    test = reader.episode_indices("test")
    tracks = {}
    for seed in range(seeds):
        for name in RUNS:
            run = out / f"seed_{seed}" / name
            state = json.loads((run / "dagger" / "dagger.json").read_text())
            assert state["config"]["seed"] == seed and len(state["rounds"]) == 2
            assert {k: state["config"][k] for k in expected} == expected
            # The evaluation is of the DAgger'd driver, not of the trained one.
            kept = json.loads((run / "study_eval.json").read_text())
            daggered = evaluate_run(run / "dagger", reader, test)["mean"]
            assert kept["mse"] == pytest.approx(daggered, rel=1e-6)
            assert kept["mse"] != pytest.approx(evaluate_run(run, reader, test)["mean"], rel=1e-6)
            tracks[seed, name] = dagger_tracks(run)
        # Paired: the variants of one seed drove the same DAgger tracks.
        assert tracks[seed, "model1"] == tracks[seed, "multiply_roadsal"]
    runs = seeds * len(RUNS)
    assert summary["progress"] == {
        "phase": "clean",
        "runs_done": runs,
        "runs": runs,
        "complete": True,
    }
    return tracks


def test_every_run_is_daggered_with_the_reproductions_settings_and_evaluated_after(
    reproduction, dagger_study
):
    out, config, summary = dagger_study
    check_daggered(reproduction, out, summary, config.seeds)
    reader = DatasetReader(reproduction / "data")
    [drive] = evaluate_closed_loop(
        policy_for(out / "seed_0" / "model1" / "dagger"),
        held_out_seeds(1),
        TINY["max_steps"],
        progress=False,
        camera=reader.dataset_info.camera,
    )
    assert summary["table"]["Model1"]["per_seed"][0]["track_rewards"] == [drive["reward"]]
    text = (out / "study.md").read_text()
    assert "then DAgger (1 round × 1 drive of ≤ 40 steps" in text and "Partial" not in text
    assert "reproduce.json (scale test)" in text


@pytest.mark.slow
def test_each_seed_daggers_on_its_own_tracks(reproduction, tmp_path):
    out = tmp_path / "study"
    config = FusionStudyConfig(**{**TINY, "seeds": 2}, dagger=True)
    summary = study_fusion(reproduction, out, config, progress=False)
    tracks = check_daggered(reproduction, out, summary, 2)
    assert tracks[0, "model1"] != tracks[1, "model1"]
    assert summary["table"]["multiply (RoadSal)"]["minus_model1"]["reward"]["n"] == 2


def test_dagger_toggled_on_an_existing_study_is_refused_in_one_line(reproduction, dagger_study):
    out, _, _ = dagger_study
    saved = (out / "config.json").read_text()
    with pytest.raises(GazedriveError, match=r"--dagger True → False; use the") as refused:
        study_fusion(reproduction, out, FusionStudyConfig(**TINY), progress=False)
    assert "\n" not in str(refused.value) and str(out / "config.json") in str(refused.value)
    assert (out / "config.json").read_text() == saved
    # A study written before --dagger existed ran without it: turning it on is refused too.
    older = tmp = out.parent / "older"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    before = {k: v for k, v in json.loads(saved).items() if not k.startswith("dagger")}
    write_json(older / "config.json", before)
    with pytest.raises(GazedriveError, match=r"--dagger False → True"):
        study_fusion(reproduction, older, FusionStudyConfig(**TINY, dagger=True), progress=False)


def test_shifts_add_rows_keep_the_clean_numbers_and_drop_by_track(reproduction, dagger_study):
    out, _, summary = dagger_study
    weights = [out / "seed_0" / n / d / "weights.safetensors" for n in RUNS for d in ("", "dagger")]
    stamps = [w.stat().st_mtime_ns for w in weights]
    # Model1's study_eval.json as written before it kept its drives: read as it is by a
    # study without shifts (no per-track column for it), driven again clean with the shift.
    kept_file = out / "seed_0" / "model1" / "study_eval.json"
    full = json.loads(kept_file.read_text())
    write_json(kept_file, {k: v for k, v in full.items() if k not in ("drives", "shifts")})
    stamp = kept_file.stat().st_mtime_ns
    older = study_fusion(reproduction, out, FusionStudyConfig(**TINY, dagger=True), progress=False)
    assert (
        kept_file.stat().st_mtime_ns == stamp and older["table"]["Model1"]["reward_tracks"] is None
    )
    assert older["table"]["Model1"]["reward"] == summary["table"]["Model1"]["reward"]
    shifted = study_fusion(
        reproduction, out, FusionStudyConfig(**TINY, dagger=True, shift=("blur",)), progress=False
    )
    assert json.loads(kept_file.read_text())["drives"] == full["drives"]
    for name, entry in summary["table"].items():  # the clean numbers as they were
        again = shifted["table"][name]
        assert [
            {k: r[k] for k in ("mse", "reward", "track_rewards")} for r in again["per_seed"]
        ] == [{k: r[k] for k in ("mse", "reward", "track_rewards")} for r in entry["per_seed"]]
    assert list(shifted["shifts"]) == ["blur"]
    rows = shifted["shifts"]["blur"]["variants"]
    assert list(rows) == ["Model1", "multiply (RoadSal)"]
    for name, folder in (("Model1", "model1"), ("multiply (RoadSal)", "multiply_roadsal")):
        clean, under = [], []
        for seed in range(TINY["seeds"]):
            kept = json.loads((out / f"seed_{seed}" / folder / "study_eval.json").read_text())
            clean += [d["reward"] for d in kept["drives"]]
            under += [d["reward"] for d in kept["shifts"]["blur"]["drives"]]
            assert kept["shifts"]["blur"]["drives"][0]["seed"] == kept["drives"][0]["seed"]
        drop = rows[name]["drop_per_drive"]["reward"]
        assert drop["mean"] == pytest.approx(np.mean(np.subtract(clean, under)))
        assert drop["n"] == TINY["seeds"] * TINY["tracks"]
    assert "Under the shift blur" in (out / "study.md").read_text()
    # Driving again under a shift never trains or DAggers again.
    assert [w.stat().st_mtime_ns for w in weights] == stamps


def test_a_killed_dagger_study_resumes_to_the_same_table(reproduction, dagger_study):
    out, config, summary = dagger_study
    run = out / "seed_0" / "model1"
    (run / "study_eval.json").unlink()
    # Killed while driving DAgger round 1: dagger.json has round 0 only, no round_01 run.
    state_file = run / "dagger" / "dagger.json"
    state = json.loads(state_file.read_text())
    write_json(state_file, {**state, "rounds": state["rounds"][:1]})
    shutil.rmtree(run / "dagger" / "rounds" / "round_01")
    again = study_fusion(reproduction, out, config, progress=False)
    assert again["table"] == summary["table"]
    assert len(json.loads(state_file.read_text())["rounds"]) == 2


def test_the_dagger_settings_come_from_the_reproductions_dagger_run_else_its_scale(tmp_path):
    assert study_dagger(tmp_path).settings == {
        k: v for k, v in DaggerConfig().to_dict().items() if k not in ("seed", "workers")
    }
    quick = SCALES["quick"]
    write_json(tmp_path / "reproduce.json", {"scale": quick.to_dict()})
    from_scale = study_dagger(tmp_path)
    assert (from_scale.settings["rounds"], from_scale.settings["max_steps"]) == (
        quick.dagger_rounds,
        quick.dagger_steps,
    )
    run = DaggerConfig(rounds=5, drives_per_round=2, beta0=0.3, seed=7, workers=2)
    dagger_json = tmp_path / "runs" / "seed_0" / "model1_dagger" / "dagger.json"
    write_json(dagger_json, {"config": run.to_dict(), "rounds": []})
    own = study_dagger(tmp_path)
    assert own.source == str(dagger_json)
    assert (own.settings["rounds"], own.settings["beta0"], "seed" in own.settings) == (
        5,
        0.3,
        False,
    )
    assert own.config(seed=3, workers=1) == DaggerConfig(
        workers=1, rounds=5, drives_per_round=2, beta0=0.3, seed=3
    )
    write_json(dagger_json, {"config": {**run.to_dict(), "rounds": 0}, "rounds": []})
    with pytest.raises(GazedriveError, match=r"model1_dagger/dagger.json: .*rounds"):
        study_dagger(tmp_path)
    with pytest.raises(ValueError, match="seeds must be at most 40 with dagger"):
        FusionStudyConfig(seeds=41, dagger=True)
    assert FusionStudyConfig(seeds=41).seeds == 41  # without DAgger: no such bound
    with pytest.raises(GazedriveError, match="unknown shift 'fog'"):
        FusionStudyConfig(shift=("fog",))


def made_up(rewards: dict[str, list[list[float]]], shift: dict | None = None) -> dict:
    """Rows of a study: per variant, per seed, per-track rewards (laps: reward > 500)."""
    results = {}
    for name, per_seed in rewards.items():
        results[name] = []
        for seed, tracks in enumerate(per_seed):
            laps = [int(r > 500) for r in tracks]
            row = {
                "seed": seed,
                "mse": 0.02 + 0.001 * seed + 0.01 * (name != "Model1"),
                "reward": float(np.mean(tracks)),
                "lap_fraction": 0.5,
                "laps_finished": sum(laps),
                "tracks": len(tracks),
                "track_rewards": tracks,
                "track_laps": laps,
                "shifts": {},
            }
            for s, factor in (shift or {}).items():
                under = [r * factor for r in tracks]
                row["shifts"][s] = {
                    "reward": float(np.mean(under)),
                    "lap_fraction": 0.4,
                    "laps_finished": sum(int(r > 500) for r in under),
                    "tracks": len(tracks),
                    "track_rewards": under,
                    "track_laps": [int(r > 500) for r in under],
                }
            results[name].append(row)
    return results


def test_holm_corrects_every_call_of_the_table_and_the_header_says_how_many():
    config = FusionStudyConfig(seeds=3, fusions=("floor", "channel"), shift=("blur",))
    rewards = {
        "Model1": [[500.0, 520.0], [600.0, 640.0], [700.0, 690.0]],
        "floor (RoadSal)": [[560.0, 580.0], [650.0, 700.0], [760.0, 740.0]],
        "channel (RoadSal)": [[400.0, 700.0], [620.0, 600.0], [650.0, 800.0]],
    }
    summary = summarise_study(made_up(rewards, {"blur": 0.5}), config, variants(config))
    # 2 variants × 3 metrics clean + 2 variants × 2 metrics under blur.
    assert summary["holm"]["comparisons"] == 10
    floor = summary["table"]["floor (RoadSal)"]["minus_model1"]["reward"]
    a = [np.mean(t) for t in rewards["floor (RoadSal)"]]
    b = [np.mean(t) for t in rewards["Model1"]]
    assert floor["p"] == pytest.approx(ttest_rel(a, b).pvalue, rel=1e-9)
    calls = [
        d
        for e in summary["table"].values()
        if "minus_model1" in e
        for d in (e["minus_model1"][k] for k in ("mse", "reward", "laps_finished"))
    ]
    calls += [
        d
        for e in summary["shifts"]["blur"]["variants"].values()
        if "minus_model1" in e
        for d in (e["minus_model1"][k] for k in ("reward", "laps_finished"))
    ]
    p = np.array([d["p"] for d in calls])
    order = np.argsort(p)  # Holm by hand: the k-th smallest × (m − k + 1), running maximum
    by_hand = np.maximum.accumulate(np.minimum(1, (10 - np.arange(10)) * p[order]))
    assert [calls[i]["p_holm"] for i in order] == pytest.approx(list(by_hand))
    text = study_markdown(summary)
    assert "Holm–Bonferroni-adjusted over the 10 comparisons" in text
    # floor's +55 reward at every seed: p = 0.0026 alone, still called after Holm.
    assert f"(better (Holm p={floor['p_holm']:.2g}))" in text and floor["p_holm"] < 0.05
    channel = summary["table"]["channel (RoadSal)"]["minus_model1"]["reward"]
    assert f"(not distinguishable after Holm (p={channel['p_holm']:.2g}))" in text


def test_the_reward_over_drives_and_the_shift_rows_of_the_table(tmp_path):
    config = FusionStudyConfig(seeds=2, fusions=("floor",), shift=("blur",))
    rewards = {
        "Model1": [[500.0, 520.0, 100.0], [600.0, 640.0, 900.0]],
        "floor (RoadSal)": [[560.0, 580.0, 300.0], [650.0, 700.0, 10.0]],
    }
    summary = summarise_study(made_up(rewards, {"blur": 0.5}), config, variants(config))
    pooled = np.array(rewards["floor (RoadSal)"]).ravel()
    over = summary["table"]["floor (RoadSal)"]["reward_tracks"]
    assert over == {
        "mean": pytest.approx(pooled.mean()),
        "std": pytest.approx(pooled.std()),
        "n": 6,
    }
    text = study_markdown(summary)
    assert f"{pooled.mean():.1f} ± {pooled.std():.1f} (6 drives)" in text
    assert "mean ± std over the drives, every (seed, track) drive of the variant pooled" in text
    blur = summary["shifts"]["blur"]["variants"]["floor (RoadSal)"]
    assert blur["drop_per_drive"]["reward"]["mean"] == pytest.approx(np.mean(pooled * 0.5))
    assert blur["drop_per_drive"]["reward"]["n"] == 6
    assert blur["reward"]["mean"] == pytest.approx(np.mean(pooled * 0.5))
    assert "| floor (RoadSal) |" in text.split("Under the shift blur")[1]
    # The report's study section carries the same tables.
    root = tmp_path / "repro"
    write_json(root / "study" / "study.json", summary)
    (tmp_path / "figures").mkdir()
    doc = Document("t")
    study_section(doc, root, tmp_path / "figures")
    report = doc.markdown(tmp_path)
    assert "Under the shift blur" in report and "(6 drives)" in report
    # A study.json written before all this (no Holm, per-track rewards, shifts or progress)
    # still renders, with each call made on its own as it was.
    old = {k: v for k, v in summary.items() if k not in ("holm", "shifts", "progress", "dagger")}
    for entry in old["table"].values():
        del entry["reward_tracks"]
        for diff in entry.get("minus_model1", {}).values():
            diff.pop("p"), diff.pop("p_holm", None)  # 2 seeds: no call, so no p_holm
    text = study_markdown(old)
    assert "no DAgger" in text and "no correction for multiple comparisons" in text
    assert "| — |" in text and "Holm" not in text and "Under the shift" not in text
    # A partial study (one run done) says so, and leaves the variants it has not run out.
    partial = summarise_study(
        {"Model1": made_up(rewards)["Model1"][:1], "floor (RoadSal)": []},
        config,
        variants(config),
        progress={"phase": "clean", "runs_done": 1, "runs": 4, "complete": False},
    )
    assert list(partial["table"]) == ["Model1"]
    assert "Partial: 1 of 4 runs trained and driven clean so far" in study_markdown(partial)


def test_a_study_stopped_between_runs_leaves_the_table_of_the_runs_done(reproduction, tmp_path):
    out = tmp_path / "study"
    # Runs go variant by variant: Model1 over both seeds, then the row that fuses SalFCN's
    # map, which this reproduction never trained: the study stops there, after writing the
    # table of Model1's two seeds.
    rows = ("multiply:salfcn",)
    config = FusionStudyConfig(**{**TINY, "seeds": 2, "rows": rows})
    with pytest.raises(GazedriveError, match="no trained salfcn run"):
        study_fusion(reproduction, out, config, progress=False)
    summary = json.loads((out / "study.json").read_text())
    assert list(summary["table"]) == ["Model1"]
    assert [r["seed"] for r in summary["table"]["Model1"]["per_seed"]] == [0, 1]
    assert summary["progress"] == {"phase": "clean", "runs_done": 2, "runs": 4, "complete": False}
    assert "Partial: 2 of 4 runs trained and driven clean so far" in (out / "study.md").read_text()
    assert not (out / "seed_0" / "multiply_salfcn" / "weights.safetensors").exists()


def test_shifts_on_the_first_tracks_pair_with_those_tracks_clean_drives(
    reproduction, dagger_study, tmp_path
):
    source, _, _ = dagger_study
    out = tmp_path / "study"
    shutil.copytree(source, out, symlinks=True)
    base = {**TINY, "dagger": True, "tracks": 2, "shift": ("blur",)}
    summary = study_fusion(
        reproduction, out, FusionStudyConfig(**base, shift_tracks=1), progress=False
    )
    kept_file = out / "seed_0" / "model1" / "study_eval.json"
    kept = json.loads(kept_file.read_text())
    first = held_out_seeds(2)[0]
    assert [d["seed"] for d in kept["drives"]] == held_out_seeds(2)
    assert [d["seed"] for d in kept["shifts"]["blur"]["drives"]] == [first]
    assert kept["shifts"]["blur"]["tracks"] == 1
    clean = kept["drives"][0]["reward"]
    under = kept["shifts"]["blur"]["drives"][0]["reward"]
    # The shifted drive is the one a lone drive of that track under blur gives.
    alone = evaluate_closed_loop(
        policy_for(out / "seed_0" / "model1" / "dagger"),
        [first],
        max_steps=TINY["max_steps"],
        progress=False,
        camera=DatasetReader(reproduction / "data").dataset_info.camera,
        frame_size=DatasetReader(reproduction / "data").dataset_info.width,
        shift=("blur",),
    )
    assert alone[0]["reward"] == under
    entry = summary["shifts"]["blur"]["variants"]["Model1"]
    assert entry["drop_per_drive"]["reward"]["n"] == 1
    assert entry["drop_per_drive"]["reward"]["mean"] == pytest.approx(clean - under)
    # The per-seed drop is against the clean drive of that track, not of both.
    assert entry["drop"]["reward"]["mean"] == pytest.approx(clean - under)
    assert "the first 1 of the 2 held-out tracks" in (out / "study.md").read_text()
    # All tracks again: the shift is driven again on both, the clean drives are kept.
    again = study_fusion(reproduction, out, FusionStudyConfig(**base), progress=False)
    rekept = json.loads(kept_file.read_text())
    assert rekept["drives"] == kept["drives"]
    assert [d["seed"] for d in rekept["shifts"]["blur"]["drives"]] == held_out_seeds(2)
    assert rekept["shifts"]["blur"]["drives"][0]["reward"] == under
    assert again["shifts"]["blur"]["variants"]["Model1"]["drop_per_drive"]["reward"]["n"] == 2


def test_shift_tracks_beyond_the_tracks_are_refused_in_one_line():
    with pytest.raises(ValueError, match="shift_tracks must be between 0"):
        FusionStudyConfig(tracks=20, shift_tracks=21)


@pytest.mark.ray
@pytest.mark.skipif(
    importlib.util.find_spec("ray") is None,
    reason="ray is not installed: pip install 'gazedrive[ray]'",
)
def test_on_ray_whole_runs_are_the_tasks_and_give_the_pools_numbers(
    reproduction, dagger_study, tmp_path
):
    """Issue 24.4: --ray runs each (seed, variant) run — training, DAgger, evaluation — as one
    Ray task (of --workers CPUs: tests/test_parallel_ray.py); the table is the one the runs
    done here one by one gave, down to the weights."""
    import ray

    source, config, _ = dagger_study
    here = study_fusion(reproduction, source, config, progress=False)  # as the pool left it
    out = tmp_path / "study"
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        on_ray = study_fusion(reproduction, out, config, progress=False, ray="local")
    finally:
        ray.shutdown()
    assert on_ray["table"] == here["table"]
    from safetensors.numpy import load_file

    for name in RUNS:  # the same weights, trained and DAgger'd in the Ray workers (the
        for part in ("", "dagger"):  # files' metadata name their own folders)
            mine = load_file(out / "seed_0" / name / part / "weights.safetensors")
            theirs = load_file(source / "seed_0" / name / part / "weights.safetensors")
            assert mine.keys() == theirs.keys()
            bad = {
                k: float(np.abs(mine[k] - theirs[k]).max())
                for k in mine
                if not np.array_equal(mine[k], theirs[k])
            }
            assert not bad, (name, part, bad)
