"""Reader of the saliency-map folders ``<root>/salmaps/<hash>/`` (docs/FORMAT.md).

The one reader of that format: training (:func:`gazedrive.data.datasets.load_saliency`),
evaluation, ``check``, the viewer and the ``salmaps`` verb all read through
:class:`SalmapsReader`. The maps are written by :func:`gazedrive.gaze.maps.saliency.salmaps_dataset`
(which computes them); the folder is chosen by :func:`gazedrive.data.folders.pick_config_folder`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from gazedrive import constants
from gazedrive.data.folders import CONFIG_FILE, episode_indices_in, episode_name, pick_config_folder
from gazedrive.data.read_errors import NPZ_ERRORS, reason
from gazedrive.errors import GazedriveError
from gazedrive.io import read_json

SALMAP_KEYS = constants.SALMAP_KEYS


@dataclass
class SalmapEpisode:
    maps: np.ndarray  # float16 (T, H, W), peak 1, zeros where not valid
    gaze: np.ndarray  # float32 (T, 2)
    valid: np.ndarray  # bool (T,)
    aug_frames: np.ndarray  # uint8 (M, H, W, 3)
    aug_maps: np.ndarray  # float16 (M, H, W)
    aug_gaze: np.ndarray  # float32 (M, 2)
    aug_source: np.ndarray  # int32 (M,)
    aug_corner: np.ndarray  # int8 (M,)


def resolve_salmaps_folder(root: Path, config_hash: str | None) -> Path:
    """``<root>/salmaps/<hash>/`` by hash or unique prefix, else the newest complete one."""
    return pick_config_folder(
        Path(root) / constants.SALMAPS_DIR,
        config_hash,
        "saliency maps",
        f"`gazedrive salmaps` on {root}",
    )


class SalmapsReader:
    """One ``salmaps/<hash>/`` folder: chosen by hash (or unique prefix), else the newest
    complete one (a folder is complete once its ``config.json`` exists)."""

    def __init__(self, root: str | Path, config_hash: str | None = None) -> None:
        self.root = Path(root)
        self.folder = resolve_salmaps_folder(self.root, config_hash)
        self.hash = self.folder.name
        # The SaliencyConfig as a dict (gazedrive.gaze.maps.saliency.SaliencyConfig.from_dict types it).
        self.config: dict[str, Any] = read_json(self.folder / CONFIG_FILE, "the saliency config")

    def episode_indices(self) -> list[int]:
        return episode_indices_in(self.folder, ".npz")

    def load(
        self, index: int, frame_shape: tuple[int, int] | None = None, length: int | None = None
    ) -> SalmapEpisode:
        """Read and check one episode's maps; ``frame_shape`` (H, W) and ``length`` T, when
        given, must match the episode's frames."""
        path = self.folder / f"{episode_name(index)}.npz"
        if not path.is_file():
            raise GazedriveError(
                f"{path}: no saliency maps for episode {index} (run `gazedrive salmaps`)"
            )
        try:
            with np.load(path, allow_pickle=False) as npz:
                missing = [k for k in SALMAP_KEYS if k not in npz.files]
                if missing:
                    raise GazedriveError(
                        f"{path}: missing array(s) {', '.join(missing)}; expected "
                        f"{', '.join(SALMAP_KEYS)}"
                    )
                arrays = {k: npz[k] for k in SALMAP_KEYS}
        except NPZ_ERRORS as exc:
            # the arrays decompress as they are read: damaged bytes raise zlib.error here
            raise GazedriveError(f"{path}: corrupt saliency file ({reason(exc)})") from exc
        episode = SalmapEpisode(**arrays)
        check_salmaps(path, episode, frame_shape, length)
        return episode


def check_salmaps(
    path: Path, ep: SalmapEpisode, frame_shape: tuple[int, int] | None, length: int | None
) -> None:
    def fail(key: str, expected: str, got: Any) -> None:
        raise GazedriveError(f"{path}: array {key!r} should be {expected}, got {got}")

    if ep.maps.ndim != 3 or not np.issubdtype(ep.maps.dtype, np.floating):
        fail("maps", "float16 (T, H, W)", f"{ep.maps.dtype} {ep.maps.shape}")
    t, h, w = ep.maps.shape
    if length is not None and t != length:
        fail("maps", f"{length} maps (one per frame)", t)
    if frame_shape is not None and (h, w) != tuple(frame_shape):
        fail("maps", f"frame resolution {frame_shape}", (h, w))
    if ep.valid.shape != (t,) or ep.valid.dtype != np.bool_:
        fail("valid", f"bool ({t},)", f"{ep.valid.dtype} {ep.valid.shape}")
    m = len(ep.aug_maps)
    if ep.aug_frames.shape != (m, h, w, 3) or ep.aug_frames.dtype != np.uint8:
        fail(
            "aug_frames",
            f"uint8 ({m}, {h}, {w}, 3)",
            f"{ep.aug_frames.dtype} {ep.aug_frames.shape}",
        )
    if ep.aug_maps.shape != (m, h, w):
        fail("aug_maps", f"({m}, {h}, {w})", ep.aug_maps.shape)
    if ep.aug_source.shape != (m,):
        fail("aug_source", f"({m},)", ep.aug_source.shape)
    if not np.all(np.isfinite(ep.maps)):
        fail("maps", "finite values", "NaN or inf")
