"""Figures of the report, each a function from plain numbers/arrays to a PNG file."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: figures go to files only
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import MaxNLocator

from gazedrive import machine
from gazedrive.io import atomic_path
from gazedrive.report.study_table import rho_text

COLOURS = {"Model1": "#4C72B0", "Model2": "#DD8452", "Model3": "#55A868", "Oracle": "#8C8C8C"}


def _save(fig: plt.Figure, path: Path) -> Path:
    # Every figure names the CPU it was made on: numbers and timings differ between CPUs.
    fig.text(
        0.995,
        0.005,
        f"CPU: {machine.describe()}",
        ha="right",
        va="bottom",
        fontsize=6,
        color="#777777",
    )
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def bars_with_ci(
    path: Path,
    groups: Mapping[str, Mapping[str, float]],
    title: str,
    ylabel: str,
    reference: Mapping[str, float] | None = None,
) -> Path:
    """Bars of ``groups[name] = {mean, low, high}``; optional reference values as markers."""
    names = list(groups)
    means = np.array([groups[n]["mean"] for n in names])
    err = np.array(
        [
            [groups[n]["mean"] - groups[n]["low"] for n in names],
            [groups[n]["high"] - groups[n]["mean"] for n in names],
        ]
    )
    fig, ax = plt.subplots(figsize=(1.4 + 1.1 * len(names), 3.2))
    x = np.arange(len(names))
    ax.bar(x, means, yerr=err, capsize=5, color=[COLOURS.get(n, "#999999") for n in names])
    if reference:
        ref = [reference.get(n, np.nan) for n in names]
        ax.scatter(x, ref, marker="D", color="black", zorder=3, label="paper (Deepdrive)")
        ax.legend(fontsize=8)
    # A bar is ~1.1 inches wide: "Model1 speed+DAgger" on one line runs into its neighbours.
    ax.set_xticks(x, [n.replace(" ", "\n", 1) for n in names])
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(axis="y", alpha=0.3)
    return _save(fig, path)


def training_curves(path: Path, curves: Mapping[str, Sequence[Mapping[str, float]]]) -> Path:
    """One panel per run: train and validation loss per epoch from metrics.jsonl rows."""
    names = list(curves)
    fig, axes = plt.subplots(1, len(names), figsize=(3.0 * len(names), 2.6), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        rows = curves[name]
        epochs = [r.get("epoch", i) for i, r in enumerate(rows)]
        for key, style in (("train_loss", "-"), ("val_loss", "--")):
            values = [r.get(key) for r in rows]
            if any(v is not None for v in values):
                ax.plot(epochs, values, style, label=key.replace("_", " "))
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    return _save(fig, path)


def overlay(frame: np.ndarray, saliency: np.ndarray | None) -> np.ndarray:
    """Frame with a saliency map drawn over it in red (map resized to the frame)."""
    img = frame.astype(np.float32) / 255.0
    if saliency is None:
        return img
    s = np.asarray(saliency, dtype=np.float32)
    if s.shape != img.shape[:2]:
        reps = (img.shape[0] // s.shape[0], img.shape[1] // s.shape[1])
        s = np.kron(s, np.ones(reps, dtype=np.float32))
    s = s / s.max() if s.max() > 0 else s
    red = np.zeros_like(img)
    red[..., 0] = 1.0
    alpha = 0.6 * s[..., None]
    return (1 - alpha) * img + alpha * red


def attention_grid(path: Path, columns: Mapping[str, Sequence[np.ndarray]], title: str) -> Path:
    """Rows are frames, columns are views of them (frame, gaze map, RoadSal, products ...)."""
    names = list(columns)
    rows = len(columns[names[0]])
    fig, axes = plt.subplots(
        rows, len(names), figsize=(1.7 * len(names), 1.7 * rows), squeeze=False
    )
    for j, name in enumerate(names):
        for i in range(rows):
            ax = axes[i][j]
            ax.imshow(np.clip(columns[name][i], 0, 1), interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_title(name, fontsize=8)
    fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def dagger_curves(path: Path, curves: Mapping[str, Sequence[Mapping]]) -> Path:
    """Validation reward and laps finished per DAgger round, one line per run."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.2))
    for name, rounds in curves.items():
        done = [r for r in rounds if r.get("curve")]
        x = [r["round"] for r in done]
        left.plot(x, [r["curve"]["reward"] for r in done], marker="o", label=name)
        right.plot(
            x,
            [r["curve"]["laps_finished"] / max(r["curve"]["tracks"], 1) for r in done],
            marker="o",
        )
    left.set(xlabel="DAgger round", ylabel="mean reward", title="reward (validation tracks)")
    right.set(xlabel="DAgger round", ylabel="share of laps finished", title="laps finished")
    right.set_ylim(-0.05, 1.05)
    left.legend(fontsize=7)
    for ax in (left, right):
        ax.grid(alpha=0.3)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))  # rounds are whole numbers
    return _save(fig, path)


def mse_reward_scatter(path: Path, correlation: Mapping) -> Path:
    """Offline MSE (x) against closed-loop mean reward (y), one point per run, one colour per
    variant; the title gives Spearman's ρ and its bootstrap interval (the fusion study's
    ``mse_vs_reward``: ``points`` of variant, seed, mse, reward)."""
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    variants = list(dict.fromkeys(p["variant"] for p in correlation["points"]))
    cycle = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    markers = "osD^vP*Xh<>"
    for i, name in enumerate(variants):
        mine = [p for p in correlation["points"] if p["variant"] == name]
        ax.scatter(
            [p["mse"] for p in mine],
            [p["reward"] for p in mine],
            color=COLOURS.get(name, cycle[i % len(cycle)]),
            marker=markers[(i // len(cycle)) % len(markers)],
            label=name,
            alpha=0.8,
        )
    ax.set_xlabel("offline MSE (eq. 6, test episodes)")
    ax.set_ylabel("closed-loop mean reward")
    ax.set_title(f"Does offline MSE predict driving? {rho_text(correlation)}", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.subplots_adjust(bottom=0.16)  # room under the x label for the CPU note
    return _save(fig, path)
