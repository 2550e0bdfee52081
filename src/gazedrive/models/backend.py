"""The inference backend of a driver run, chosen by measurement on the CPU it runs on.

A driver run can answer frames → actions four ways:

- ``torch``:     :class:`~gazedrive.models.pipeline.Pipeline` in fp32, the reference;
- ``int8``:      :func:`~gazedrive.models.int8.fast_pipeline`, static int8 convolutions frozen
                 into TorchScript (one-frame drivers without the speed only);
- ``onnx``:      the graph of :func:`~gazedrive.models.export.export_onnx` in ONNX Runtime fp32;
- ``onnx_int8``: that graph statically quantized by ``onnxruntime.quantization`` (QDQ, int8
                 weights per channel, activation ranges calibrated on training frames; static,
                 so a frame's actions do not depend on the other frames of its batch, which
                 dynamic quantization's per-batch scales would break).

Which is fastest depends on the CPU (int8 pays with VNNI or AMX, ONNX Runtime fp32 wins
without them) and on the model, so :func:`choose_backend` times them all once, on one thread
(closed-loop workers run one thread each), at the batch that matters for the purpose —
1 for watching a drive (``interactive``), :data:`CLOSED_LOOP_BATCH` (a lockstep group) for
closed-loop evaluation — measures each one's largest action difference to ``torch`` on
frames of the run's dataset, and caches the result in ``RUN/backend.json`` (keyed by the
CPU and the library versions; void once the weights change). It returns the fastest backend
within the purpose's tolerance:

- ``closed_loop``: :data:`EVAL_TOLERANCE`, and never an int8 backend — evaluation results
  must be those of the fp32 model, only computed faster;
- ``interactive``: :data:`APPROX_TOLERANCE`, int8 allowed.

:class:`BackendPolicy` is the closed-loop policy factory (a
:class:`gazedrive.policy_factory.PolicyFactory`, like ``RunPolicy``) that
``sim.lockstep.run_groups`` calls in each worker. ONNX graphs are kept in ``RUN/backend/``.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import torch

from gazedrive.data.frames import history_index
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.io import read_json, write_json
from gazedrive.machine import cpu_features, cpu_name
from gazedrive.models.backend_build import BACKENDS, Unavailable, build
from gazedrive.models.io import ATTENTION_FILE, WEIGHTS_FILE
from gazedrive.models.pipeline import Pipeline
from gazedrive.models.run_info import CONFIG_FILE, RunInfo
from gazedrive.policy_factory import PolicyFactory

INT8 = frozenset({"int8", "onnx_int8"})  # change actions: never used for evaluation
CLOSED_LOOP_BATCH = 5  # = sim.lockstep.GROUP_SIZE (models may not import sim; a test checks)
PURPOSES = {"interactive": 1, "closed_loop": CLOSED_LOOP_BATCH}
# Closed loop may use a backend only if it computes the fp32 model's actions up to float32
# rounding: a different order of the same fp32 sums moves an action by ~1e-7..1e-6 (ONNX
# Runtime fp32 measured 1e-7..5e-7), int8 by 1e-3..1e-2; 1e-5 admits the first, never the second.
EVAL_TOLERANCE = 1e-5
# Watching a drive (drive --model) may trade exactness for speed up to 2.5 % of the steering
# range: large enough for calibrated int8 (≤ 2e-2 measured), small enough that a wrong
# quantization (wrong ranges, several tenths) is refused.
APPROX_TOLERANCE = 0.05
TOLERANCES = {"interactive": APPROX_TOLERANCE, "closed_loop": EVAL_TOLERANCE}
CACHE_FILE = "backend.json"
GRAPH_DIR = "backend"
FORMAT = 1


@dataclass
class BackendChoice:
    """The chosen backend and what it was chosen from (milliseconds per call, by batch)."""

    backend: str
    purpose: str
    batch: int
    tolerance: float
    ms: dict[str, dict[int, float]]  # backend → batch → median ms per call
    max_diff: dict[str, float]  # backend → max |Δaction| to torch fp32 on the frames
    unavailable: dict[str, str] = field(default_factory=dict)  # backend → why not offered
    frames: str = ""  # what the actions were compared on
    cached: bool = False

    def eligible(self) -> list[str]:
        return [
            b
            for b in self.ms
            if self.max_diff[b] <= self.tolerance
            and not (self.purpose == "closed_loop" and b in INT8)
        ]

    def summary(self) -> str:
        times = ", ".join(f"{b} {self.ms[b][self.batch]:.3f} ms" for b in BACKENDS if b in self.ms)
        return (
            f"{self.backend} (fastest of batch {self.batch} within {self.tolerance:.0e} of torch "
            f"fp32{', no int8' if self.purpose == 'closed_loop' else ''}: {times})"
        )


def machine_key() -> str:
    """What the timings depend on: the CPU and the libraries' versions."""
    import onnxruntime as ort

    flags = ",".join(f for f, on in cpu_features().items() if on) or "no AVX2"
    return f"{cpu_name()} [{flags}] torch {torch.__version__} onnxruntime {ort.__version__}"


