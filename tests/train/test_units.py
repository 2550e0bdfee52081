"""Optimizer semantics, checkpoint state round-trips, the salmaps reader and batch plans."""

from __future__ import annotations

import json
import os
import time

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from fixtures.training import salmaps_dataset, salmaps_hash
from gazedrive.data import datasets
from gazedrive.data.reader import DatasetReader
from gazedrive.data.salmaps import SalmapsReader
from gazedrive.errors import GazedriveError
from gazedrive.train.checkpoint import (
    load_latest,
    load_optimizer_state,
    optimizer_state,
    rng_state,
    save_checkpoint,
    set_rng_state,
)
from gazedrive.train.schedules import KerasSGD, keras_lr


def test_keras_sgd_decay_and_momentum_by_hand():
    # loss = p²/2 so the gradient is p. lr 0.1, momentum 0.9, decay 0.5:
    # step 0: rate 0.1;          v = -0.1·1 = -0.1;              p = 0.9
    # step 1: rate 0.1/1.5;      v = 0.9·(-0.1) - (0.1/1.5)·0.9 = -0.15; p = 0.75
    p = torch.nn.Parameter(torch.tensor([1.0], dtype=torch.float64))
    opt = KerasSGD([p], lr=0.1, momentum=0.9, decay=0.5)
    for expected in (0.9, 0.75):
        opt.zero_grad()
        (p**2 / 2).sum().backward()
        opt.step()
        assert p.item() == pytest.approx(expected, abs=1e-12)
    assert keras_lr(1e-3, 0.005, 200) == pytest.approx(1e-3 / 2)


@pytest.mark.parametrize("name", ["keras_sgd", "adam"])
def test_optimizer_state_round_trips_through_checkpoint_files(tmp_path, name):
    from gazedrive.train.schedules import make_optimizer

    def setup():
        torch.manual_seed(0)
        model = torch.nn.Linear(4, 2)
        return model, make_optimizer(
            name, model.parameters(), 0.01, 0.9, 0.1 if name == "keras_sgd" else 0.0
        )

    def step(model, opt, seed):
        g = torch.Generator().manual_seed(seed)
        x = torch.randn(8, 4, generator=g)
        opt.zero_grad()
        model(x).pow(2).mean().backward()
        opt.step()

    model, opt = setup()
    for s in range(3):
        step(model, opt, s)
    tensors, scalars = optimizer_state(opt)
    save_file({k: v.contiguous() for k, v in tensors.items()}, str(tmp_path / "o.safetensors"))
    (tmp_path / "o.json").write_text(json.dumps(scalars))
    model2, opt2 = setup()
    model2.load_state_dict(model.state_dict())
    load_optimizer_state(
        opt2,
        load_file(str(tmp_path / "o.safetensors")),
        json.loads((tmp_path / "o.json").read_text()),
    )
    for s in range(3, 6):
        step(model, opt, s)
        step(model2, opt2, s)
    for a, b in zip(model.parameters(), model2.parameters(), strict=True):
        assert torch.equal(a, b)


def test_rng_state_round_trips_as_json():
    state = json.loads(json.dumps(rng_state()))
    a = (torch.rand(3), np.random.rand(3))
    set_rng_state(state)
    b = (torch.rand(3), np.random.rand(3))
    assert torch.equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_checkpoints_keep_the_last_two_and_the_json_is_the_commit_point(tmp_path):
    for epoch in range(4):
        save_checkpoint(tmp_path, epoch, {"model.w": torch.full((2,), float(epoch))}, {"x": epoch})
    assert sorted(p.name for p in (tmp_path / "checkpoint").iterdir()) == [
        "epoch_0002.json",
        "epoch_0002.safetensors",
        "epoch_0003.json",
        "epoch_0003.safetensors",
    ]
    # A kill between the two files of epoch 4 leaves only its tensors: epoch 3 is loaded.
    save_file({"model.w": torch.zeros(2)}, str(tmp_path / "checkpoint" / "epoch_0004.safetensors"))
    tensors, state = load_latest(tmp_path)
    assert state["epoch"] == 3 and tensors["model.w"].tolist() == [3.0, 3.0]


def test_split_is_by_episode_and_never_touches_the_test_split(tiny_dataset):
    fit, val = datasets.split_episodes(tiny_dataset, 0.2, 0)
    test = set(tiny_dataset.episode_indices("test"))
    assert test == {4}
    assert not (set(fit) | set(val)) & test
    assert sorted(fit + val) == tiny_dataset.episode_indices("train")
    assert len(val) == 1 and len(fit) == 3  # 20 % of 4 non-test episodes, at least one
    assert datasets.split_episodes(tiny_dataset, 0.2, 0) == (fit, val)  # fixed by split_seed


