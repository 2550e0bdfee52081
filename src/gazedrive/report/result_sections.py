"""The report's sections on eval/results.json: Table 1, the saliency metrics, the closed loop."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gazedrive.report import plots
from gazedrive.report.document import Document
from gazedrive.report.verdicts import beats_mean_map, ci_text

MODELS = ("Model1", "Model2", "Model3")
ACTIONS = ("steer", "gas", "brake")


def offline_section(doc: Document, results: dict, figures: Path) -> None:
    """Table 1 (eq. 6) beside the paper's numbers, paired differences, the MSE figure."""
    doc.heading("Table 1: offline MSE on held-out test tracks (eq. 6)")
    table = results["offline"]["table"]
    rows = []
    for name in MODELS:
        if name in table:
            ci = table[name]["ci"]
            rows.append(
                [
                    name,
                    f"{results['paper_table1'][name]:.5f}",
                    ci_text(ci["mean"]),
                    ci_text(ci["steer"]),
                    ci_text(ci["gas"]),
                    ci_text(ci["brake"]),
                ]
            )
    doc.table(["model", "paper (Deepdrive)", "ours: mean", "steer", "gas", "brake"], rows)
    doc.paragraph(
        f"Test episodes {results['offline']['test_episodes']}. The paper's numbers come from "
        "Deepdrive and are not comparable in absolute terms; the ordering is what can be compared."
    )
    versus_oracle = [
        [name, *(ci_text(table[name]["ci"][f"oracle_{k}"]) for k in ("mean", *ACTIONS))]
        for name in MODELS
        if name in table and "oracle_mean" in table[name]["ci"]
    ]
    if versus_oracle:
        doc.paragraph(
            "The labels above are a person's actions (the test episodes were driven by hand): "
            "the MSE says how closely each model imitates that person. Against the oracle's "
            "action for the same states (recorded beside the person's), the same predictions "
            "score:"
        )
        doc.table(["model", "vs oracle: mean", "steer", "gas", "brake"], versus_oracle)
    paired = results["offline"]["paired"]
    if paired:
        doc.table(
            ["paired difference", "mean [95 % CI]"], [[k, ci_text(v)] for k, v in paired.items()]
        )
    if table:
        doc.figure(
            plots.bars_with_ci(
                figures / "mse.png",
                {m: table[m]["ci"]["mean"] for m in table},
                "Offline MSE (mean of steer, gas, brake)",
                "MSE",
            ),
            "Offline MSE per model, 95 % CI over seeds.",
        )


def saliency_section(doc: Document, results: dict) -> None:
    """The saliency metrics of RoadSal, Net1 and SalFCN beside the baselines, and whether
    each beats the mean training map."""
    sal = results["saliency"]
    doc.heading("Saliency metrics on held-out frames with gaze")
    metrics = ["NSS", "CC", "KLD", "SIM", "AUC-Judd"]
    rows = [
        [name, *[ci_text(d["ci"][m], 3) for m in metrics], ci_text(d["ci"]["kept_fraction"], 3)]
        for name, d in sal["models"].items()
    ]
    rows += [[name, *[f"{v[m]:.3f}" for m in metrics], "—"] for name, v in sal["baselines"].items()]
    doc.table(["map", *metrics, "pixels kept (> 0.5)"], rows)
    doc.paragraph(f"{sal['frames']} frames. Higher is better for all but KLD.")
    base = sal["baselines"].get("mean training map")
    if base:
        doc.bullets([beats_mean_map(name, d["ci"], base) for name, d in sal["models"].items()])


