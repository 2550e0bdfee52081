"""A PNG a person can glance at: frames with their saliency overlay and gaze point."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gazedrive.io import atomic_path


def overlay_figure(
    frames: np.ndarray, arrays: dict[str, np.ndarray], path: str | Path, columns: int = 6
) -> Path:
    """Top row: evenly spaced frames with map and gaze; bottom row: central-bias crops."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    valid = np.flatnonzero(arrays["valid"])
    pool = valid if len(valid) else np.arange(len(frames))
    picks = pool[np.linspace(0, len(pool) - 1, min(columns, len(pool))).round().astype(int)]
    n_aug = min(4, len(arrays["aug_frames"]))
    rows = 2 if n_aug else 1
    fig, axes = plt.subplots(
        rows, columns, figsize=(2.2 * columns, 2.6 * rows + 0.4), squeeze=False
    )
    for ax in axes.ravel():
        ax.axis("off")
    for ax, i in zip(axes[0], picks, strict=False):
        _panel(
            ax,
            frames[i],
            arrays["maps"][i],
            arrays["gaze"][i],
            f"frame {i}" + ("" if arrays["valid"][i] else " (no gaze)"),
        )
    corners = ("tl", "tr", "bl", "br")
    for ax, j in zip(axes[1] if rows == 2 else [], range(n_aug), strict=False):
        _panel(
            ax,
            arrays["aug_frames"][j],
            arrays["aug_maps"][j],
            arrays["aug_gaze"][j],
            f"crop {corners[arrays['aug_corner'][j]]} of {arrays['aug_source'][j]}",
        )
    fig.suptitle("saliency (eq. 1) over frames; white cross: synced gaze point", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=90, format="png")
    plt.close(fig)
    return path


def _panel(ax, frame: np.ndarray, sal: np.ndarray, gaze: np.ndarray, title: str) -> None:
    h, w = frame.shape[:2]
    extent = (0, w, h, 0)  # continuous pixel coordinates: pixel i spans [i, i + 1)
    ax.imshow(frame, extent=extent, interpolation="nearest")
    import matplotlib

    sal = np.nan_to_num(sal.astype(np.float32))
    rgba = matplotlib.colormaps["jet"](sal)
    rgba[..., 3] = 0.65 * sal  # transparent where nothing is salient, so the road stays visible
    ax.imshow(rgba, extent=extent, interpolation="bilinear")
    if np.all(np.isfinite(gaze)):
        ax.plot(gaze[0], gaze[1], marker="+", color="white", markersize=10, mew=2)
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_title(title, fontsize=8)
