"""``gazedrive view``: one episode of a dataset as a single self-contained HTML page.

The page plays the frames (scrubber, play/pause, keyboard), draws the synced gaze point and
the saliency map over them (each with a toggle), the steering / throttle / brake and speed
traces with a cursor at the current frame, and the episode's metadata. Everything is inline
(frames as PNG data URIs, data as JSON, the script and style in the page), so it opens from
disk, offline, and can be mailed. Frames are PNG, not JPEG: CarRacing's flat colours compress
better losslessly (about 1 kB per 96×96 frame) and the viewer shows exactly the recorded
pixels. Long episodes are subsampled to at most ``max_frames`` frames (every k-th); the
traces always keep every frame.

Gaze comes from ``sync/<hash>/`` (the folder the chosen saliency maps were made from when
there are maps, else the newest), falling back to the maps' own gaze point; maps from
``salmaps/<hash>/`` (:class:`gazedrive.data.salmaps.SalmapsReader`, the newest by default).

:func:`episode_video` writes the same episode as a video instead (``gazedrive view DATASET
--video ep.mp4``): the frame beside it under the map and the gaze ring, the time, actions and
speed in a strip below, in real time; MP4 or GIF by the suffix (:mod:`gazedrive.data.video`).
"""

from __future__ import annotations

import base64
import dataclasses
import html
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from gazedrive import constants
from gazedrive.data.folders import episode_name
from gazedrive.data.reader import DatasetReader
from gazedrive.data.salmaps import SalmapsReader
from gazedrive.data.video import Video, video_format, write_video
from gazedrive.errors import GazedriveError
from gazedrive.io import atomic_write
from gazedrive.report.viewer_page import render_page

DISPLAY_PX = 480  # the frame is shown about this wide, in whole-pixel zoom steps
VIDEO_PX = 384  # each of the video's two panels is about this wide (whole-pixel zoom)
GAZE_RGB = (0, 229, 255)  # the page's gaze colour
TRACE_COLUMNS = ("steer", "gas", "brake", "exec_steer", "speed")
INFO_KEYS = ("env_id", "fps", "camera", "frame_shape", "hud_rows")
COLLECT_KEYS = ("seed", "noise", "max_steps", "frame_size")


def png_data_uri(image: np.ndarray) -> str:
    buffer = io.BytesIO()
    Image.fromarray(image).save(buffer, "PNG")  # zlib 6: optimize=True is 6× slower for 8 % less
    return "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode()


def _rounded(values: np.ndarray, digits: int = 4) -> list[float | None]:
    # JSON has no NaN; null marks a missing value, which the page's drawing skips.
    return [None if not math.isfinite(v) else round(float(v), digits) for v in values]


def _choose_episode(reader: DatasetReader, episode: int | None) -> int:
    indices = reader.episode_indices()
    if not indices:
        raise GazedriveError(f"{reader.root}: the dataset has no episodes; run gazedrive collect")
    if episode is None:
        return indices[0]
    if episode not in indices:
        shown = ", ".join(map(str, indices[:20])) + (" ..." if len(indices) > 20 else "")
        raise GazedriveError(f"{reader.root}: no episode {episode}; it has episodes {shown}")
    return episode


def _salmaps(reader: DatasetReader, episode: int, hash_: str | None, shape, length):
    """(SalmapsReader, SalmapEpisode) or (None, None) when there are no maps to show."""
    if not hash_ and not (reader.root / constants.SALMAPS_DIR).is_dir():
        return None, None
    salmaps = SalmapsReader(reader.root, hash_ or None)
    if episode not in salmaps.episode_indices():
        if hash_:
            raise GazedriveError(f"{salmaps.folder}: no saliency maps for episode {episode}")
        return None, None
    return salmaps, salmaps.load(episode, frame_shape=shape, length=length)


