"""Frame → action pipelines for Model1/2/3 loaded from run folders, and their ONNX export."""

from __future__ import annotations

import json
import re

import numpy as np
import onnxruntime as ort
import pytest
import torch
from torch.ao.nn.quantized import Linear as QuantizedLinear

from fixtures.training import salmaps_dataset, trained
from gazedrive.cli import main as cli_main
from gazedrive.data.reader import DatasetReader
from gazedrive.errors import GazedriveError
from gazedrive.models.int8 import fast_pipeline
from gazedrive.models.pipeline import Pipeline
from gazedrive.train.tasks import driver_input, precompute_attention


@pytest.fixture(scope="module")
def data(tiny_dataset, tmp_path_factory):
    return salmaps_dataset(tiny_dataset, tmp_path_factory)


@pytest.fixture(scope="module")
def raw_frames(data):
    """Frames as rendered (HUD included) from the held-out test episode."""
    return DatasetReader(data).load_frames(4)[::10].copy()


@pytest.mark.parametrize(
    "name,kind", [("model1", "raw"), ("model2", "roadsal"), ("model3", "autotasksal")]
)
def test_pipeline_sees_exactly_what_the_driver_was_trained_on(
    data, tmp_path_factory, raw_frames, name, kind
):
    run = trained(name, data, tmp_path_factory)
    pipeline = Pipeline.from_run(run)
    assert pipeline.kind == kind
    assert pipeline.camera == "top" == json.loads((run / "config.json").read_text())["camera"]
    batch = {"frames": torch.from_numpy(raw_frames.copy())}
    batch["frames"][:, -12:] = 0  # the dataset loader zeroes the HUD rows (mask_hud)
    if pipeline.attention is not None:
        batch["attn"] = precompute_attention(pipeline.attention, batch["frames"], 64)
    with torch.no_grad():
        trained_input = driver_input(batch, kind, pipeline.floor)  # training's transform
        inference_input = pipeline.model_input(torch.from_numpy(raw_frames))
    assert torch.allclose(trained_input, inference_input, atol=1e-6, rtol=0)
    actions = pipeline.act(raw_frames)
    assert actions.shape == (len(raw_frames), 3) and actions.dtype == np.float32
    assert (
        np.all(actions[:, 0] >= -1) and np.all(actions[:, 0] <= 1) and np.all(actions[:, 1:] >= 0)
    )
    assert pipeline.act(raw_frames[0]).shape == (3,)


def test_the_hud_never_reaches_the_models(data, tmp_path_factory, raw_frames):
    pipeline = Pipeline.from_run(trained("model2", data, tmp_path_factory))
    scribbled = raw_frames.copy()
    scribbled[:, -12:] = np.random.default_rng(0).integers(
        0, 256, scribbled[:, -12:].shape, dtype=np.uint8
    )
    assert np.array_equal(pipeline.act(scribbled), pipeline.act(raw_frames))
    assert not np.array_equal(scribbled, raw_frames)
    # frames of another camera size are named, not left to fail in a torch broadcast
    with pytest.raises(ValueError, match=r"takes 96×96 frames .* got 50×50"):
        pipeline.act(np.zeros((50, 50, 3), np.uint8))
    with pytest.raises(ValueError, match=r"got 128×96"):
        pipeline.act(np.zeros((2, 128, 96, 3), np.uint8))


@pytest.mark.parametrize("name", ["model2", "model3"])
def test_onnx_export_matches_pytorch(data, tmp_path_factory, tmp_path, raw_frames, name, capsys):
    run = trained(name, data, tmp_path_factory)
    out = tmp_path / f"{name}.onnx"
    assert cli_main(["export", str(run), "--out", str(out)]) == 0
    assert "max |ONNX − PyTorch|" in capsys.readouterr().out
    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    got = session.run(None, {"frames": raw_frames})[0]
    assert np.abs(got - Pipeline.from_run(run).act(raw_frames)).max() <= 1e-4