def test_batch_plan_is_a_function_of_seed_and_epoch():
    a, b = datasets.epoch_order(50, 1, 0), datasets.epoch_order(50, 1, 0)
    assert torch.equal(a, b) and sorted(a.tolist()) == list(range(50))
    assert not torch.equal(a, datasets.epoch_order(50, 2, 0))
    assert not torch.equal(a, datasets.epoch_order(50, 1, 1))
    batch = torch.arange(7)
    shards = [datasets.shard(batch, r, 2) for r in range(2)]
    assert torch.equal(torch.cat(shards), batch) and [len(s) for s in shards] == [4, 3]


def test_salmaps_reader_reads_the_documented_format(tiny_dataset, tmp_path_factory):
    root = salmaps_dataset(tiny_dataset, tmp_path_factory)
    reader = DatasetReader(root)
    sal = SalmapsReader(root)
    assert sal.hash == salmaps_hash(tiny_dataset, tmp_path_factory)
    assert sal.config["sigma_frac"] == pytest.approx(20 / 227)
    ep = sal.load(0, frame_shape=(96, 96), length=150)
    assert ep.maps.dtype == np.float16 and ep.maps.shape == (150, 96, 96)
    fit, _ = datasets.split_episodes(reader)
    data = datasets.load_saliency(reader, sal, fit[:1], 48, include_aug=True)
    fit_ep = sal.load(fit[0])
    assert data["frames"].dtype == torch.uint8 and data["frames"].shape[1:] == (96, 96, 3)
    assert data["targets"].shape == (int(fit_ep.valid.sum()) + len(fit_ep.aug_maps), 48, 48)
    first = fit_ep.maps[fit_ep.valid][0].astype(np.float32)
    # 48×48 targets are 2×2 block means of the frame-resolution map.
    assert np.allclose(data["targets"][0].numpy(), first.reshape(48, 2, 48, 2).mean((1, 3)))
    # HUD rows are zero in every training frame.
    assert int(data["frames"][:, -12:].max()) == 0


def test_salmaps_folder_choice_and_errors(tiny_dataset, tmp_path_factory):
    root = salmaps_dataset(tiny_dataset, tmp_path_factory)
    made = salmaps_hash(tiny_dataset, tmp_path_factory)
    other = root / "salmaps" / "abc123"
    other.mkdir(exist_ok=True)
    try:
        (other / "config.json").write_text("{}")
        later = time.time() + 5
        os.utime(other / "config.json", (later, later))
        assert SalmapsReader(root).hash == "abc123"  # the newest, when no hash is given
        assert SalmapsReader(root, made[:5]).hash == made  # a unique prefix
        with pytest.raises(GazedriveError, match="no salmaps folder matches 'zzz'"):
            SalmapsReader(root, "zzz")
        np.savez(other / "ep_000000.npz", maps=np.zeros((150, 96, 96), np.float16))
        with pytest.raises(GazedriveError, match=r"ep_000000\.npz: missing array\(s\) gaze"):
            SalmapsReader(root, "abc").load(0)
        good = dict(np.load(root / "salmaps" / made / "ep_000000.npz"))
        np.savez(other / "ep_000000.npz", **{**good, "maps": good["maps"][:, :48]})
        with pytest.raises(GazedriveError, match="frame resolution"):
            SalmapsReader(root, "abc").load(0, frame_shape=(96, 96), length=150)
    finally:
        for p in other.iterdir():
            p.unlink()
        other.rmdir()


def test_folder_options_are_saved_absolute_and_old_relative_ones_still_resume(
    tmp_path, monkeypatch
):
    from gazedrive.train.config import resolve_config
    from gazedrive.train.loop import check_resume_config

    monkeypatch.chdir(tmp_path)
    config = resolve_config(
        "driver", "runs/repro/data", input="roadsal", roadsal="runs/repro/runs/seed_0/roadsal"
    )
    assert config.data == str(tmp_path / "runs" / "repro" / "data")
    assert config.roadsal == str(tmp_path / "runs" / "repro" / "runs" / "seed_0" / "roadsal")
    assert config.net1 is None and config.salmaps is None  # unset, and a hash: left alone
    # A run saved with the relative names, resumed from the folder it was trained from.
    saved = {**config.to_dict(), "data": "runs/repro/data"}
    saved["roadsal"] = "runs/repro/runs/seed_0/roadsal"
    check_resume_config(tmp_path / "run", saved, config)
    with pytest.raises(GazedriveError, match="data"):
        check_resume_config(tmp_path / "run", {**saved, "data": "elsewhere/data"}, config)