def _sync_gaze(root: Path, episode: int, hash_: str | None, length: int, required: bool):
    """(x, y, hash) of the synced gaze per frame, or None when this episode has none (an
    error instead when the user named the sync folder)."""
    from gazedrive.gaze.sync.dataset import latest_sync, load_sync, sync_folder

    if not hash_:
        if not (root / constants.SYNC_DIR).is_dir():
            return None
        hash_ = latest_sync(root)
    elif required:  # the user's --sync: a hash or a unique prefix, as every stage reads it
        hash_ = sync_folder(root, hash_).name
    path = root / constants.SYNC_DIR / hash_ / f"{episode_name(episode)}.parquet"
    if not path.is_file() and not required:
        return None
    table = load_sync(root, hash_, episode)
    x = np.full(length, np.nan)
    y = np.full(length, np.nan)
    idx = table[constants.FRAME_INDEX].to_numpy(int)
    ok = table["valid"].to_numpy(bool) & (idx >= 0) & (idx < length)
    x[idx[ok]], y[idx[ok]] = table["x"].to_numpy(float)[ok], table["y"].to_numpy(float)[ok]
    return x, y, hash_


def _metadata(reader: DatasetReader, episode: int, meta: dict, extra: dict) -> list[tuple]:
    rows: dict[str, Any] = {"dataset": str(reader.root), "episode": episode}
    eps = reader.episodes
    row = eps[eps[constants.EPISODE_INDEX] == episode]
    if len(row):
        rows.update(row.iloc[0].to_dict())
    rows.update({k: v for k, v in meta.items() if not isinstance(v, (dict, list))})
    info = reader.dataset_info
    rows.update({k: getattr(info, k) for k in INFO_KEYS})
    rows["frame_shape"] = list(info.frame_shape)  # shown as info.json writes it
    collect = info.collect
    rows.update({f"collect.{k}": collect[k] for k in COLLECT_KEYS if k in collect})
    rows.update(extra)
    return [(k, _fmt(v)) for k, v in rows.items() if k != constants.EPISODE_INDEX]


def _fmt(value: Any) -> str:
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.4g}"
    if isinstance(value, np.generic):
        value = value.item()
    return str(value)


@dataclass
class _Shown:
    """One episode with what the viewer draws over it: the maps and the gaze per frame."""

    reader: DatasetReader
    index: int
    ep: Any  # the loaded episode (frames, table, meta)
    maps: Any  # SalmapEpisode or None
    gx: np.ndarray | None  # synced gaze point per frame, frame pixels (NaN: none)
    gy: np.ndarray | None
    sigma_frac: float
    extra: dict[str, Any]


def _load_shown(
    dataset: str | Path,
    episode: int | None,
    sync_hash: str | None,
    salmaps_hash: str | None,
    shift: tuple[str, ...] = (),
) -> _Shown:
    reader = DatasetReader(dataset)
    episode = _choose_episode(reader, episode)
    ep = reader.load_episode(episode)
    shown_shift = None
    if shift:
        ep, shown_shift = _reshifted(reader, episode, ep, shift)
    length, (height, width) = len(ep.frames), ep.frames.shape[1:3]
    salmaps, maps = _salmaps(reader, episode, salmaps_hash, (height, width), length)
    named = bool(sync_hash)
    if not named and salmaps is not None:
        sync_hash = salmaps.config.get("sync_hash")  # the gaze the maps were made from
    synced = _sync_gaze(reader.root, episode, sync_hash, length, required=named)
    extra: dict[str, Any] = {}
    if shown_shift:
        extra["shift"] = f"{shown_shift}: frames re-rendered, the recorded actions replayed"
    gx = gy = None
    if synced is not None:
        gx, gy, used = synced
        extra["gaze"] = f"sync/{used}"
    elif maps is not None:
        gx, gy = (np.where(maps.valid, maps.gaze[:, k], np.nan) for k in (0, 1))
        extra["gaze"] = f"salmaps/{salmaps.hash} (gaze points)"
    if gx is not None:
        extra["frames with gaze"] = f"{int(np.isfinite(gx).sum())} of {length}"
    sigma_frac = 20 / 227  # the paper's σ, used for the gaze ring when there are no maps
    if salmaps is not None:
        extra["saliency maps"] = f"salmaps/{salmaps.hash}"
        sigma_frac = float(salmaps.config.get("sigma_frac", sigma_frac))
    return _Shown(reader, episode, ep, maps, gx, gy, sigma_frac, extra)