def closed_loop_section(doc: Document, results: dict, figures: Path) -> None:
    """Every driver (and the oracle) on the held-out tracks."""
    loop = results["closed_loop"]["drivers"]
    doc.heading("Closed-loop driving on held-out tracks")
    rows = []
    for name, d in sorted(loop.items(), key=lambda kv: kv[0] != "Oracle"):
        if name == "Oracle":
            r = d["per_seed"][0]
            rows.append(
                [
                    name,
                    f"{r['reward']:.1f}",
                    over_tracks(d.get("drives") or []),
                    f"{r['lap_fraction']:.3f}",
                    f"{r['off_road_fraction']:.3f}",
                    f"{r['laps_finished']:.2f}",
                    str(d.get("tracks", "—")),
                ]
            )
        else:
            ci = d["ci"]
            rows.append(
                [
                    name,
                    ci_text(ci["reward"], 1),
                    over_tracks([x for r in d.get("per_seed", []) for x in r.get("drives") or []]),
                    ci_text(ci["lap_fraction"], 3),
                    ci_text(ci["off_road_fraction"], 3),
                    ci_text(ci["laps_finished"], 2),
                    str(d.get("tracks", "—")),
                ]
            )
    doc.table(
        [
            "driver",
            "reward",
            "reward, mean ± std over drives",
            "lap fraction",
            "time off road",
            "laps finished",
            "tracks",
        ],
        rows,
    )
    setup = results["closed_loop"]
    seen = f", driving on {setup['camera']}-camera frames" if "camera" in setup else ""
    doc.paragraph(
        f"Held-out track seeds from {setup['track_seeds'][0]} ({len(setup['track_seeds'])} in "
        f"all; each driver drives the first `tracks` of them), at most {setup['max_steps']} "
        f"steps each{seen}. Reward as CarRacing is scored: +1000/N per tile, −0.1 per step. "
        "Intervals over training seeds; laps finished is the share of drives. Mean ± std "
        "over drives: every (seed, track) drive pooled, as published CarRacing results give "
        "a score (mean ± standard deviation over 100 tracks)."
    )
    bars = {n: d["ci"]["lap_fraction"] for n, d in loop.items() if n != "Oracle"}
    if bars:
        ref = loop.get("Oracle", {}).get("per_seed", [{}])[0].get("lap_fraction")
        if ref is not None:
            bars = {"Oracle": {"mean": ref, "low": ref, "high": ref}, **bars}
        doc.figure(
            plots.bars_with_ci(
                figures / "closed_loop.png",
                bars,
                "Closed loop: fraction of the lap driven",
                "lap fraction",
            ),
            "Fraction of the lap's tiles visited, 95 % CI over seeds.",
        )
    if setup.get("shifts"):
        shift_section(doc, setup["shifts"])


def over_tracks(drives: list[dict]) -> str:
    """A driver's reward as published CarRacing results give it: mean ± standard deviation
    over its drives (population std); — where the results hold no drives."""
    if not drives:
        return "—"
    rewards = np.array([d["reward"] for d in drives], float)
    return f"{rewards.mean():.1f} ± {rewards.std():.1f}"


def shift_section(doc: Document, shifts: dict) -> None:
    """The same drivers on the same tracks under each visual shift (`evaluate --shift`):
    reward and laps under the shift, and the drop from clean, paired by track and seed."""
    doc.heading("Under visual shift (evaluate --shift)")
    rows = []
    for variant, entry in shifts["results"].items():
        for name, d in entry["drivers"].items():
            ci = d["ci"]
            rows.append(
                [
                    variant,
                    name,
                    ci_text(ci["reward"], 1),
                    ci_text(ci["reward_drop"], 1),
                    ci_text(ci["laps_finished"], 2),
                    ci_text(ci["laps_drop"], 2),
                ]
            )
    doc.table(["shift", "driver", "reward", "reward drop", "laps finished", "laps drop"], rows)
    named = "; ".join(f"{k}: {' + '.join(v)}" for k, v in shifts["variants"].items())
    doc.paragraph(
        f"Shifts {named} (gazedrive.sim.shifts: drawn from the track seed, the physics "
        f"untouched). {shifts['note'][0].upper()}{shifts['note'][1:]}. Intervals over training "
        "seeds; per-track drops are in results.json."
    )