def weights_hash(run: str | Path) -> str:
    """sha256 of what the run's pipeline is built from: its config and weight files."""
    run = Path(run)
    digest = hashlib.sha256()
    for name in (CONFIG_FILE, WEIGHTS_FILE, ATTENTION_FILE):
        if (run / name).is_file():
            digest.update((run / name).read_bytes())
    return digest.hexdigest()


def measure(
    pipeline,
    frames,
    speeds,
    calibration,
    cal_speeds,
    graphs,
    tag="run",
    batches=(1, CLOSED_LOOP_BATCH),
    rounds: int = 5,
    calls: int = 10,
) -> dict:
    """Time every offered backend on one thread, interleaved in ``rounds`` so machine load
    hits all alike (median of ``rounds × calls`` calls per batch), and compare its actions
    with torch fp32 on ``frames``. Returns the cache entry (JSON-ready)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        acts, unavailable = {}, {}
        for b in BACKENDS:
            try:
                acts[b] = build(b, pipeline, graphs, calibration, cal_speeds, tag)
            except Unavailable as exc:
                unavailable[b] = str(exc)
        s = speeds if pipeline.takes_speed else None
        reference = pipeline.act(frames, s)
        diff = {b: float(np.abs(act(frames, s) - reference).max()) for b, act in acts.items()}
        ms: dict[str, dict[int, float]] = {b: {} for b in acts}
        for n in batches:
            x, v = np.ascontiguousarray(frames[:n]), (None if s is None else s[:n])
            times: dict[str, list[float]] = {b: [] for b in acts}
            for act in acts.values():  # warm-up
                for _ in range(3):
                    act(x, v)
            for _ in range(rounds):
                for b, act in acts.items():
                    for _ in range(calls):
                        started = time.perf_counter()
                        act(x, v)
                        times[b].append(time.perf_counter() - started)
            for b in acts:
                ms[b][n] = float(np.median(times[b]) * 1e3)
    finally:
        torch.set_num_threads(threads)
    return {
        "ms": {b: {str(n): t for n, t in m.items()} for b, m in ms.items()},
        "max_diff": diff,
        "unavailable": unavailable,
        "measured": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def pick(entry: dict, purpose: str, cached: bool = False) -> BackendChoice:
    """The fastest backend of a measurement within the purpose's tolerance."""
    if purpose not in PURPOSES:
        raise ValueError(f"purpose must be one of {', '.join(PURPOSES)}, got {purpose!r}")
    batch = PURPOSES[purpose]
    choice = BackendChoice(
        "torch",
        purpose,
        batch,
        TOLERANCES[purpose],
        {b: {int(n): t for n, t in m.items()} for b, m in entry["ms"].items()},
        dict(entry["max_diff"]),
        dict(entry["unavailable"]),
        entry.get("frames", ""),
        cached,
    )
    choice.backend = min(choice.eligible(), key=lambda b: choice.ms[b][batch])
    return choice


def choose_backend(
    run: str | Path,
    purpose: str = "interactive",
    refresh: bool = False,
    rounds: int = 5,
    calls: int = 10,
    timer: Callable[..., dict] | None = None,
) -> BackendChoice:
    """The fastest backend of the run's driver on this machine for ``purpose``, within its
    tolerance of torch fp32; measured once per CPU and weights, then read from
    ``RUN/backend.json`` (``refresh``: measure again). ``timer`` takes :func:`measure`'s
    arguments and returns its entry (default :func:`measure`): a caller that must know
    whether this call timed anything (the cache's test) passes one that counts its calls."""
    run = Path(run)
    if purpose not in PURPOSES:
        raise ValueError(f"purpose must be one of {', '.join(PURPOSES)}, got {purpose!r}")
    path, key, weights = run / CACHE_FILE, machine_key(), weights_hash(run)
    cache = read_json(path, "a backend cache") if path.is_file() else {}
    if cache.get("format") != FORMAT:
        cache = {"format": FORMAT, "machines": {}}
    entry = cache["machines"].get(key)
    if entry is not None and entry.get("weights") == weights and not refresh:
        return pick(entry, purpose, cached=True)
    pipeline = Pipeline.from_run(run)
    frames, speeds, calibration, cal_speeds, source = sample_frames(run, pipeline)
    graphs = _graph_dir(run, weights)
    entry = (timer or measure)(
        pipeline,
        frames,
        speeds,
        calibration,
        cal_speeds,
        graphs,
        weights[:12],
        rounds=rounds,
        calls=calls,
    )
    entry.update(weights=weights, frames=source)
    cache["machines"][key] = entry
    write_json(path, cache)
    return pick(entry, purpose)


def _graph_dir(run: Path, weights: str) -> Path:
    """RUN/backend/, cleared of the graphs of other weights."""
    graphs = run / GRAPH_DIR
    graphs.mkdir(exist_ok=True)
    for old in graphs.glob("*.onnx"):
        if not old.name.startswith(weights[:12]):
            old.unlink()
    return graphs