def _reshifted(
    reader: DatasetReader, episode: int, ep: Any, shift: tuple[str, ...]
) -> tuple[Any, str]:
    """The episode with its frames drawn again under ``shift``: the simulator replays the
    recorded actions on the episode's track (:func:`gazedrive.sim.replay.replay_frames`);
    and the shift's name."""
    from gazedrive.sim.replay import replay_frames
    from gazedrive.sim.shifts import shift_names, variant_name

    names = shift_names(shift)
    info = reader.dataset_info
    where = f"{reader.root}: episode {episode}"
    frames = replay_frames(info.camera, info.width, ep.meta["seed"], ep.table, names, where)
    return dataclasses.replace(ep, frames=frames), variant_name(names)


def build_viewer(
    dataset: str | Path,
    episode: int | None = None,
    out: str | Path | None = None,
    max_frames: int = 1000,
    sync_hash: str | None = None,
    salmaps_hash: str | None = None,
    shift: tuple[str, ...] = (),
) -> Path:
    """Write the viewer page of one episode (the first by default) and return its path;
    with ``shift``, its frames re-rendered under those visual shifts (:func:`_reshifted`)."""
    if max_frames < 1:
        raise GazedriveError(f"--max-frames must be at least 1, got {max_frames}")
    s = _load_shown(dataset, episode, sync_hash, salmaps_hash, shift)
    reader, episode, ep, maps, gx, gy = s.reader, s.index, s.ep, s.maps, s.gx, s.gy
    extra, sigma_frac = s.extra, s.sigma_frac
    length, (height, width) = len(ep.frames), ep.frames.shape[1:3]
    stride = math.ceil(length / max_frames)
    shown = np.arange(0, length, stride)
    if stride > 1:
        extra["frames shown"] = f"every {stride}th: {len(shown)} of {length}"

    table = ep.table
    payload = {
        "episode": episode,
        "fps": float(reader.dataset_info.fps),
        "width": int(width),
        "height": int(height),
        "scale": max(1, DISPLAY_PX // int(width)),
        "stride": int(stride),
        "length": int(length),
        "shown": shown.tolist(),
        "sigma_px": sigma_frac * int(width),
        "frames": [png_data_uri(ep.frames[i]) for i in shown],
        "maps": None if maps is None else [png_data_uri(_map_u8(maps.maps[i])) for i in shown],
        "gaze": None if gx is None else {"x": _rounded(gx, 2), "y": _rounded(gy, 2)},
        "t": _rounded(table[constants.TIMESTAMP].to_numpy(float)),
        "traces": {c: _rounded(table[c].to_numpy(float)) for c in TRACE_COLUMNS if c in table},
    }
    title = f"episode {episode} · {reader.root.name}"
    subtitle = (
        f"{reader.dataset_info.camera} camera, {width}×{height}, "
        f"{length} frames at {payload['fps']:g} fps ({length / payload['fps']:.1f} s)"
    )
    rows = _metadata(reader, episode, ep.meta, extra)
    meta_html = "".join(
        f"<tr><th>{html.escape(k)}</th><td>{html.escape(v)}</td></tr>" for k, v in rows
    )
    page = render_page(title, subtitle, meta_html, payload)
    target = Path(out) if out else reader.root / "view" / f"{episode_name(episode)}.html"
    atomic_write(target, lambda p: p.write_text(page, encoding="utf-8"))
    return target


def _map_u8(saliency: np.ndarray) -> np.ndarray:
    # Maps are stored with peak 1 (zeros without gaze); 8 bits are plenty to see them.
    return np.clip(np.asarray(saliency, np.float32) * 255.0 + 0.5, 0, 255).astype(np.uint8)


def episode_video(
    dataset: str | Path,
    video: str | Path,
    episode: int | None = None,
    max_frames: int = 1000,
    sync_hash: str | None = None,
    salmaps_hash: str | None = None,
    shift: tuple[str, ...] = (),
) -> Video:
    """Write one episode (the first by default) as a video, MP4 or GIF by ``video``'s suffix
    (:mod:`gazedrive.data.video`): the recorded frame beside the same frame under its
    saliency map (red) and the synced gaze point (cyan ring, σ wide), a strip below with the
    time, the actions and the speed. Every k-th frame of an episode longer than
    ``max_frames``, at the dataset's fps / k, so it plays in real time. With ``shift``, the
    frames are re-rendered under those visual shifts (:func:`_reshifted`)."""
    video_format(video)  # a bad name fails before the frames are read
    if max_frames < 1:
        raise GazedriveError(f"--max-frames must be at least 1, got {max_frames}")
    s = _load_shown(dataset, episode, sync_hash, salmaps_hash, shift)
    length, width = len(s.ep.frames), s.ep.frames.shape[2]
    stride = math.ceil(length / max_frames)
    fps = float(s.reader.dataset_info.fps)
    zoom = max(1, VIDEO_PX // int(width))
    frames = (_video_frame(s, i, zoom) for i in range(0, length, stride))
    return write_video(video, frames, fps / stride)


def _video_frame(s: _Shown, i: int, zoom: int) -> np.ndarray:
    from PIL import ImageDraw

    frame = np.repeat(np.repeat(s.ep.frames[i], zoom, axis=0), zoom, axis=1)
    over = frame.astype(np.float32)
    if s.maps is not None:
        a = np.clip(np.asarray(s.maps.maps[i], np.float32), 0, 1) * 0.6
        a = np.repeat(np.repeat(a, zoom, axis=0), zoom, axis=1)[..., None]
        over = (1 - a) * over + a * np.array([255.0, 0.0, 0.0], np.float32)
    right = Image.fromarray(np.clip(over + 0.5, 0, 255).astype(np.uint8))
    draw = ImageDraw.Draw(right)
    gaze = None
    if s.gx is not None and np.isfinite(s.gx[i]) and np.isfinite(s.gy[i]):
        gaze = (float(s.gx[i]), float(s.gy[i]))
        x, y = gaze[0] * zoom, gaze[1] * zoom
        r = max(6.0, s.sigma_frac * s.ep.frames.shape[2] * zoom)
        for w, colour in ((5, (0, 0, 0)), (2, GAZE_RGB)):
            draw.ellipse([x - r, y - r, x + r, y + r], outline=colour, width=w)
            draw.line([x - r * 0.45, y, x + r * 0.45, y], fill=colour, width=w)
            draw.line([x, y - r * 0.45, x, y + r * 0.45], fill=colour, width=w)
    gap = np.full((frame.shape[0], 4, 3), 255, np.uint8)
    both = np.concatenate([frame, gap, np.asarray(right)], axis=1)
    strip = Image.new("RGB", (both.shape[1], 18), (20, 20, 20))
    table = s.ep.table
    text = f"frame {i}  {float(table[constants.TIMESTAMP].iloc[i]):6.2f} s"
    for name, fmt in (("steer", "+.2f"), ("gas", ".2f"), ("brake", ".2f"), ("speed", ".1f")):
        if name in table:
            text += f"  {name} {float(table[name].iloc[i]):{fmt}}"
    if s.gx is not None:
        text += f"  gaze ({gaze[0]:.1f}, {gaze[1]:.1f})" if gaze else "  gaze none"
    ImageDraw.Draw(strip).text((4, 3), text, fill=(255, 255, 255))
    return np.concatenate([both, np.asarray(strip)], axis=0)
