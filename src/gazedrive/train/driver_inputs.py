"""A driver's inputs in training: its architecture for a training config, its image input
per batch (the Pipeline's own transforms), and the attention nets' low-resolution output,
precomputed once for every frame."""

from __future__ import annotations

import torch
from torch import nn

from gazedrive.data.frames import frames_to_input, stack_history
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


@torch.inference_mode()
def precompute_attention(model: nn.Module, frames: torch.Tensor, batch_size: int) -> torch.Tensor:
    """Low-resolution attention for every frame, once: RoadSal's raw 48×48 output or Net1's
    logits; :func:`driver_input` finishes them per batch exactly as the Pipeline does."""
    model = model.eval()
    kind = (
        "autotasksal"
        if isinstance(model, Net1)
        else "salfcn"
        if isinstance(model, SalFCN)
        else "roadsal"
    )
    outputs = []
    for start in range(0, len(frames), batch_size):
        x = frames_to_input(frames[start : start + batch_size])
        outputs.append(low_res_attention(kind, model, x))
    return torch.cat(outputs) if outputs else torch.zeros(0)
