"""The inference backend chosen by measurement: cached per CPU and weights, every backend
within its stated tolerance of torch fp32, speed and history drivers through ONNX, and the
policy factory driving closed loop as RunPolicy does."""

from __future__ import annotations

import pickle
import shutil

import numpy as np
import pytest
import torch

from gazedrive.cli import main
from gazedrive.data.frames import history_index
from gazedrive.eval.closed_loop import held_out_seeds
from gazedrive.io import read_json, write_json
from gazedrive.models import backend as backends
from gazedrive.models.backend import SAMPLES
from gazedrive.models.io import WEIGHTS_FILE, load_extra, load_model, save_model
from gazedrive.models.pipeline import Pipeline, RunPolicy
from gazedrive.sim.lockstep import GROUP_SIZE, DriveSpec, run_groups
from gazedrive.train.config import resolve_config
from gazedrive.train.loop import fit

QUICK = {"rounds": 2, "calls": 3}  # timings say nothing here; the choice logic is tested


def train(tiny_dataset, folder, **kw):
    config = resolve_config("driver", str(tiny_dataset.root), epochs=1, batch_size=32, **kw)
    fit(config, folder, progress=False)
    return folder


@pytest.fixture(scope="module")
def model1(tiny_dataset, tmp_path_factory):
    return train(tiny_dataset, tmp_path_factory.mktemp("backend") / "model1")


@pytest.fixture(scope="module")
def history_run(tiny_dataset, tmp_path_factory):
    """Given the speed and 3 frames 2 steps apart."""
    folder = tmp_path_factory.mktemp("backend") / "model1h"
    return train(tiny_dataset, folder, speed_input=True, history=3, history_stride=2)


@pytest.fixture(scope="module")
def speed_run(tiny_dataset, tmp_path_factory):
    return train(tiny_dataset, tmp_path_factory.mktemp("backend") / "model1s", speed_input=True)


