"""The benchmark scripts run, and what they state about work is right (worked by hand)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _script(name: str):
    spec = importlib.util.spec_from_file_location(
        f"bench_{name}", ROOT / "benchmarks" / f"{name}.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_roadsal_training_flops_equal_the_layers_worked_by_hand():
    train = _script("train")
    # Multiply-accumulates per image of RoadSal's forward pass (roadsal.py's shapes):
    conv1 = 96 * 96 * 32 * (5 * 5 * 3)
    conv2 = 48 * 48 * 64 * (3 * 3 * 32)
    conv3 = 24 * 24 * 64 * (3 * 3 * 64)
    fc = 4608 * 2304
    forward = 2 * (conv1 + conv2 + conv3 + fc)
    # Backward: a weight gradient per layer and an input gradient for all but the first
    # (the frame needs none), each as costly as its forward.
    assert train.flops_per_image("roadsal") == 3 * forward - 2 * conv1


def test_training_benchmark_measures_every_variant_on_the_real_train_step():
    train = _script("train")
    rates = dict(train.speed("driver", 8, 1))
    assert "plain eager fp32 (NCHW)" in rates and "gazedrive fp32 channels_last" in rates
    assert all(rate > 0 for rate in rates.values())
    peak, how = train.fp32_peak_gflops(2)
    if Path("/proc/cpuinfo").is_file():
        assert peak > 0 and "FLOPs/cycle" in how
    else:
        pytest.skip("no /proc/cpuinfo")
