"""`gazedrive study fusion` on a tiny reproduction: every variant trains over the seeds,
is evaluated offline and in closed loop, and the table pairs each with Model1 by seed."""

from __future__ import annotations

import json
import os
import re
import shutil

import numpy as np
import pytest

from fixtures.training import salmaps_dataset, trained
from gazedrive.errors import GazedriveError
from gazedrive.report.study_table import study_markdown, verdict
from gazedrive.study.fusion import FusionStudyConfig, study_fusion, summarise_study, variants


@pytest.fixture(scope="module")
def reproduction(tiny_dataset, tmp_path_factory):
    """A reproduction folder's layout: data/ and runs/seed_0/roadsal (links to fixtures)."""
    data = salmaps_dataset(tiny_dataset, tmp_path_factory)
    root = tmp_path_factory.mktemp("repro")
    (root / "runs" / "seed_0").mkdir(parents=True)
    os.symlink(data, root / "data")
    os.symlink(trained("roadsal", data, tmp_path_factory), root / "runs" / "seed_0" / "roadsal")
    return root


def test_variants_pair_each_fusion_with_its_map():
    rows = variants(FusionStudyConfig(fusions=("floor", "gaze-dropout")))
    assert [(v.name, v.options) for v in rows] == [
        ("Model1", {"input": "raw"}),
        ("floor (RoadSal)", {"input": "roadsal", "fusion": "floor"}),
        ("gaze-dropout (true gaze)", {"input": "gaze", "fusion": "gaze-dropout"}),
    ]
    same = variants(FusionStudyConfig(fusions=("coverage-loss",), training_map="same"))
    assert same[1].options == {"input": "roadsal", "fusion": "coverage-loss"}
    both = variants(
        FusionStudyConfig(fusions=("multiply", "gaze-dropout"), maps=("roadsal", "gaze"))
    )
    assert [(v.name, v.folder) for v in both] == [
        ("Model1", "model1"),
        ("multiply (RoadSal)", "multiply_roadsal"),
        ("multiply (true gaze: upper bound)", "multiply_gaze"),
        ("gaze-dropout (true gaze)", "gaze-dropout_gaze"),
    ]
    with pytest.raises(ValueError, match="fusions"):
        FusionStudyConfig(fusions=("glue",))
    with pytest.raises(ValueError, match="maps"):
        FusionStudyConfig(maps=("glue",))
    extra = variants(
        FusionStudyConfig(fusions=("multiply",), rows=("two-stream:salfcn", "multiply:roadsal"))
    )
    assert [v.folder for v in extra] == ["model1", "multiply_roadsal", "two-stream_salfcn"]
    assert extra[2].options == {"input": "salfcn", "fusion": "two-stream"}
    with pytest.raises(ValueError, match="FUSION:MAP"):
        FusionStudyConfig(rows=("multiply-salfcn",))


def test_the_perfect_gaze_bound_is_paired_against_each_net_map():
    config = FusionStudyConfig(seeds=3, fusions=("multiply",), maps=("roadsal", "gaze"))
    rows = variants(config)

    def runs(rewards):
        return [
            {"seed": s, "mse": 0.1, "reward": r, "lap_fraction": 0.5, "laps_finished": 1}
            for s, r in enumerate(rewards)
        ]

    results = {
        "Model1": runs([500.0, 600.0, 700.0]),
        "multiply (RoadSal)": runs([400.0, 450.0, 650.0]),
        "multiply (true gaze: upper bound)": runs([700.0, 800.0, 750.0]),
    }
    summary = summarise_study(results, config, rows)
    [(name, diff)] = summary["bounds"].items()
    assert name == "multiply (true gaze: upper bound) − multiply (RoadSal)"
    # per seed 300, 350, 100: mean 250, sd 132.29, t(2) 4.303 → ± 328.6
    assert diff["reward"]["mean"] == pytest.approx(250.0)
    assert diff["reward"]["high"] - diff["reward"]["mean"] == pytest.approx(
        4.302653 * 132.2876 / 3**0.5, rel=1e-4
    )
    assert "perfect gaze − attention net" in study_markdown(summary)


def test_verdict_needs_three_seeds_and_an_interval_clear_of_zero():
    assert verdict({"n": 2, "low": -2.0, "high": -1.0}, True) == "not distinguishable"
    assert verdict({"n": 3, "low": -2.0, "high": 1.0}, True) == "not distinguishable"
    assert verdict({"n": 3, "low": -2.0, "high": -1.0}, True) == "better"
    assert verdict({"n": 3, "low": -2.0, "high": -1.0}, False) == "worse"


