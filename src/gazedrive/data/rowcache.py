"""An uncompressed on-disk cache of training's model-ready rows, read back batch by batch.

Frames are stored per episode in compressed npz files, which cannot be read by row. A
dataset larger than the memory budget is therefore first written, episode by episode, as
the very arrays training holds in memory (uint8 frames after the HUD mask and resize,
float targets) into raw row-major files::

    <cache>/<recipe hash>/ep_000042.json          header: rows, columns, the source files
    <cache>/<recipe hash>/ep_000042.<column>.bin  rows × row bytes, nothing else

A *recipe* is everything besides the episode that decides the rows (which loader, its
parameters, the salmaps folder, the cache format); an entry is per episode, so a DAgger
round that adds episodes builds only the new ones, and one whose split moves episodes
between fit and validation rebuilds nothing. An entry is valid while its header's source
files keep their size and modification time; otherwise it is rebuilt. The header is
written last (atomically, like every file here), so a killed build leaves no entry that
looks complete.

The cache folder is ``<root>/.cache/rows`` (a dot folder: reproduce's copies and
fingerprints of a dataset skip it), or, when the dataset is read-only, ``rows/<id>`` under
gazedrive's user cache (``$GAZEDRIVE_CACHE_DIR``, else ``~/.cache/gazedrive``). Deleting
it is always safe.

:class:`DiskRows` is one column over the episode files: ``index_select`` gathers a batch's
rows with one ``preadv`` per run of consecutive rows into a fresh buffer. Reading into a
buffer, rather than indexing a memory map, keeps the file's pages in the page cache (shared,
evictable) and out of the process's resident set, which therefore stays at about the
model plus a few batches whatever the dataset's size.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import tempfile
import warnings
from collections import OrderedDict
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gazedrive.data.folders import episode_name
from gazedrive.errors import GazedriveError
from gazedrive.io import TMP_PREFIX, atomic_path, read_json, write_json

CACHE_VERSION = 1  # bump when the rows a recipe gives change (e.g. model_frames' transform)
DATASET_CACHE = Path(".cache") / "rows"
ENV_CACHE_DIR = "GAZEDRIVE_CACHE_DIR"
# Columns with rows above this many bytes stay on disk; smaller ones (actions, speed, the
# episode id: a few bytes a row) are read into memory whole.
DISK_ROW_BYTES = 256
OPEN_FILES = 128  # the most episode files a column keeps open at once


def user_cache_dir() -> Path:
    """gazedrive's per-user cache: ``$GAZEDRIVE_CACHE_DIR``, else ``$XDG_CACHE_HOME/gazedrive``
    or ``~/.cache/gazedrive`` (where the machine timings of --precision auto live too)."""
    if os.environ.get(ENV_CACHE_DIR):
        return Path(os.environ[ENV_CACHE_DIR])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "gazedrive"


def cache_folder(root: Path) -> Path | None:
    """Where the row cache of the dataset ``root`` lives: ``<root>/.cache/rows``, or, for a
    dataset that cannot be written, ``<user cache>/rows/<id of root>`` (said in a warning);
    None when neither can be written."""
    root = Path(root)
    dataset_id = hashlib.sha256(os.path.realpath(root).encode()).hexdigest()[:16]
    for folder in (root / DATASET_CACHE, user_cache_dir() / "rows" / dataset_id):
        try:  # a write that works, not os.access: root may write anywhere
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.NamedTemporaryFile(dir=folder, prefix=TMP_PREFIX):
                pass
        except OSError:
            continue
        if folder != root / DATASET_CACHE:
            warnings.warn(
                f"{root}: not writable; the training row cache is in {folder}", stacklevel=2
            )
        return folder
    return None


def _digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()[:16]


def _stat(path: Path) -> list[int]:
    st = path.stat()
    return [st.st_size, st.st_mtime_ns]


class RowCache:
    """The entries of one recipe in a cache folder (see the module docstring)."""

    def __init__(self, folder: Path, recipe: dict[str, Any]) -> None:
        self.recipe = {**recipe, "cache_version": CACHE_VERSION}
        self.hash = _digest(self.recipe)
        self.folder = Path(folder) / self.hash

    def _header_path(self, index: int) -> Path:
        return self.folder / f"{episode_name(index)}.json"

    def _column_path(self, index: int, column: str) -> Path:
        return self.folder / f"{episode_name(index)}.{column}.bin"

    def _valid(self, index: int, sources: list[Path]) -> dict[str, Any] | None:
        path = self._header_path(index)
        if not path.is_file():
            return None
        try:
            header = read_json(path, "row cache header")
            if header.get("recipe") != self.recipe:
                return None
            if header.get("sources") != {str(p): _stat(p) for p in sources}:
                return None
            for name, col in header["columns"].items():
                row_bytes = np.dtype(col["dtype"]).itemsize * int(np.prod(col["shape"]))
                if self._column_path(index, name).stat().st_size != header["rows"] * row_bytes:
                    return None
        except (GazedriveError, OSError, KeyError, TypeError, ValueError):
            return None  # a damaged entry is rebuilt, never trusted
        return header

    def entry(
        self,
        index: int,
        sources: list[Path],
        build: Callable[[], dict[str, np.ndarray]],
    ) -> dict[str, Any]:
        """Episode ``index``'s header (``rows``, ``columns``: name → dtype and row shape),
        built with ``build()`` (arrays with equal first dimensions) unless a valid entry
        exists for the current ``sources``."""
        header = self._valid(index, sources)
        if header is not None:
            return header
        arrays = build()
        rows = {len(a) for a in arrays.values()}
        if len(rows) != 1:
            raise ValueError(f"episode {index}: columns of unequal lengths {sorted(rows)}")
        columns = {}
        for name, array in arrays.items():
            array = np.ascontiguousarray(array)
            with atomic_path(self._column_path(index, name)) as tmp:
                array.tofile(tmp)
            columns[name] = {"dtype": array.dtype.str, "shape": list(array.shape[1:])}
        header = {
            "recipe": self.recipe,
            "episode": index,
            "rows": rows.pop(),
            "columns": columns,
            "sources": {str(p): _stat(p) for p in sources},
        }
        write_json(self._header_path(index), header)  # last: the entry's commit point
        return header

    def columns(
        self, episodes: list[int], headers: list[dict[str, Any]]
    ) -> dict[str, torch.Tensor | DiskRows]:
        """The episodes' rows in order, as one column per name: large rows as
        :class:`DiskRows`, small ones read into a tensor."""
        out: dict[str, torch.Tensor | DiskRows] = {}
        for name, col in headers[0]["columns"].items():
            dtype, shape = np.dtype(col["dtype"]), tuple(col["shape"])
            segments = [
                (self._column_path(i, name), h["rows"])
                for i, h in zip(episodes, headers, strict=True)
            ]
            rows = DiskRows(segments, shape, dtype)
            if rows.row_bytes > DISK_ROW_BYTES:
                out[name] = rows
            else:
                out[name] = rows[:]
                rows.close()
        return out


class DiskRows:
    """A column of fixed-shape rows kept in raw files (one per episode, in row order); reads
    return tensors with exactly the values and layout an in-memory tensor would give."""

    def __init__(self, segments: list[tuple[Path, int]], row_shape: tuple[int, ...], dtype) -> None:
        self.paths = [Path(p) for p, _ in segments]
        counts = np.array([n for _, n in segments], dtype=np.int64)
        self.starts = np.concatenate([[0], np.cumsum(counts)])  # row offset of each segment
        self.row_shape, self.np_dtype = tuple(row_shape), np.dtype(dtype)
        self.row_bytes = self.np_dtype.itemsize * int(np.prod(self.row_shape, dtype=np.int64))
        self._fds: OrderedDict[int, int] = OrderedDict()

    def __len__(self) -> int:
        return int(self.starts[-1])

    @property
    def shape(self) -> torch.Size:
        return torch.Size((len(self), *self.row_shape))

    @property
    def dtype(self) -> torch.dtype:
        return torch.from_numpy(np.zeros(0, self.np_dtype)).dtype

    @property
    def nbytes(self) -> int:
        return len(self) * self.row_bytes

    def segment(self, k: int) -> torch.Tensor:
        """All rows of segment (episode) ``k``."""
        return self[int(self.starts[k]) : int(self.starts[k + 1])]

    def __getitem__(self, key: slice | int) -> torch.Tensor:
        if isinstance(key, slice):
            return self._gather(np.arange(len(self))[key])
        if isinstance(key, int | np.integer):
            n = len(self)
            if not -n <= key < n:
                raise IndexError(f"row {key} out of range for {n} rows")
            return self._gather(np.array([key % n]))[0]
        raise TypeError(f"DiskRows takes a slice or an int, got {type(key).__name__}")

    def index_select(self, dim: int, indices: torch.Tensor) -> torch.Tensor:
        if dim != 0:
            raise ValueError("DiskRows selects rows (dim 0) only")
        rows = indices.numpy().astype(np.int64, copy=False)
        if len(rows) and (rows.min() < 0 or rows.max() >= len(self)):
            raise IndexError(f"index out of range for {len(self)} rows")
        return self._gather(rows)

    def _gather(self, rows: np.ndarray) -> torch.Tensor:
        """The rows in the given order: read in file order, one preadv per run of
        consecutive rows of one file, then put in place."""
        n = len(rows)
        order = np.argsort(rows, kind="stable")
        ordered = rows[order]
        seg = np.searchsorted(self.starts, ordered, side="right") - 1
        local = ordered - self.starts[seg]
        buf = np.empty((n, *self.row_shape), self.np_dtype)
        raw = buf.reshape(n, -1).view(np.uint8) if n else buf
        cut = np.flatnonzero((np.diff(ordered) != 1) | (np.diff(seg) != 0)) + 1
        bounds = [0, *cut.tolist(), n] if n else [0]
        for a, b in itertools.pairwise(bounds):
            self._read(int(seg[a]), int(local[a]) * self.row_bytes, raw[a:b])
        if n < 2 or (np.diff(order) == 1).all():
            return torch.from_numpy(buf)
        out = np.empty_like(buf)
        out[order] = buf
        return torch.from_numpy(out)

    def _read(self, k: int, offset: int, into: np.ndarray) -> None:
        view, fd = memoryview(into).cast("B"), self._fd(k)
        while len(view):
            got = os.preadv(fd, [view], offset)
            if got <= 0:
                raise GazedriveError(
                    f"{self.paths[k]}: row cache file is shorter than its header says "
                    "(delete the cache folder to rebuild it)"
                )
            view, offset = view[got:], offset + got

    def _fd(self, k: int) -> int:
        fd = self._fds.pop(k, None)
        if fd is None:
            fd = os.open(self.paths[k], os.O_RDONLY)
            while len(self._fds) >= OPEN_FILES:
                os.close(self._fds.popitem(last=False)[1])
        self._fds[k] = fd  # most recently used last
        return fd

    def close(self) -> None:
        while self._fds:
            os.close(self._fds.popitem()[1])

    def __del__(self) -> None:
        if hasattr(self, "_fds"):
            self.close()

    def __repr__(self) -> str:
        return f"DiskRows({tuple(self.shape)}, {self.np_dtype}, {len(self.paths)} files)"