@pytest.mark.parametrize("name", ["model1", "model2", "model3"])
def test_int8_pipeline_stays_close_to_fp32(data, tmp_path_factory, raw_frames, name):
    pipeline = Pipeline.from_run(trained(name, data, tmp_path_factory))
    calibration = DatasetReader(data).load_frames(0)[::5]  # a training episode, not the test one
    fast = fast_pipeline(pipeline, calibration)
    quantized = fast.quantized
    assert not any(isinstance(m, torch.nn.Conv2d) for m in quantized.driver.modules())
    assert any(isinstance(m, torch.nn.Conv2d) for m in pipeline.driver.modules())  # untouched
    if name == "model2":
        int8_fc = [m for m in quantized.attention.modules() if isinstance(m, QuantizedLinear)]
        assert len(int8_fc) == 1 and int8_fc[0].weight().dtype == torch.qint8
        with torch.no_grad():
            scaled = pipeline.scaled(torch.from_numpy(raw_frames))
            ref_map, int8_map = pipeline.attention(scaled), quantized.attention(scaled)
        cosine = torch.nn.functional.cosine_similarity(ref_map.flatten(1), int8_map.flatten(1))
        assert float(cosine.min()) > 0.99
    diff = np.abs(fast.act(raw_frames) - pipeline.act(raw_frames))
    assert diff.max() < 0.1 and diff.mean() < 0.02
    # the frozen graph is the eager int8 pipeline, at any batch size
    with torch.no_grad():
        eager = quantized(torch.from_numpy(raw_frames)).numpy()
    assert np.allclose(fast.act(raw_frames), eager, atol=1e-6)
    assert np.allclose(fast.act(raw_frames[0]), eager[0], atol=1e-6)


def test_fast_pipeline_checks_its_calibration_frames(data, tmp_path_factory, raw_frames):
    pipeline = Pipeline.from_run(trained("model2", data, tmp_path_factory))
    with pytest.raises(ValueError, match=r"uint8 \(N, 96, 96, 3\)"):
        fast_pipeline(pipeline, raw_frames.astype(np.float32))
    with pytest.raises(ValueError, match="at least one frame"):
        fast_pipeline(pipeline, raw_frames[:0])


def test_pipeline_needs_a_driver_run(data, tmp_path_factory, tmp_path):
    with pytest.raises(GazedriveError, match="task is 'roadsal'"):
        Pipeline.from_run(trained("roadsal", data, tmp_path_factory))
    with pytest.raises(GazedriveError, match=r"missing config\.json"):
        Pipeline.from_run(tmp_path)


@pytest.mark.parametrize(
    "edit,message",
    [
        ({"fusion": None}, r"missing field\(s\) fusion"),
        ({"history": None, "camera": None}, r"missing field\(s\) history, camera"),
        ({"history": 0}, r"field 'history' is 0; expected a whole number >= 1"),
        ({"roadsal_floor": "0.5"}, r"field 'roadsal_floor' is 0.5; expected a finite number"),
        ({"hud_rows": 96}, r"field 'hud_rows' is 96; expected a whole number in \[0, 96\)"),
        ({"fusion": "add"}, r"field 'fusion' is add; expected one of multiply"),
    ],
)
def test_a_run_config_field_missing_or_malformed_is_named_once(
    data, tmp_path_factory, tmp_path, edit, message
):
    """RunInfo reads every field the pipeline and the policies need: no fallbacks."""
    import shutil

    from gazedrive.models.pipeline import RunPolicy

    run = tmp_path / "run"
    shutil.copytree(trained("model1", data, tmp_path_factory), run)
    config = json.loads((run / "config.json").read_text())
    for key, value in edit.items():
        if value is None:
            del config[key]
        else:
            config[key] = value
    (run / "config.json").write_text(json.dumps(config))
    for load in (Pipeline.from_run, RunPolicy):
        where = re.escape(str(run / "config.json"))
        with pytest.raises(GazedriveError, match=rf"^{where}: {message}") as info:
            load(run)
        assert "\n" not in str(info.value)