def test_a_tiny_fusion_study_trains_evaluates_pairs_and_resumes(reproduction, tmp_path):
    config = FusionStudyConfig(
        seeds=2, epochs=1, fusions=("floor",), tracks=1, max_steps=30, workers=1
    )
    out = tmp_path / "study"
    summary = study_fusion(reproduction, out, config, progress=False)
    table = summary["table"]
    assert list(table) == ["Model1", "floor (RoadSal)"]
    for entry in table.values():
        assert [r["seed"] for r in entry["per_seed"]] == [0, 1]
        assert all(r["tracks"] == 1 and np.isfinite(r["mse"]) for r in entry["per_seed"])
    # The paired difference is the mean of the per-seed differences to Model1.
    base = [r["reward"] for r in table["Model1"]["per_seed"]]
    floor = [r["reward"] for r in table["floor (RoadSal)"]["per_seed"]]
    diff = table["floor (RoadSal)"]["minus_model1"]["reward"]
    assert diff["mean"] == pytest.approx(np.mean(np.subtract(floor, base)))
    assert diff["n"] == 2
    run = out / "seed_1" / "floor_roadsal"
    saved = json.loads((run / "config.json").read_text())
    assert (saved["fusion"], saved["input"], saved["seed"], saved["speed_input"]) == (
        "floor",
        "roadsal",
        1,
        True,
    )
    assert "not distinguishable" in (out / "study.md").read_text()  # 2 seeds: no call
    assert (out / "study.md").read_text() == study_markdown(summary)
    # Issue 28.6: offline MSE against reward over the 4 runs, as a line and a figure.
    assert summary["mse_vs_reward"]["n"] == 4
    assert "Does offline MSE predict driving?" in (out / "study.md").read_text()
    assert (out / "mse_vs_reward.png").read_bytes()[:4] == b"\x89PNG"

    stamp = (run / "weights.safetensors").stat().st_mtime_ns
    again = study_fusion(reproduction, out, config, progress=False)  # resumes: nothing retrains
    assert again == summary
    assert (run / "weights.safetensors").stat().st_mtime_ns == stamp


def test_one_seed_gives_means_without_an_interval():
    config = FusionStudyConfig(seeds=1, fusions=("floor",))
    row = {"seed": 0, "mse": 0.25, "reward": 2.6, "lap_fraction": 0.1, "laps_finished": 0}
    summary = summarise_study({"Model1": [row], "floor (RoadSal)": [row]}, config)
    text = study_markdown(summary)
    assert "| Model1 | 0.2500 (n = 1, no interval) | — | 2.6 (n = 1, no interval) |" in text
    assert "[" not in text.split("\n", 2)[2]  # no zero-width "[0.25, 0.25]" anywhere
    three = {"Model1": [{**row, "seed": s} for s in range(3)]}
    assert "0.2500 [0.2500, 0.2500]" in study_markdown(summarise_study(three, config))


def test_study_help_pages_have_examples(capsys):
    from gazedrive.cli import main

    for argv in (["study", "--help"], ["study", "fusion", "--help"]):
        with pytest.raises(SystemExit):
            main(argv)
        text = capsys.readouterr().out
        assert "examples:\n" in text and "\n  gazedrive study fusion runs/repro" in text


