"""Training from the on-disk row cache: the same batches, bit for bit, as from memory.

A tiny --memory-budget-gb sends the test-scale dataset to the row cache
(gazedrive.data.rowcache); RoadSal (with its corner crops) and a driver then train an epoch
each way and must end with identical weights and metrics.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from fixtures.training import metrics, salmaps_dataset
from gazedrive.data import datasets
from gazedrive.data.reader import DatasetReader
from gazedrive.data.rowcache import DATASET_CACHE, DiskRows, RowCache, cache_folder
from gazedrive.errors import GazedriveError
from gazedrive.models.io import WEIGHTS_FILE
from gazedrive.models.roadsal import RoadSal
from gazedrive.train.config import resolve_config
from gazedrive.train.driver_inputs import precompute_attention, precompute_attention_on_disk
from gazedrive.train.loop import Trainer, fit
from gazedrive.train.tasks import make_task

ON_DISK = 1e-9  # GB: any dataset is larger


@pytest.fixture(scope="module")
def data(tiny_dataset, tmp_path_factory):
    """A private copy of the tiny dataset with maps: the row cache is written into it."""
    root = tmp_path_factory.mktemp("disk_rows") / "ds"
    shutil.copytree(salmaps_dataset(tiny_dataset, tmp_path_factory), root)
    return root


def _columns(folder: Path, lengths: list[int], seed: int = 0) -> tuple[DiskRows, np.ndarray]:
    rng = np.random.default_rng(seed)
    parts = [rng.integers(0, 255, (n, 4, 5, 3), dtype=np.uint8) for n in lengths]
    cache = RowCache(folder, {"rows": "test"})
    headers = [
        cache.entry(i, [], lambda p=p: {"frames": p, "small": p[:, 0, 0, :1]})
        for i, p in enumerate(parts)
    ]
    columns = cache.columns(list(range(len(parts))), headers)
    return columns["frames"], np.concatenate(parts)


def test_disk_rows_read_what_index_select_reads(tmp_path):
    rows, whole = _columns(tmp_path, [7, 1, 12, 5])
    tensor = torch.from_numpy(whole)
    for indices in (
        torch.randperm(len(whole), generator=torch.Generator().manual_seed(3)),
        torch.tensor([24, 0, 0, 7, 8, 9, 6, 24]),  # repeats, runs across files, unsorted
        torch.arange(3, 20),
        torch.zeros(0, dtype=torch.long),
    ):
        got = rows.index_select(0, indices)
        assert got.dtype == tensor.dtype and got.is_contiguous()
        assert torch.equal(got, tensor.index_select(0, indices))
    assert torch.equal(rows[5:21], tensor[5:21]) and torch.equal(rows[-1], tensor[-1])
    assert rows.shape == tensor.shape and len(rows) == len(tensor)
    with pytest.raises(IndexError):
        rows.index_select(0, torch.tensor([len(whole)]))


def test_small_columns_are_read_into_memory(tmp_path):
    cache = RowCache(tmp_path, {"rows": "test"})
    header = cache.entry(
        0,
        [],
        lambda: {
            "frames": np.zeros((3, 96, 96, 3), np.uint8),
            "speed": np.arange(3, dtype=np.float32),
        },
    )
    columns = cache.columns([0], [header])
    assert isinstance(columns["frames"], DiskRows)
    assert torch.equal(columns["speed"], torch.arange(3, dtype=torch.float32))


def test_stale_or_damaged_entries_are_rebuilt(tmp_path):
    source = tmp_path / "source.bin"
    source.write_bytes(b"v1")
    cache = RowCache(tmp_path / "cache", {"rows": "test"})
    builds = []

    def build():
        builds.append(1)
        return {"x": np.full((2, 300), len(builds), np.uint8)}

    cache.entry(0, [source], build)
    cache.entry(0, [source], build)
    assert len(builds) == 1  # valid: read, not rebuilt
    os.utime(source, ns=(1, 1))  # the episode's file changed
    cache.entry(0, [source], build)
    assert len(builds) == 2
    column = cache.folder / "ep_000000.x.bin"
    column.write_bytes(column.read_bytes()[:-1])  # a cut file
    header = cache.entry(0, [source], build)
    assert len(builds) == 3
    rows = cache.columns([0], [header])["x"]
    assert int(rows[0][0]) == 3  # the rebuilt values
    column.write_bytes(b"")  # damaged under a running reader: a clear error
    with pytest.raises(GazedriveError, match="shorter than its header"):
        rows.index_select(0, torch.tensor([1]))


def test_the_cache_lives_in_the_dataset_unless_it_cannot(tmp_path, monkeypatch):
    monkeypatch.setenv("GAZEDRIVE_CACHE_DIR", str(tmp_path / "user"))
    root = tmp_path / "ds"
    root.mkdir()
    assert cache_folder(root) == root / DATASET_CACHE
    blocked = tmp_path / "blocked"
    blocked.mkdir()
    (blocked / ".cache").write_text("a file where the cache folder would go")
    with pytest.warns(UserWarning, match="not writable"):
        elsewhere = cache_folder(blocked)
    assert elsewhere is not None and elsewhere.parent == tmp_path / "user" / "rows"


def _config(data: Path, task: str, budget: float | None, **options):
    # fp32: --precision auto times the machine, and a shared one may choose differently per
    # run; one validation episode (of four) keeps the checks short.
    return resolve_config(
        task,
        str(data),
        epochs=1,
        batch_size=32,
        memory_budget_gb=budget,
        threads=1,
        precision="fp32",
        val_fraction=0.25,
        **options,
    )


CASES = [("roadsal", {"include_aug": True, "lr": 0.05}), ("driver", {"history": 2})]


@pytest.mark.parametrize(("task", "options"), CASES)
def test_training_steps_from_disk_are_bit_identical(data, task, options):
    """A few training steps in the epoch's seeded order, then validation, both ways."""
    results = []
    for budget in (None, ON_DISK):
        config = _config(data, task, budget, **options)
        trainer = Trainer(config, make_task(config))
        order = datasets.epoch_order(datasets.data_size(trainer.task.fit_data), 1, config.seed)
        losses = [trainer.train_step(i) for i in datasets.batch_indices(order, 32)[:3]]
        results.append((losses, trainer.evaluate(), trainer.module.state_dict()))
    (loss_a, val_a, weights_a), (loss_b, val_b, weights_b) = results
    assert loss_a == loss_b and val_a == val_b
    assert all(torch.equal(weights_a[k], weights_b[k]) for k in weights_a)


