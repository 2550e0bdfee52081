"""Drivers that see a short frame history (K frames, stride s, stacked on the channels):
the stack training builds by index equals the one a drive builds step by step, in the
driver's input, offline evaluation, ONNX export and closed loop."""

from __future__ import annotations

import json

import numpy as np
import onnxruntime as ort
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from gazedrive.data.frames import FrameHistory, history_index, model_frames
from gazedrive.eval.closed_loop import held_out_seeds
from gazedrive.eval.offline import predict_episodes
from gazedrive.eval.watch import watch
from gazedrive.models.autotasksal import Net1
from gazedrive.models.driver import Driver, DriverConfig
from gazedrive.models.export import export_onnx
from gazedrive.models.pipeline import Pipeline, RunPolicy
from gazedrive.sim.lockstep import DriveSpec, run_groups
from gazedrive.train.config import resolve_config
from gazedrive.train.loop import fit
from gazedrive.train.tasks import driver_input, make_task, precompute_attention


def drive_stacks(lengths: list[int], history: int, stride: int) -> np.ndarray:
    """The row indices a FrameHistory stacks, episode after episode (frames carry their row)."""
    rows, out = 0, []
    for n in lengths:
        stack = FrameHistory(history, stride)
        for t in range(n):
            out.append(stack.push(np.array(rows + t)))
        rows += n
    return np.stack(out)


def test_history_index_by_hand():
    episode = np.array([7, 7, 7, 7, 7, 9, 9])
    expected = [[0, 0, 0], [0, 0, 1], [0, 0, 2], [0, 1, 3], [0, 2, 4], [5, 5, 5], [5, 5, 6]]
    np.testing.assert_array_equal(history_index(episode, 3, 2), expected)
    np.testing.assert_array_equal(drive_stacks([5, 2], 3, 2), expected)
    np.testing.assert_array_equal(history_index(episode, 1, 5), np.arange(7)[:, None])


@settings(max_examples=200, deadline=None)
@given(
    lengths=st.lists(st.integers(1, 30), min_size=1, max_size=5),
    history=st.integers(1, 5),
    stride=st.integers(1, 6),
)
def test_training_stacks_are_the_stacks_a_drive_builds(lengths, history, stride):
    episode = np.repeat(np.arange(len(lengths)), lengths)
    np.testing.assert_array_equal(
        history_index(episode, history, stride), drive_stacks(lengths, history, stride)
    )


def test_bad_history_is_refused():
    with pytest.raises(ValueError, match="history"):
        DriverConfig(history=0)
    with pytest.raises(ValueError, match="history"):
        resolve_config("driver", "unused", history_stride=0)


@pytest.fixture(scope="module")
def history_run(tiny_dataset, tmp_path_factory):
    """Model1 with the speed and 3 frames 2 steps apart, one epoch on the tiny dataset."""
    run = tmp_path_factory.mktemp("history") / "model1h"
    config = resolve_config(
        "driver",
        str(tiny_dataset.root),
        epochs=1,
        batch_size=32,
        speed_input=True,
        history=3,
        history_stride=2,
    )
    fit(config, run, progress=False)
    return run, config


def test_history_driver_trains_and_drives_offline_as_online(history_run, tiny_dataset):
    run, config = history_run
    saved = json.loads((run / "config.json").read_text())
    assert (saved["history"], saved["history_stride"]) == (3, 2)
    pipeline = Pipeline.from_run(run)
    assert pipeline.history == (3, 2)
    assert pipeline.driver.convs[0].in_channels == 9

    # What training feeds the driver equals what the pipeline makes of the raw frames.
    task = make_task(config)
    indices = torch.arange(0, 40, 3)
    batch = task.batch(task.val_data, indices)
    assert batch["frames"].shape == (len(indices), 3, 96, 96, 3)
    episode = int(task.val_data["episode"][0])
    raw = tiny_dataset.load_frames(episode)
    stacked = raw[history_index(np.zeros(len(raw)), 3, 2)[indices.numpy()]]
    with torch.inference_mode():
        trained_on = driver_input(batch, "raw")
        seen = pipeline.model_input(torch.from_numpy(np.ascontiguousarray(stacked)))
    torch.testing.assert_close(trained_on, seen, atol=1e-6, rtol=0)

    # Offline evaluation stacks as a drive does, frame by frame.
    predicted, _ = predict_episodes(pipeline, tiny_dataset, [4])
    test = tiny_dataset.load_episode(4)
    speed = test.table["speed"].to_numpy(np.float32)
    stack = FrameHistory(3, 2)
    pairs = zip(test.frames[:30], speed[:30], strict=True)
    online = [pipeline.act(stack.push(f), s) for f, s in pairs]
    np.testing.assert_allclose(predicted[:30], np.stack(online), atol=1e-5)
    with pytest.raises(ValueError, match="3 stacked frames"):
        pipeline.act(test.frames[:4], speed[:4])


def test_history_pipeline_exports_to_onnx(history_run, tiny_dataset, tmp_path):
    pipeline = Pipeline.from_run(history_run[0])
    export_onnx(pipeline, tmp_path / "h.onnx")
    frames = tiny_dataset.load_frames(4)
    stacked = frames[history_index(np.zeros(len(frames)), 3, 2)[::20]]
    speed = np.linspace(0, 90, len(stacked)).astype(np.float32)
    session = ort.InferenceSession(str(tmp_path / "h.onnx"), providers=["CPUExecutionProvider"])
    got = session.run(None, {"frames": stacked, "speed": speed})[0]
    assert np.abs(got - pipeline.act(stacked, speed)).max() <= 1e-4


@pytest.mark.slow  # long end-to-end work (the default suite's 10 minutes)
def test_history_driver_closed_loop_grouped_equals_one_track(history_run, tiny_dataset):
    run = history_run[0]
    seed = held_out_seeds(1)[0]
    alone, _ = watch(run, seed, max_steps=60)
    policy = RunPolicy(run)
    assert policy.history == (3, 2)
    camera = tiny_dataset.dataset_info.camera
    size = tiny_dataset.dataset_info.height
    [grouped] = run_groups([DriveSpec(seed, 60)], policy, camera, size, progress=False)
    assert grouped["steps"] == alone.steps
    assert grouped["reward"] == pytest.approx(alone.reward, abs=1e-9)


def test_attention_drivers_stack_each_frame_with_its_own_map(tiny_dataset):
    """Model3-style: every stacked frame is multiplied by the map of that frame."""
    torch.manual_seed(0)
    net1, driver = Net1().eval(), Driver(DriverConfig(history=2, history_stride=3))
    rows = tiny_dataset.dataset_info.hud_rows
    raw = tiny_dataset.load_frames(4)[:20]
    shape = raw.shape[1:3]
    pipeline = Pipeline(driver, "autotasksal", net1, frame_shape=shape, hud=rows)
    index = history_index(np.zeros(len(raw)), 2, 3)
    frames = model_frames(raw, rows)
    attn = precompute_attention(net1, frames, 8)
    batch = {"frames": frames[index], "attn": attn[index]}
    with torch.inference_mode():
        trained_on = driver_input(batch, "autotasksal")
        seen = pipeline.model_input(torch.from_numpy(raw[index]))
    assert trained_on.shape == (20, 6, 96, 96)
    torch.testing.assert_close(trained_on, seen, atol=1e-5, rtol=0)
    # The older frame's channels are not the current frame's (the stack is not a copy).
    assert not torch.equal(trained_on[10, :3], trained_on[10, 3:])
