"""The report's sections on the run folder's own files: the setting, the best drive, the
DAgger and training curves, the attention pictures and the fusion study."""

from __future__ import annotations

import json
import platform
from pathlib import Path

import numpy as np

from gazedrive import machine
from gazedrive.io import read_json
from gazedrive.report import plots
from gazedrive.report.document import Document
from gazedrive.report.study_table import (
    BOUND_HEADER,
    HEADER,
    SHIFT_HEADER,
    bound_rows,
    correlation_line,
    progress_text,
    shift_caption,
    shift_rows,
    study_caption,
    study_rows,
)


def _curves(root: Path) -> dict[str, list[dict]]:
    curves = {}
    for folder in ("roadsal", "model1", "net1", "model2", "model3"):
        path = root / "runs" / "seed_0" / folder / "metrics.jsonl"
        if path.is_file():
            curves[folder] = [json.loads(line) for line in path.read_text().splitlines() if line]
    return curves


def _dagger_curves(root: Path) -> dict[str, list[dict]]:
    """{"model1_dagger seed 0": [round entries of dagger.json], ...} of every DAgger run."""
    curves = {}
    for path in sorted((root / "runs").glob("seed_*/*_dagger/dagger.json")):
        rounds = json.loads(path.read_text())["rounds"]
        if any(r.get("curve") for r in rounds):
            curves[f"{path.parent.name} {path.parent.parent.name.replace('_', ' ')}"] = rounds
    return curves


def intro(doc: Document, root: Path, results: dict) -> None:
    """Which run, scale, seeds and machine; how the intervals are made."""
    scale = {}
    if (root / "reproduce.json").is_file():
        scale = read_json(root / "reproduce.json", "the reproduction settings").get("scale", {})
    doc.paragraph(
        f"Run folder `{root}`; scale `{scale.get('name', '?')}`, camera `{scale.get('camera', '?')}`; "
        f"seeds {results['seeds']}; machine {platform.machine()}, CPU {machine.describe()}. "
        "Intervals are 95 % intervals over training seeds: Student's t for paired "
        "differences (the summary calls a difference only when that interval, over at least 3 "
        "seeds, excludes 0), percentile bootstrap for the means of one model."
    )


def best_drive(doc: Document, out: Path) -> None:
    """The best driver's drive (report/best_drive.json + its video, written by the
    reproduce stage ``video``), when there is one."""
    path = out / "best_drive.json"
    if not path.is_file():
        return
    info = read_json(path, "the best drive's description")
    video = out / info["video"]
    if not video.is_file():
        return
    doc.heading("The best driver's drive")
    section = (
        "the driving section (given the speed, after DAgger)"
        if info["section"] == "driving"
        else "the paper's drivers (no driving section in this run)"
    )
    lap = "finished the lap" if info["lap_finished"] else f"{info['lap_fraction']:.0%} of the lap"
    doc.paragraph(
        f"**{info['driver']}**, training seed {info['training_seed']} (`{info['run']}`): the "
        f"highest mean closed-loop reward of {section}, {info['mean_reward']:.1f}, and its best "
        f"seed (mean {info['seed_reward']:.1f} over its held-out tracks). It drives held-out track "
        f"{info['track_seed']} (the first closed-loop track, never trained on) alone for at most "
        f"{info['max_steps']} steps: {info['steps']} steps, reward {info['reward']:.1f}, {lap}, "
        f"{info['off_road_fraction']:.0%} of the time off road."
        + (
            ""
            if info["max_steps"] >= 1000
            else f" A short drive: this scale's closed-loop step limit is {info['max_steps']}."
        )
    )
    doc.video(
        video,
        f"{info['driver']} (seed {info['training_seed']}) on held-out track {info['track_seed']}: "
        "the camera frame beside it with the driver's attention map in red (Model2: RoadSal, "
        "Model3: Net1; none for Model1), the speed the driver is given below (drivers given "
        f"the speed); every second step, {info['fps']:g} fps, real time.",
    )


def dagger_section(doc: Document, root: Path, figures: Path) -> None:
    """The DAgger rounds' curves, when the run has a driving section."""
    dagger = _dagger_curves(root)
    if dagger:
        doc.heading("DAgger: the driving section, round by round")
        doc.figure(
            plots.dagger_curves(figures / "dagger.png", dagger),
            "Each DAgger round's driver alone on the validation tracks (not the held-out "
            "ones): mean reward and laps finished vs round; round 0 is plain cloning given "
            "the speed. Lines are training seeds.",
        )


def curves_section(doc: Document, root: Path, figures: Path) -> None:
    """Loss per epoch of seed 0's runs."""
    curves = _curves(root)
    if curves:
        doc.heading("Training curves (seed 0)")
        doc.figure(
            plots.training_curves(figures / "training.png", curves),
            "Loss per epoch: cosine loss (RoadSal), action MSE (drivers), eq. 5 (Net1).",
        )


def attention_section(doc: Document, samples: dict, figures: Path) -> None:
    """Sample frames, their gaze and predicted maps, and what Model2/3 see."""
    doc.heading("What the models look at")
    frames = samples["frames"].astype(np.float32) / 255.0
    columns = {
        "frame": list(frames),
        "gaze (eq. 1)": [
            plots.overlay(f, m)
            for f, m in zip(samples["frames"], samples["gaze_maps"], strict=True)
        ],
    }
    for key, title in (("roadsal", "RoadSal"), ("net1", "Net1")):
        if key in samples:
            columns[title] = [
                plots.overlay(f, m) for f, m in zip(samples["frames"], samples[key], strict=True)
            ]
    for key, title in (("model2_input", "Model2 input"), ("model3_input", "Model3 input")):
        if key in samples:
            columns[title] = list(samples[key])
    doc.figure(
        plots.attention_grid(
            figures / "attention.png",
            columns,
            "Held-out frames, attention maps and saliency-multiplied inputs",
        ),
        "Like the paper's Figures 3 and 11: gaze map, predicted maps, and what Model2/3 see.",
    )


def study_section(doc: Document, root: Path, figures: Path) -> None:
    """The fusion study's table, when ``gazedrive study fusion`` wrote ``root/study``, and
    whether offline MSE predicts driving over its runs (one line and a scatter)."""
    path = root / "study" / "study.json"
    if path.is_file():
        summary = read_json(path, "the fusion study")
        doc.heading("How attention enters the driver: the fusion study")
        doc.paragraph(study_caption(summary))
        partial = progress_text(summary)
        if partial:  # a study still running, or stopped: the table holds the runs done
            doc.paragraph(partial)
        doc.table(HEADER, study_rows(summary))
        bounds = bound_rows(summary)
        if bounds:
            doc.paragraph(
                "The perfect-gaze bound (the driver given the synthetic gaze map of the true "
                "state) against the same fusion with an attention net's map, paired by seed: "
                "what a perfect attention model would add."
            )
            doc.table(BOUND_HEADER, bounds)
        for name in summary.get("shifts", {}):  # under each visual shift (--shift)
            doc.paragraph(shift_caption(summary, name))
            doc.table(SHIFT_HEADER, shift_rows(summary, name))
        line = correlation_line(summary)
        if line:
            doc.paragraph(line)
            doc.figure(
                plots.mse_reward_scatter(figures / "mse_vs_reward.png", summary["mse_vs_reward"]),
                "Every run of the fusion study (variant × seed): offline MSE against mean "
                "closed-loop reward. Spearman's ρ and its 95 % percentile bootstrap interval "
                "over runs in the title; ρ < 0 means lower MSE goes with more reward.",
            )
