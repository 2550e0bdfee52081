"""Gaze → one point per frame, as in section 2.1 of the paper, vectorised.

1. Clock: the tracker runs on its own clock. Markers logged on both sides (the key press
   that starts a recording, the one that ends it) align it to the simulator clock: with two
   or more common markers a least-squares line ``sim = a + b·tracker`` (offset and drift),
   with one an offset only (b = 1). A fitted drift beyond ``max_drift_ppm`` means the
   markers do not belong together (wrong key mapping) and is refused.
2. Usable samples: valid, finite, and (``drop_off_frame``) inside the frame. Invalid samples
   (blinks, lost tracking) are never used.
3. Reference sample of a frame: the latest usable sample at or before the frame's time, and
   no older than ``max_age_s`` (after a blink the frame gets no gaze rather than a stale one).
4. Window: the reference plus the ``window - 1`` samples before it *in the stream* (the
   paper's "previous four gaze points"). Unusable ones among them are dropped, not replaced
   by older ones, so the window never reaches back across a blink.
5. Outliers: window samples farther than ``outlier_radius_frac`` × frame width (10 px of 227
   in the paper) from the reference are dropped. One exception, where the paper's rule would
   keep the wrong sample: when the reference itself has no other usable window sample within
   the radius while more than half of the window's usable samples lie within the radius of
   the newest of the others, the reference is the lone outlier. It is dropped, and the
   radius is measured from that newest other sample instead (so a one-sample glitch does
   not replace four agreeing samples). A real saccade looks the same for one sample: the
   frame then lags the jump by one sample, and the next frame follows it.
6. Weighted mean with weights ``weight_decay**k`` for the k-th sample back (k = 0 is the
   reference): 1, 0.8, 0.64, 0.512, 0.41 by default. The paper says only that the reference
   weighs most and the others decay; these values are ours and configurable.
7. Frames without a reference are flagged ``valid = False`` with NaN coordinates, never
   filled in.

Output: ``<root>/sync/<config hash>/ep_XXXXXX.parquet`` (frame_index, x, y, valid,
n_samples), ``config.json`` and ``clock.json`` (the fitted offset/drift per episode).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
from tqdm import tqdm

from gazedrive import constants
from gazedrive.data.folders import episode_name, pick_config_folder
from gazedrive.data.read_errors import TO_PANDAS_ERRORS, reason
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.gaze.stream import GazeStream, read_stream, stream_episodes
from gazedrive.gaze.sync.clock import ClockFit, fit_clock
from gazedrive.gaze.sync.config import SyncConfig
from gazedrive.gaze.sync.points import sync_points
from gazedrive.io import atomic_path, read_json, write_json


def sync_episode(
    stream: GazeStream,
    frame_t: np.ndarray,
    sim_markers: dict[str, float],
    config: SyncConfig,
    width: int,
    height: int,
    where: str = "stream",
) -> tuple[pd.DataFrame, ClockFit]:
    fit = fit_clock(stream.markers, sim_markers, where, config.max_drift_ppm)
    usable = stream.valid & np.isfinite(stream.x) & np.isfinite(stream.y)
    if config.drop_off_frame:
        usable &= (stream.x >= 0) & (stream.x < width) & (stream.y >= 0) & (stream.y < height)
    points = sync_points(fit.to_sim(stream.t), stream.x, stream.y, usable, frame_t, config, width)
    return points, fit


def sync_dir(root: str | Path, config: SyncConfig) -> Path:
    return Path(root) / constants.SYNC_DIR / config.config_hash()


def sync_dataset(
    root: str | Path,
    config: SyncConfig,
    progress: bool = True,
    episodes: list[int] | None = None,
) -> pd.DataFrame:
    """Sync every episode that has a gaze stream (or only ``episodes``, each of which must
    have one); return a per-episode summary.

    ``episodes`` adds to the folder: the other episodes' files stay, and so do their
    ``clock.json`` entries (the file is read, merged and replaced atomically, never written
    through a hard link), so DAgger syncs each round's new drives into the folder its base
    run trained with."""
    reader = DatasetReader(root)
    have = set(stream_episodes(root))
    subset = episodes is not None
    if episodes is None:
        episodes = [i for i in reader.episode_indices() if i in have]
    else:
        episodes, known = list(dict.fromkeys(episodes)), set(reader.episode_indices())
        lacking = [i for i in episodes if i not in known or i not in have]
        if lacking:
            raise GazedriveError(
                f"{Path(root) / constants.GAZE_DIR}: no episode or no gaze stream for episode(s) "
                f"{', '.join(map(str, lacking))}; sync needs both"
            )
    if not episodes:
        raise GazedriveError(
            f"{Path(root) / constants.GAZE_DIR}: no gaze streams for this dataset's episodes; run "
            "`gazedrive gaze synth` or a `gazedrive gaze import-*` first"
        )
    height, width = reader.dataset_info.height, reader.dataset_info.width
    # Read and align everything first: a bad stream stops the run before anything is written.
    results = []
    for i in tqdm(episodes, desc="sync", unit="ep", disable=not progress):
        stream = read_stream(root, i)
        table, meta = reader.load_table(i), reader.load_meta(i)
        where = f"{Path(root) / constants.GAZE_DIR / episode_name(i)}.parquet"
        points, fit = sync_episode(
            stream,
            table[constants.TIMESTAMP].to_numpy(np.float64),
            meta.get("sync_markers") or {},
            config,
            width,
            height,
            where,
        )
        results.append((i, points, fit, stream.source))
    out = sync_dir(root, config)
    rows, clocks = [], _saved_clocks(out) if subset else {}
    for i, points, fit, source in results:
        with atomic_path(out / f"{episode_name(i)}.parquet") as tmp:
            pq.write_table(pa.Table.from_pandas(points, preserve_index=False), tmp)
        rows.append(
            {
                constants.EPISODE_INDEX: i,
                "source": source,
                "frames": len(points),
                "valid_frames": int(points["valid"].sum()),
                "valid_fraction": float(points["valid"].mean()),
                "drift_ppm": fit.drift_ppm,
            }
        )
        clocks[episode_name(i)] = {
            "offset_s": fit.offset,
            "scale": fit.scale,
            "tracker_ref_s": fit.tracker_ref,
            "drift_ppm": fit.drift_ppm,
            "markers": list(fit.markers),
        }
    write_json(out / "clock.json", clocks)
    config.save(out / "config.json")
    return pd.DataFrame(rows)


def _saved_clocks(folder: Path) -> dict:
    """The folder's clock.json entries, to keep when a subset of episodes is synced (none
    if the folder has no such file yet)."""
    path = folder / "clock.json"
    return read_json(path, "the sync clock fits") if path.is_file() else {}


def load_sync(root: str | Path, sync_hash: str, episode: int) -> pd.DataFrame:
    path = Path(root) / constants.SYNC_DIR / sync_hash / f"{episode_name(episode)}.parquet"
    if not path.is_file():
        raise GazedriveError(f"{path}: no synced gaze for episode {episode}; run gazedrive sync")
    try:
        table = pq.read_table(path).to_pandas()
    except TO_PANDAS_ERRORS as exc:  # also damaged pandas metadata
        raise GazedriveError(f"{path}: corrupt sync file ({reason(exc)})") from exc
    _check_columns(table, path)
    return table


SYNC_COLUMNS = ("frame_index", "x", "y", "valid", "n_samples")


def _check_columns(table: pd.DataFrame, path: Path) -> None:
    """The columns every reader of a sync file uses, with their types: checked where it is
    read, so salmaps or training on a damaged file stop with its name, not deep in numpy."""
    missing = [c for c in SYNC_COLUMNS if c not in table]
    if missing:
        raise GazedriveError(f"{path}: missing column(s) {', '.join(missing)}")
    if table["valid"].dtype != np.bool_:
        raise GazedriveError(f"{path}: column 'valid' is {table['valid'].dtype}; expected bool")
    for column in ("x", "y"):
        if not pd.api.types.is_float_dtype(table[column]):
            raise GazedriveError(
                f"{path}: column {column!r} is {table[column].dtype}; expected float32"
            )
        if not np.isfinite(table[column].to_numpy()[table["valid"].to_numpy()]).all():
            raise GazedriveError(f"{path}: column {column!r} is not finite where 'valid' is set")


def sync_folder(root: str | Path, sync_hash: str | None = None) -> Path:
    """``<root>/sync/<hash>/`` by hash or unique prefix, else the newest complete one."""
    return pick_config_folder(
        Path(root) / constants.SYNC_DIR, sync_hash, "sync output", f"`gazedrive sync` on {root}"
    )


def latest_sync(root: str | Path) -> str:
    """Hash of the newest complete sync folder (:func:`sync_folder` without a hash)."""
    return sync_folder(root).name
