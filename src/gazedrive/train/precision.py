"""Training precision: which of fp32 and bf16 a run trains in, and where bf16 is native."""

from __future__ import annotations

import torch

from gazedrive.machine import native_bf16
from gazedrive.train.defaults import BF16_AUTO_TASKS, PRECISIONS


def bf16_supported(device: str = "cpu") -> bool:
    """bf16 that is computed, not emulated: oneDNN reports bf16 support on any AVX-512 CPU
    (it emulates it there, and RoadSal then trained no faster than fp32), so on the CPU it
    also takes AVX512-BF16 or AMX in the CPU flags."""
    if device == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
    return bool(
        torch.backends.mkldnn.is_available()
        and torch.ops.mkldnn._is_mkldnn_bf16_supported()
        and native_bf16()
    )


def resolve_precision(task: str, precision: str, device: str = "cpu") -> str:
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    if precision == "auto":
        return "bf16" if task in BF16_AUTO_TASKS and bf16_supported(device) else "fp32"
    return precision
