"""Saliency maps from synced gaze: eq. 1 of the paper, plus the central-bias crops of 2.2.

Eq. 1: ``S(x, y) = exp(-((x − μx)² + (y − μy)²) / 2σ²)`` with σ = 20/227 of the frame width
(8.46 px at 96 px), evaluated at pixel centres (array index [r, c] ↔ (c + 0.5, r + 0.5)), so
the peak is 1 at the gaze point and exp(−1/2) one σ away. The map is separable, so a batch is
one outer product of two 1-D Gaussians per frame; frames without valid gaze get all zeros.

Output ``<root>/salmaps/<config hash>/``: ``config.json`` (the SaliencyConfig, which names the
sync folder it read), ``ep_XXXXXX.npz`` per episode with the keys of docs/FORMAT.md, and
``overview.png`` (frames with their map and gaze point, for a person to check). Training code
reads it with :class:`gazedrive.data.salmaps.SalmapsReader`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from tqdm import tqdm

from gazedrive import constants
from gazedrive.config import StageConfig
from gazedrive.data.folders import episode_name
from gazedrive.data.hud import mask_hud
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.gaze.maps.central_bias import central_bias_crops
from gazedrive.gaze.sync.dataset import load_sync, sync_folder
from gazedrive.io import atomic_path


@dataclass(frozen=True)
class SaliencyConfig(StageConfig):
    sync_hash: str = ""
    # σ as a fraction of the frame width; one wider than the frame is a flat map.
    sigma_frac: float = field(default=20 / 227, metadata={"range": (0, 1), "open": "low"})
    debias: bool = True
    # The side of the central square, in σ; how far the crops reach past the centre (half
    # the 4σ square).
    central_side_sigmas: float = field(default=2.0, metadata={"positive": True})
    crop_reach_sigmas: float = field(default=2.0, metadata={"range": (0, None)})
    mask_hud_in_crops: bool = True

    def sigma(self, width: int) -> float:
        return self.sigma_frac * width


def gaussian_maps(
    gaze: np.ndarray,
    height: int,
    width: int,
    sigma: float,
    valid: np.ndarray | None = None,
    chunk: int = 64,
) -> np.ndarray:
    """Eq. 1 for each gaze point (N, 2) → float16 maps (N, H, W); zeros where not ``valid``."""
    gaze = np.asarray(gaze, dtype=np.float32).reshape(-1, 2)
    ok = np.isfinite(gaze).all(1)
    if valid is not None:
        ok &= np.asarray(valid, bool)
    inv = np.float32(-0.5 / sigma**2)
    cols = (np.arange(width, dtype=np.float32) + 0.5)[None, :]
    rows = (np.arange(height, dtype=np.float32) + 0.5)[None, :]
    g = np.where(ok[:, None], gaze, np.float32(0))
    fx = np.exp(np.square(cols - g[:, :1]) * inv) * ok[:, None]
    fy = np.exp(np.square(rows - g[:, 1:]) * inv)
    out = np.empty((len(g), height, width), dtype=np.float16)
    # One reused float32 buffer per chunk: it stays in cache and is never re-allocated.
    scratch = np.empty((min(chunk, len(g)), height, width), dtype=np.float32)
    for a in range(0, len(g), chunk):
        n = min(chunk, len(g) - a)
        np.multiply(fy[a : a + n, :, None], fx[a : a + n, None, :], out=scratch[:n])
        to_float16(scratch[:n], out[a : a + n])
    return out


TORCH_GRAIN = 32768  # torch runs element-wise copies of at most this many values inline


def to_float16(values: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """float32 → float16, bit-identical to ``astype(np.float16)`` but fast on tiny values.

    numpy converts subnormal half floats (most of a Gaussian map's tail) on a slow path,
    ~90 ns per value here; torch's converter gives the same bits at well under 1 ns. It is
    fed slices small enough to run on the calling thread: on a busy machine torch's
    multi-threaded copy was 15× slower than a single thread.
    """
    values = np.ascontiguousarray(values, dtype=np.float32)
    if out is None:
        out = np.empty(values.shape, dtype=np.float16)
    try:
        import torch
    except ImportError:  # torch is a dependency, but the maps do not need it
        out[...] = values
        return out
    target = out if out.flags.c_contiguous else np.empty(out.shape, dtype=np.float16)
    src, dst = torch.from_numpy(values.reshape(-1)), torch.from_numpy(target.reshape(-1))
    for a in range(0, src.numel(), TORCH_GRAIN):
        dst[a : a + TORCH_GRAIN].copy_(src[a : a + TORCH_GRAIN])
    if target is not out:
        out[...] = target
    return out


def episode_maps(
    frames: np.ndarray,
    gaze: np.ndarray,
    valid: np.ndarray,
    config: SaliencyConfig,
    *,
    hud_rows: int,
) -> dict[str, np.ndarray]:
    """Everything one episode's npz holds (keys of docs/FORMAT.md). ``hud_rows`` is the
    dataset's (meta/info.json: 12 of 96 for CarRacing's top view, 0 for hood frames)."""
    _n, height, width = frames.shape[:3]
    sigma = config.sigma(width)
    gaze = np.where(valid[:, None], gaze, np.nan).astype(np.float32)
    out = {
        "maps": gaussian_maps(gaze, height, width, sigma, valid),
        "gaze": gaze,
        "valid": valid.astype(bool),
    }
    if config.debias:
        source = mask_hud(frames, hud_rows) if config.mask_hud_in_crops else frames
        aug = central_bias_crops(
            source, gaze, valid, sigma, config.central_side_sigmas, config.crop_reach_sigmas
        )
    else:
        aug = {
            "aug_frames": np.zeros((0, *frames.shape[1:]), np.uint8),
            "aug_gaze": np.zeros((0, 2), np.float32),
            "aug_source": np.zeros(0, np.int32),
            "aug_corner": np.zeros(0, np.int8),
        }
    aug["aug_maps"] = gaussian_maps(aug["aug_gaze"], height, width, sigma)
    return {**out, **aug}


def salmaps_dataset(
    root: str | Path,
    config: SaliencyConfig,
    figure: str | Path | None = None,
    progress: bool = True,
    episodes: list[int] | None = None,
) -> Path:
    """Write maps for every synced episode (or only ``episodes``, each of which must be
    synced); return the output folder.

    ``episodes`` adds to the folder (DAgger's new drives): the other episodes' maps stay,
    and ``overview.png`` is drawn only if the folder has none yet (or ``figure`` asks)."""
    root = Path(root)
    reader = DatasetReader(root)
    synced = sync_folder(root, config.sync_hash or None)  # a hash, a prefix, or the newest
    if config.sync_hash != synced.name:
        config = SaliencyConfig(**{**config.to_dict(), "sync_hash": synced.name})
    have = [
        i for i in reader.episode_indices() if (synced / f"{episode_name(i)}.parquet").is_file()
    ]
    subset = episodes is not None
    if episodes is None:
        episodes = have
    else:
        episodes = list(dict.fromkeys(episodes))
        lacking = sorted(set(episodes) - set(have))
        if lacking:
            raise GazedriveError(
                f"{synced}: no synced gaze for episode(s) {', '.join(map(str, lacking))} of "
                f"{root}; sync them first"
            )
    if not episodes:
        raise GazedriveError(f"{synced}: holds no synced episode of {root}")
    out = root / constants.SALMAPS_DIR / config.config_hash()
    shown = None
    for i in tqdm(episodes, desc="salmaps", unit="ep", disable=not progress):
        points = load_sync(root, config.sync_hash, i)
        frames = reader.load_frames(i)
        if len(points) != len(frames):
            raise GazedriveError(
                f"{synced / episode_name(i)}.parquet: {len(points)} rows but "
                f"the episode has {len(frames)} frames; rerun gazedrive sync"
            )
        arrays = episode_maps(
            frames,
            points[["x", "y"]].to_numpy(np.float32),
            points["valid"].to_numpy(bool),
            config,
            hud_rows=reader.dataset_info.hud_rows,
        )
        with atomic_path(out / f"{episode_name(i)}.npz") as tmp:
            np.savez_compressed(tmp, **arrays)
        if shown is None or (arrays["valid"].sum() and not shown[1]["valid"].sum()):
            shown = (frames, arrays)
    config.save(out / "config.json")
    from gazedrive.gaze.maps.figures import overlay_figure

    overview = out / "overview.png"
    # A subset keeps the folder's picture: redrawing it from a few new episodes would cost a
    # figure per DAgger round and show less of the data than the one there.
    draw = [overview] if not (subset and overview.is_file()) else []
    for path in {*draw, *([Path(figure)] if figure else [])}:
        overlay_figure(shown[0], shown[1], path)
    return out