class CountingTimer:
    """:func:`backends.measure` itself, counting its calls: whether a choice timed anything."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, *args, **kwargs) -> dict:
        self.calls += 1
        return backends.measure(*args, **kwargs)


def copy_run(run, tmp_path):
    return shutil.copytree(run, tmp_path / run.name, ignore=shutil.ignore_patterns("backend*"))


def test_closed_loop_batch_is_the_lockstep_group():
    assert backends.CLOSED_LOOP_BATCH == GROUP_SIZE == backends.PURPOSES["closed_loop"]


def test_choice_is_cached_and_reused(model1, tmp_path):
    run = copy_run(model1, tmp_path)
    timer = CountingTimer()
    first = backends.choose_backend(run, "interactive", **QUICK, timer=timer)
    assert timer.calls == 1 and not first.cached
    cache = read_json(run / backends.CACHE_FILE)
    entry = cache["machines"][backends.machine_key()]
    assert entry["weights"] == backends.weights_hash(run)
    assert set(entry["ms"]) == set(backends.BACKENDS)  # a one-frame Model1 offers all four
    stamp = (run / backends.CACHE_FILE).stat().st_mtime_ns

    again = backends.choose_backend(run, "interactive", timer=timer)
    loop = backends.choose_backend(run, "closed_loop", timer=timer)
    assert timer.calls == 1  # neither timed anything
    assert (run / backends.CACHE_FILE).stat().st_mtime_ns == stamp
    assert again.cached and loop.cached
    assert (again.backend, again.ms) == (first.backend, first.ms)
    # The fastest of the eligible ones at the purpose's batch; closed loop never int8.
    for choice in (again, loop):
        chosen = choice.ms[choice.backend][choice.batch]
        assert all(chosen <= choice.ms[b][choice.batch] for b in choice.eligible())
        assert choice.max_diff[choice.backend] <= choice.tolerance
    assert loop.batch == GROUP_SIZE and again.batch == 1
    assert loop.backend not in backends.INT8 and not set(loop.eligible()) & backends.INT8


def test_another_cpu_or_changed_weights_measure_again(model1, tmp_path):
    run = copy_run(model1, tmp_path)
    backends.choose_backend(run, **QUICK)
    # A cache written on another CPU (or library version) does not count here.
    cache = read_json(run / backends.CACHE_FILE)
    cache["machines"] = {
        "Another CPU [avx2] torch 0 onnxruntime 0": cache["machines"].pop(backends.machine_key())
    }
    write_json(run / backends.CACHE_FILE, cache)
    timer = CountingTimer()
    assert not backends.choose_backend(run, **QUICK, timer=timer).cached
    assert timer.calls == 1
    assert len(read_json(run / backends.CACHE_FILE)["machines"]) == 2  # both CPUs kept

    # New weights (a retrained driver) void the entry and its ONNX graphs.
    old = backends.weights_hash(run)
    driver = load_model(run / WEIGHTS_FILE)
    with torch.no_grad():
        driver.head.bias += 0.01
    save_model(run / WEIGHTS_FILE, driver, load_extra(run / WEIGHTS_FILE))
    assert backends.weights_hash(run) != old
    assert not backends.choose_backend(run, **QUICK, timer=timer).cached
    assert timer.calls == 2
    graphs = sorted(p.name for p in (run / backends.GRAPH_DIR).glob("*.onnx"))
    assert graphs and all(g.startswith(backends.weights_hash(run)[:12]) for g in graphs)


def test_every_backend_within_its_tolerance_of_torch_fp32(model1, tiny_dataset, tmp_path):
    run = copy_run(model1, tmp_path)
    frames = tiny_dataset.load_frames(4)[::3]  # the test episode: real frames
    reference = Pipeline.from_run(run).act(frames)
    limits = {"torch": 0.0, "onnx": backends.EVAL_TOLERANCE}
    for name in backends.BACKENDS:
        act = backends.load_backend(run, name)
        got = act(frames)
        assert got.shape == (len(frames), 3) and got.dtype == np.float32
        diff = float(np.abs(got - reference).max())
        assert diff <= limits.get(name, backends.APPROX_TOLERANCE), name
        # One frame alone as in a batch, up to the last bits a batch size changes.
        np.testing.assert_allclose(act(frames[0]), got[0], rtol=0, atol=1e-6)
    choice = backends.choose_backend(run, **QUICK)
    assert choice.max_diff["onnx"] <= backends.EVAL_TOLERANCE
    assert choice.frames.startswith(f"{SAMPLES} frames of")  # real frames, not random


@pytest.mark.parametrize("which", ["speed_run", "history_run"])
def test_speed_and_history_drivers_run_through_onnx_not_int8(which, request, tiny_dataset):
    run = request.getfixturevalue(which)
    pipeline = Pipeline.from_run(run)
    k, stride = pipeline.history
    frames = tiny_dataset.load_frames(4)
    if k > 1:
        frames = frames[history_index(np.zeros(len(frames)), k, stride)]
    frames = frames[::10]
    speeds = np.linspace(0, 90, len(frames)).astype(np.float32)
    onnx = backends.load_backend(run, "onnx")
    got = onnx(frames, speeds)
    assert np.abs(got - pipeline.act(frames, speeds)).max() <= backends.EVAL_TOLERANCE
    assert not np.allclose(got, onnx(frames, speeds + 40))  # the speed reaches the graph
    with pytest.raises(ValueError, match="speed"):
        onnx(frames)
    with pytest.raises(backends.Unavailable, match="int8"):
        backends.load_backend(run, "int8")
    choice = backends.choose_backend(run, **QUICK)
    assert "int8" in choice.unavailable and "int8" not in choice.ms
    assert {"torch", "onnx"} <= set(choice.ms)


def test_closed_loop_refuses_int8(model1):
    with pytest.raises(backends.GazedriveError, match="never for closed loop"):
        backends.BackendPolicy(model1, "closed_loop", backend="int8")


@pytest.mark.parametrize("which", ["model1", "history_run"])
def test_backend_policy_drives_closed_loop_as_run_policy(which, request, tiny_dataset):
    run = request.getfixturevalue(which)
    policy = pickle.loads(pickle.dumps(backends.BackendPolicy(run, "closed_loop", backend="onnx")))
    auto = backends.BackendPolicy(run, "closed_loop")
    assert policy.history == auto.history == RunPolicy(run).history
    assert auto.backend in ("torch", "onnx")
    camera, size = tiny_dataset.dataset_info.camera, tiny_dataset.dataset_info.height
    specs = [DriveSpec(held_out_seeds(1)[0], 30)]
    [reference] = run_groups(specs, RunPolicy(run), camera, size, progress=False)
    for factory in (policy, auto):
        [got] = run_groups(specs, factory, camera, size, progress=False)
        assert got["steps"] == reference["steps"]
        # ONNX Runtime's actions differ from torch's by ≤ 1e-5 (float32 rounding): over 30
        # steps the drive stays on the same tiles, its state within float noise.
        assert got["reward"] == pytest.approx(reference["reward"], abs=1e-6)
        assert got["lap_fraction"] == reference["lap_fraction"]


def test_drive_model_takes_the_backend(model1, tmp_path, capsys):
    run = copy_run(model1, tmp_path)
    assert main(["drive", "--model", str(run), "--max-steps", "20", "--backend", "onnx"]) == 0
    assert "backend onnx" in capsys.readouterr().out
    backends.choose_backend(run, **QUICK)  # auto then reads the cache
    assert main(["drive", "--model", str(run), "--max-steps", "20"]) == 0
    out = capsys.readouterr().out
    assert "cached" in out and "backend: " in out