def _same_run(a: Path, b: Path) -> None:
    from safetensors.torch import load_file

    wa, wb = load_file(a / WEIGHTS_FILE), load_file(b / WEIGHTS_FILE)
    assert wa.keys() == wb.keys()
    for name in wa:
        assert torch.equal(wa[name], wb[name]), name
    timing = {"train_seconds", "images_per_s"}
    for ra, rb in zip(metrics(a), metrics(b), strict=True):
        assert {k: v for k, v in ra.items() if k not in timing} == {
            k: v for k, v in rb.items() if k not in timing
        }


@pytest.mark.slow
@pytest.mark.parametrize(("task", "options"), CASES)
def test_training_from_disk_is_bit_identical(data, tmp_path, task, options):
    """A whole `fit` epoch each way: the same weights and metrics."""
    fit(_config(data, task, None, **options), tmp_path / "memory", progress=False)
    fit(_config(data, task, ON_DISK, **options), tmp_path / "disk", progress=False)
    built = {p: p.stat().st_mtime_ns for p in (data / DATASET_CACHE).rglob("*.bin")}
    assert built  # the disk run wrote the row cache
    _same_run(tmp_path / "memory", tmp_path / "disk")
    loading = json.loads((tmp_path / "disk" / "config.json").read_text())["data_loading"]
    assert loading["storage"] == "disk" and loading["budget"] == "given"
    memory = json.loads((tmp_path / "memory" / "config.json").read_text())["data_loading"]
    assert memory["storage"] == "memory" and memory["budget"].startswith("auto")


def test_attention_from_disk_frames_is_the_same(data, tmp_path):
    reader = DatasetReader(data)
    episodes = reader.episode_indices("train")[:1]
    torch.manual_seed(0)
    net = RoadSal().eval()
    memory = datasets.load_driving(reader, episodes)
    disk = datasets.load_driving(reader, episodes, cache=tmp_path)
    assert isinstance(disk["frames"], DiskRows)
    expected = precompute_attention(net, memory["frames"], 64, memory["episode"])
    got = precompute_attention_on_disk(net, disk["frames"], episodes, tmp_path, 64)
    assert isinstance(got, DiskRows)
    assert torch.equal(got[:], expected)


def test_the_task_entry_reads_disk_batches(data):
    """The public Task entry (make_task → batch) on the disk path: the batch an in-memory
    task gives, for the same indices (with a frame history: stacked rows)."""
    in_memory = make_task(resolve_config("driver", str(data), threads=1, history=3))
    on_disk = make_task(
        resolve_config("driver", str(data), threads=1, history=3, memory_budget_gb=ON_DISK)
    )
    assert isinstance(on_disk.fit_data["frames"], DiskRows)
    built = {p: p.stat().st_mtime_ns for p in (data / DATASET_CACHE).rglob("*.bin")}
    again = make_task(  # a second task reads the cache the first one built
        resolve_config("driver", str(data), threads=1, history=3, memory_budget_gb=ON_DISK)
    )
    assert built == {p: p.stat().st_mtime_ns for p in (data / DATASET_CACHE).rglob("*.bin")}
    assert torch.equal(again.val_data["frames"][:], on_disk.val_data["frames"][:])
    indices = torch.tensor([5, 0, 130, 131, 2])
    a = in_memory.batch(in_memory.fit_data, indices)
    b = on_disk.batch(on_disk.fit_data, indices)
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