def load_backend(run: str | Path, name: str):
    """Backend ``name`` of the run's driver as ``act`` (frames [, speeds] → actions)."""
    if name not in BACKENDS:
        raise GazedriveError(f"backend must be one of {', '.join(BACKENDS)}, got {name!r}")
    run = Path(run)
    pipeline = Pipeline.from_run(run)
    if name == "torch":  # the reference: no graphs, nothing written into the run
        return pipeline.act
    weights = weights_hash(run)
    calibration = cal_speeds = None
    graphs = _graph_dir(run, weights)
    if name == "int8" or (name == "onnx_int8" and not any(graphs.glob("*-onnx_int8.onnx"))):
        _, _, calibration, cal_speeds, _ = sample_frames(run, pipeline)
    try:
        return build(name, pipeline, graphs, calibration, cal_speeds, weights[:12])
    except Unavailable as exc:
        raise Unavailable(f"{run}: backend {name} is not available: {exc}") from exc


def check_exact_backend(run: str | Path, name: str) -> float:
    """Build backend ``name`` of the run and check its actions on the run's sample frames
    are within :data:`EVAL_TOLERANCE` of torch fp32's; returns the largest difference."""
    pipeline = Pipeline.from_run(run)
    frames, speeds, _, _, _ = sample_frames(run, pipeline, calibration=False)
    speeds = speeds if pipeline.takes_speed else None
    got, ref = load_backend(run, name)(frames, speeds), pipeline.act(frames, speeds)
    diff = float(np.abs(np.asarray(got) - ref).max())
    if not diff <= EVAL_TOLERANCE:
        raise GazedriveError(
            f"{run}: backend {name}'s actions differ from torch fp32's by {diff:.2g} "
            f"(> {EVAL_TOLERANCE:g}); evaluate with --backend torch"
        )
    return diff


class BackendPolicy(PolicyFactory):
    """A driver run as a closed-loop policy factory, like ``RunPolicy``, on the backend
    :func:`choose_backend` picks for ``purpose`` (chosen here, in the calling process, so
    workers do not time anything) or on ``backend`` if given."""

    def __init__(self, run: str | Path, purpose: str = "closed_loop", backend: str = "auto"):
        self.run = str(run)
        self.history = RunInfo.read(run).frame_history
        self.choice = choose_backend(run, purpose) if backend == "auto" else None
        self.backend = self.choice.backend if self.choice else backend
        if purpose == "closed_loop" and self.backend in INT8:
            raise GazedriveError(f"{self.backend} changes the actions: never for closed loop")

    def build(self):
        return load_backend(self.run, self.backend)


# The frames the backends are compared on and int8 is calibrated on: the run's own test and
# training episodes (stacked for a frame history, with their speeds), or seeded random frames
# for a run without its dataset.

SAMPLES = 64  # frames compared against torch (and int8 calibration frames)


def sample_frames(
    run: str | Path | None, pipeline: Pipeline, n: int = SAMPLES, calibration: bool = True
):
    """Frames to compare on (the run's test episodes) and to calibrate int8 on (its training
    episodes; None, None without ``calibration``), stacked for a frame history, with their
    speeds; random frames without a dataset. Returns (frames, speeds, calibration,
    calibration speeds, description)."""
    data = RunInfo.read(run).data if run else None
    if data and (Path(data) / "meta").is_dir():
        reader = DatasetReader(data)
        test = reader.episode_indices("test") or reader.episode_indices()
        train = reader.episode_indices("train") or test
        return (
            *episode_frames(reader, test, pipeline, n),
            *(episode_frames(reader, train, pipeline, n) if calibration else (None, None)),
            f"{n} frames of {data} test episodes {test}",
        )
    rng = np.random.default_rng(0)
    shape = (2 * n, *_sample(pipeline))
    frames = rng.integers(0, 256, shape, dtype=np.uint8)
    speeds = rng.uniform(0, 100, 2 * n).astype(np.float32)
    return frames[:n], speeds[:n], frames[n:], speeds[n:], f"{n} random frames"


def _sample(pipeline: Pipeline) -> tuple[int, ...]:
    k, shape = pipeline.history[0], (*pipeline.frame_shape, 3)
    return shape if k == 1 else (k, *shape)


def episode_frames(reader: DatasetReader, episodes: list[int], pipeline: Pipeline, n: int):
    frames = np.concatenate([reader.load_frames(e) for e in episodes])
    tables = [reader.load_table(e) for e in episodes]
    speeds = np.concatenate([t["speed"].to_numpy(np.float32) for t in tables])
    owner = np.concatenate([np.full(len(t), e) for t, e in zip(tables, episodes, strict=True)])
    rows = np.linspace(0, len(frames) - 1, min(n, len(frames))).round().astype(int)
    k, stride = pipeline.history
    if k > 1:
        return frames[history_index(owner, k, stride)[rows]], speeds[rows]
    return frames[rows], speeds[rows]