def test_a_study_resumes_only_with_the_settings_its_runs_were_trained_with(reproduction, tmp_path):
    tiny = {"seeds": 1, "epochs": 1, "fusions": (), "tracks": 1, "workers": 1}
    out = tmp_path / "study"
    first = study_fusion(reproduction, out, FusionStudyConfig(**tiny, max_steps=30), False)
    run = out / "seed_0" / "model1"
    stamp = (run / "weights.safetensors").stat().st_mtime_ns
    saved = (out / "config.json").read_text()
    refused = {
        "--epochs 1 → 2": {"epochs": 2},
        "--batch-size 64 → 8, speed_input True → False": {
            "batch_size": 8,
            "speed_input": False,
        },
    }
    for named, change in refused.items():
        config = FusionStudyConfig(**{**tiny, **change}, max_steps=30)
        with pytest.raises(GazedriveError, match=re.escape(f"settings: {named}; use the")):
            study_fusion(reproduction, out, config, False)
    other = tmp_path / "other_repro"  # another reproduction (here: of the same data)
    shutil.copytree(reproduction, other, symlinks=True)
    with pytest.raises(GazedriveError, match=re.escape(f"RUN_DIR '{reproduction}' → '{other}'")):
        study_fusion(other, out, FusionStudyConfig(**tiny, max_steps=30), False)
    assert (out / "config.json").read_text() == saved
    # Other closed-loop sizes drive the kept runs again, without training them again.
    longer = study_fusion(
        reproduction, out, FusionStudyConfig(**{**tiny, "workers": 2}, max_steps=60), False
    )
    assert (run / "weights.safetensors").stat().st_mtime_ns == stamp
    [was], [now] = first["table"]["Model1"]["per_seed"], longer["table"]["Model1"]["per_seed"]
    assert (was["max_steps"], now["max_steps"], now["mse"]) == (30, 60, was["mse"])
    kept = json.loads((run / "study_eval.json").read_text())
    assert {k: kept[k] for k in ("mse", "reward", "laps_finished", "tracks", "max_steps")} == {
        k: now[k] for k in ("mse", "reward", "laps_finished", "tracks", "max_steps")
    }
    assert now["track_rewards"] == [d["reward"] for d in kept["drives"]]  # the per-track rewards
    # An older study's files resume as they are: its config.json holding a setting the study
    # no longer has, its study_eval.json no max_steps (driven with the config's, not again).
    eval_file = run / "study_eval.json"
    row = json.loads(eval_file.read_text())
    eval_file.write_text(json.dumps({k: v for k, v in row.items() if k != "max_steps"}))
    older = json.loads((out / "config.json").read_text())
    (out / "config.json").write_text(json.dumps({**older, "map": "roadsal"}))
    again = study_fusion(reproduction, out, FusionStudyConfig(**tiny, max_steps=60), False)
    assert "max_steps" not in json.loads(eval_file.read_text())
    assert again["table"]["Model1"]["per_seed"][0]["reward"] == now["reward"]
    # A study folder an earlier resume left claiming settings its runs were not trained
    # with is caught at the run.
    claimed = json.loads((out / "config.json").read_text())
    (out / "config.json").write_text(json.dumps({**claimed, "epochs": 2}))
    with pytest.raises(GazedriveError, match=r"model1/config\.json: trained with .*--epochs 1 → 2"):
        study_fusion(reproduction, out, FusionStudyConfig(**{**tiny, "epochs": 2}), False)
    # A folder that is not a study is never written to.
    before = sorted(p.name for p in run.iterdir())
    with pytest.raises(GazedriveError, match="exists and is not a fusion study"):
        study_fusion(reproduction, run, FusionStudyConfig(**tiny), False)
    assert sorted(p.name for p in run.iterdir()) == before


def test_a_study_trains_every_driver_in_the_precision_it_started_with(reproduction, tmp_path):
    from gazedrive.train.precision import resolve_precision

    tiny = FusionStudyConfig(seeds=1, epochs=1, fusions=(), tracks=1, max_steps=20, workers=1)
    new = tmp_path / "new_study"
    study_fusion(reproduction, new, tiny, False)
    started = json.loads((new / "config.json").read_text())
    # A new study decides once, by --precision auto's rule for a driver here.
    assert started["precision"] == resolve_precision("driver", "auto", threads=tiny.workers)
    assert f"drivers trained in {started['precision']}" in (new / "study.md").read_text()

    def precision_of(out) -> str:
        return json.loads((out / "seed_0" / "model1" / "config.json").read_text())["precision"]

    assert precision_of(new) == started["precision"]
    # A study that started in one precision trains every run in it, whatever auto says now.
    studies = {}
    for precision in ("fp32", "bf16"):
        out = studies[precision] = tmp_path / precision
        out.mkdir()
        (out / "config.json").write_text(json.dumps({**started, "precision": precision}))
        study_fusion(reproduction, out, tiny, False)
        assert precision_of(out) == precision
    # A study saved before the setting existed trained its drivers in fp32 (auto gave drivers
    # fp32 on every CPU then): it resumes as it is, nothing retrained, and now says so.
    out = studies["fp32"]
    run = out / "seed_0" / "model1"
    stamp = (run / "weights.safetensors").stat().st_mtime_ns
    eval_before = (run / "study_eval.json").read_text()
    older = {k: v for k, v in started.items() if k != "precision"}
    (out / "config.json").write_text(json.dumps(older))
    study_fusion(reproduction, out, tiny, False)
    assert (run / "weights.safetensors").stat().st_mtime_ns == stamp
    assert (run / "study_eval.json").read_text() == eval_before
    assert json.loads((out / "config.json").read_text())["precision"] == "fp32"
    # A run trained in another precision than its study's is refused at the run, by name.
    (out / "config.json").write_text(json.dumps({**started, "precision": "bf16"}))
    with pytest.raises(
        GazedriveError,
        match=r"model1/config\.json: trained with .*the drivers' training precision "
        r"'fp32' → 'bf16'",
    ):
        study_fusion(reproduction, out, tiny, False)
