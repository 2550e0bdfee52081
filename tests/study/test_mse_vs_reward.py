"""The fusion study's extras of issue 28: the gaze-reg row (item 3), and whether offline MSE
predicts driving over every run (item 6) in study.json, study.md, its figure and the report."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import spearmanr

from gazedrive.io import write_json
from gazedrive.report.document import Document
from gazedrive.report.run_sections import study_section
from gazedrive.report.study_table import correlation_line, study_markdown
from gazedrive.study.fusion import FusionStudyConfig, summarise_study, variants


def test_gaze_reg_is_a_training_only_row_with_the_true_gaze():
    rows = variants(FusionStudyConfig(fusions=("multiply", "gaze-reg")))
    assert [(v.name, v.folder, v.options) for v in rows[1:]] == [
        ("multiply (RoadSal)", "multiply_roadsal", {"input": "roadsal", "fusion": "multiply"}),
        ("gaze-reg (true gaze)", "gaze-reg_gaze", {"input": "gaze", "fusion": "gaze-reg"}),
    ]
    extra = variants(FusionStudyConfig(fusions=("floor",), rows=("gaze-reg:gaze",)))
    assert extra[-1].options == {"input": "gaze", "fusion": "gaze-reg"}
    assert "gaze-reg" in FusionStudyConfig().fusions  # in the default study


def study_results(seeds: int = 3) -> tuple[dict, FusionStudyConfig]:
    """Three variants × seeds with made-up numbers: MSE and reward loosely anti-ranked, with
    a tie in MSE across variants."""
    rng = np.random.default_rng(0)
    results = {}
    for name, mse in (("Model1", 0.02), ("floor (RoadSal)", 0.03), ("gaze-reg (true gaze)", 0.02)):
        results[name] = [
            {
                "seed": s,
                "mse": mse + 0.01 * s,
                "reward": float(600 - 8000 * (mse + 0.01 * s) + rng.normal(0, 40)),
                "lap_fraction": 0.5,
                "laps_finished": 1,
            }
            for s in range(seeds)
        ]
    return results, FusionStudyConfig(seeds=seeds, fusions=("floor", "gaze-reg"))


def test_the_summary_ranks_offline_mse_against_reward_over_every_run():
    results, config = study_results()
    c = summarise_study(results, config, variants(config))["mse_vs_reward"]
    mse = [r["mse"] for runs in results.values() for r in runs]
    reward = [r["reward"] for runs in results.values() for r in runs]
    assert c["n"] == 9 and c["variants"] == 3 and c["resamples"] == 10_000
    assert c["rho"] == pytest.approx(spearmanr(mse, reward).statistic, abs=1e-12)
    assert c["low"] <= c["rho"] <= c["high"]
    assert [(p["variant"], p["seed"]) for p in c["points"]][:2] == [("Model1", 0), ("Model1", 1)]


def test_study_md_and_the_report_carry_one_line_and_the_scatter(tmp_path):
    results, config = study_results()
    summary = summarise_study(results, config, variants(config))
    line = correlation_line(summary)
    c = summary["mse_vs_reward"]
    assert line.startswith("Does offline MSE predict driving?")
    assert f"over 9 runs (3 variants × 3 seeds): {c['rho']:.2f} [{c['low']:.2f}, " in line
    assert line.endswith("lower offline MSE goes with more reward.")  # ρ's interval < 0 here
    assert study_markdown(summary).rstrip("\n").split("\n")[-1] == line

    root = tmp_path / "repro"
    write_json(root / "study" / "study.json", summary)
    figures = tmp_path / "figures"
    figures.mkdir()
    doc = Document("t")
    study_section(doc, root, figures)
    text = doc.markdown(tmp_path)
    assert line in text and "figures/mse_vs_reward.png" in text
    assert (figures / "mse_vs_reward.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_a_correlation_that_cannot_be_called_says_so():
    results, config = study_results(seeds=1)
    one_seed = summarise_study(
        {k: v for k, v in list(results.items())[:2]}, config, variants(config)
    )
    assert one_seed["mse_vs_reward"]["rho"] is None  # two runs: no ranking worth a ρ
    assert "none over 2 runs (2 variants × 1 seed)" in correlation_line(one_seed)
    wide = {
        "n": 9, "variants": 3, "rho": 0.1, "low": -0.5, "high": 0.6, "resamples": 10_000,
    }  # fmt: skip
    assert "the interval includes 0" in correlation_line({"mse_vs_reward": wide, "seeds": 3})
    # A study.json written before issue 28 has no such line, and its table still renders.
    del one_seed["mse_vs_reward"]
    assert correlation_line(one_seed) is None and "Does offline" not in study_markdown(one_seed)