def test_other_frame_sizes_reach_the_models_as_96_pixels_the_same_way():
    """Hood frames (any size, HUD rows from the dataset) are reduced to 96×96 identically by
    the training loader (uint8 in memory) and by the pipeline (float path)."""
    from gazedrive.data.frames import frames_to_input, model_frames
    from gazedrive.models.driver import Driver

    # 96-pixel frames take the loader's uint8 shortcut (no resize): the same bytes still.
    for side, huds in ((128, (0, 16)), (96, (0, 12))):
        frames = np.random.default_rng(side).integers(0, 256, (3, side, side, 3), dtype=np.uint8)
        for hud in huds:
            pipeline = Pipeline(Driver(), "raw", frame_shape=(side, side), hud=hud)
            stored = model_frames(frames, hud)
            assert stored.shape == (3, 96, 96, 3) and stored.dtype == torch.uint8
            with torch.no_grad():
                scaled = pipeline.scaled(torch.from_numpy(frames))
                assert torch.equal(scaled, frames_to_input(stored))
        assert int(stored[:, -12:].max()) == 0  # 16 of 128 HUD rows are 12 of 96
    assert torch.equal(stored[:, :-12], torch.from_numpy(frames[:, :-12]))  # 96: kept as is


def test_roadsal_map_normalisation_peak_one_and_floor():
    from gazedrive.models.attention import roadsal_attention

    raw = torch.zeros(2, 48, 48)
    raw[0, 10:12, 20:22] = 5.0  # a salient 2×2 block (its inner pixels stay 1 after upsampling)
    raw[1] = -1.0  # nothing salient at all
    pure = roadsal_attention(raw, (96, 96))
    assert pure.shape == (2, 1, 96, 96)
    assert float(pure[0].max()) == pytest.approx(1.0) and float(pure[0].min()) == 0.0
    assert float(pure[1].abs().max()) == 0.0  # all ≤ 0 → blank, finite
    lifted = roadsal_attention(raw, (96, 96), floor=0.25)
    assert float(lifted[0].min()) == pytest.approx(0.25) and float(lifted.max()) <= 1.0
    assert torch.allclose(lifted[0], 0.25 + 0.75 * pure[0], atol=1e-6)


def test_per_episode_attention_is_cached_and_equals_a_recomputation(data):
    # A DAgger round re-trains on earlier episodes with the same frozen RoadSal: per-episode
    # outputs come from the cache and equal what computing each episode afresh gives; other
    # weights never hit the cache.
    from gazedrive.models.roadsal import RoadSal
    from gazedrive.train.driver_inputs import ATTENTION_CACHE

    reader = DatasetReader(data)
    frames = [torch.from_numpy(reader.load_frames(e)[:37].copy()) for e in (0, 1, 2)]
    ids = torch.cat([torch.full((len(f),), e) for e, f in zip((0, 1, 2), frames, strict=True)])
    torch.manual_seed(0)
    net = RoadSal()
    ATTENTION_CACHE.clear()
    first = precompute_attention(net, torch.cat(frames[:2]), 16, ids[:74])
    alone = [precompute_attention(net, f, 16) for f in frames]  # no cache: each episode alone
    assert torch.equal(first, torch.cat(alone[:2]))
    entry = ATTENTION_CACHE.for_model(net, 16)
    assert len(entry) == 2
    # The next round: the same two episodes and a new one; the old ones are the cached tensors.
    cached = dict(entry)
    again = precompute_attention(net, torch.cat(frames), 16, ids)
    assert torch.equal(again, torch.cat(alone)) and len(entry) == 3
    assert all(any(v is c for v in entry.values()) for c in cached.values())
    with torch.no_grad():
        net.fc.bias += 1.0  # other weights: computed afresh, not read from the cache
    moved = precompute_attention(net, torch.cat(frames[:2]), 16, ids[:74])
    assert not torch.allclose(moved, first)
    assert torch.equal(moved, torch.cat([precompute_attention(net, f, 16) for f in frames[:2]]))


def test_autotasksal_refuses_a_net2_that_is_not_a_raw_frame_driver(
    data, tmp_path_factory, tmp_path
):
    from gazedrive.train.config import resolve_config
    from gazedrive.train.loop import fit

    model2 = trained("model2", data, tmp_path_factory)  # a RoadSal-fused driver
    config = resolve_config("autotasksal", str(data), epochs=1, batch_size=32, net2=str(model2))
    with pytest.raises(GazedriveError, match=r"Net2 is a driver of input 'roadsal'.*--input raw"):
        fit(config, tmp_path / "net1", progress=False)
    assert not (tmp_path / "net1").exists()
