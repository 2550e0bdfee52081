"""A driver's inputs in training: its architecture for a training config, its image input
per batch (the Pipeline's own transforms), and the attention nets' low-resolution output,
precomputed once for every frame."""

from __future__ import annotations

import hashlib
import itertools
from collections import OrderedDict
from pathlib import Path

import numpy as np
import torch
from torch import nn

from gazedrive.data.frames import frames_to_input, stack_history
from gazedrive.data.rowcache import DiskRows, RowCache
from gazedrive.models.attention import (
    TRAINING_ONLY_FUSIONS,
    fusion_channels,
    low_res_attention,
)
from gazedrive.models.attention import driver_input as attention_driver_input
from gazedrive.models.autotasksal import Net1
from gazedrive.models.driver import DriverConfig
from gazedrive.models.salfcn import SalFCN
from gazedrive.train.config import TrainConfig


def driver_config(config: TrainConfig) -> DriverConfig:
    """The driver's architecture for a training config (its inputs and its fusion)."""
    fused = config.input != "raw" and config.fusion not in TRAINING_ONLY_FUSIONS
    return DriverConfig(
        speed_input=config.speed_input,
        speed_head=config.speed_head,
        history=config.history,
        history_stride=config.history_stride,
        frame_channels=fusion_channels(config.fusion) if fused else 3,
        two_stream=fused and config.fusion == "two-stream",
        coverage_head=config.fusion == "coverage-loss",
    )


def driver_input(
    batch: dict[str, torch.Tensor], kind: str, floor: float = 0.0, fusion: str = "multiply"
) -> torch.Tensor:
    """The driver's fp32 image input for a batch (uint8 ``frames``, HUD zeroed, and for
    Model2/3 the precomputed low-resolution ``attn``; (B, K, ...) with a frame history): the
    Pipeline's own transforms, frame by frame, stacked on the channels."""
    frames, attn = batch["frames"], batch.get("attn")
    k = frames.shape[1] if frames.ndim == 5 else 1
    if k > 1:
        frames = frames.reshape(-1, *frames.shape[2:])
        attn = None if attn is None else attn.reshape(-1, *attn.shape[2:])
    if kind == "gaze":  # the true map: fused into the input (perfect-gaze bound) or loss only
        attn = batch["gaze"] if fusion not in TRAINING_ONLY_FUSIONS else None
        kind = "gaze" if attn is not None else "raw"
    x = attention_driver_input(kind, frames_to_input(frames), attn, floor, fusion)
    return stack_history(x, k)


# The frozen attention net's batch when precomputing its maps: fixed, not the validation
# batch, because a batch shape can move a convolution's outputs in their last bits, and a
# driver trained on the maps (Model2 most) amplifies that; 64 is the fastest measured on 2
# AVX2 cores (RoadSal 490 frames/s, 450 in batches of 500).
ATTENTION_BATCH = 64


@torch.inference_mode()
def precompute_attention(
    model: nn.Module,
    frames: torch.Tensor,
    batch_size: int,
    episodes: torch.Tensor | None = None,
) -> torch.Tensor:
    """Low-resolution attention for every frame, once: RoadSal's raw 48×48 output or Net1's
    logits; :func:`driver_input` finishes them per batch exactly as the Pipeline does.

    With ``episodes`` (each frame's episode id, frames grouped by episode), each episode is
    computed on its own, in batches from its first frame, so its output is a function of
    the weights and its frames alone, and is kept in an in-process cache
    (:data:`ATTENTION_CACHE`): a DAgger round re-trains on the previous rounds' episodes
    with the same frozen net, and recomputing them would cost more than the round's
    training; a cached episode gives the very values a recomputation would."""
    model = model.eval()
    kind = attention_kind(model)
    if episodes is None:
        return _batched(kind, model, frames, batch_size)
    ids = episodes.numpy()
    bounds = [0, *(np.flatnonzero(ids[1:] != ids[:-1]) + 1).tolist(), len(ids)]
    cache = ATTENTION_CACHE.for_model(model, batch_size)
    outputs = []
    for a, b in itertools.pairwise(bounds):
        chunk = frames[a:b]
        key = _digest(chunk)
        if key not in cache:
            cache[key] = _batched(kind, model, chunk, batch_size)
        outputs.append(cache[key])
    return torch.cat(outputs) if outputs else torch.zeros(0)


def attention_kind(model: nn.Module) -> str:
    if isinstance(model, Net1):
        return "autotasksal"
    return "salfcn" if isinstance(model, SalFCN) else "roadsal"


@torch.inference_mode()
def attention_row_bytes(model: nn.Module) -> int:
    """Bytes of one frame's low-resolution attention (what :func:`precompute_attention`
    keeps per frame), from one blank frame."""
    out = low_res_attention(attention_kind(model.eval()), model, torch.zeros(1, 3, 96, 96))
    return out.numel() * out.element_size()


@torch.inference_mode()
def precompute_attention_on_disk(
    model: nn.Module,
    frames: DiskRows,
    episodes: list[int],
    cache: Path,
    batch_size: int,
) -> DiskRows:
    """:func:`precompute_attention` with ``episodes`` for frames kept on disk (one segment
    per episode, in order): each episode's output, computed exactly as there, goes into the
    row cache (keyed by the net's weights), so the values are the same and a later run with
    the same frozen net (a DAgger round) reads them instead of recomputing."""
    model = model.eval()
    kind = attention_kind(model)
    rows = RowCache(cache, {"rows": "attention", "model": model_key(model, batch_size)})
    headers = [
        rows.entry(
            i,
            [frames.paths[k]],  # the episode's frame rows: rebuilt with them
            lambda k=k: {"attn": _batched(kind, model, frames.segment(k), batch_size).numpy()},
        )
        for k, i in enumerate(episodes)
    ]
    return rows.columns(episodes, headers)["attn"]


def _batched(kind: str, model: nn.Module, frames: torch.Tensor, batch_size: int) -> torch.Tensor:
    outputs = []
    for start in range(0, len(frames), batch_size):
        x = frames_to_input(frames[start : start + batch_size])
        outputs.append(low_res_attention(kind, model, x))
    return torch.cat(outputs) if outputs else torch.zeros(0)


def _digest(tensor: torch.Tensor) -> str:
    data = np.ascontiguousarray(tensor.numpy())
    return f"{data.shape}:{hashlib.blake2b(data.tobytes(), digest_size=16).hexdigest()}"


def model_key(model: nn.Module, batch_size: int) -> str:
    """The net's class, batch size and a digest of its weights: what its outputs depend on."""
    digest = hashlib.blake2b(digest_size=16)
    for name, tensor in model.state_dict().items():
        digest.update(name.encode())
        digest.update(np.ascontiguousarray(tensor.detach().cpu().numpy()).tobytes())
    return f"{type(model).__name__}:{batch_size}:{digest.hexdigest()}"


class AttentionCache:
    """Per-episode attention outputs of the last :attr:`models` frozen nets used (keyed by
    their weights and the batch size, then by the episode's frame bytes)."""

    models = 2  # a DAgger run needs one; two also keep model2 beside model2_speed

    def __init__(self) -> None:
        self._entries: OrderedDict[str, dict[str, torch.Tensor]] = OrderedDict()

    def for_model(self, model: nn.Module, batch_size: int) -> dict[str, torch.Tensor]:
        key = model_key(model, batch_size)
        entry = self._entries.pop(key, None) or {}
        self._entries[key] = entry  # most recent last
        while len(self._entries) > self.models:
            self._entries.popitem(last=False)
        return entry

    def clear(self) -> None:
        self._entries.clear()


ATTENTION_CACHE = AttentionCache()
