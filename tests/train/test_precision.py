"""--precision auto by measurement: timed once per machine and task, cached, recorded."""

from __future__ import annotations

import json

import pytest

from fixtures.training import salmaps_dataset, trained
from gazedrive.train import precision
from gazedrive.train.config import resolve_config
from gazedrive.train.defaults import BF16_AUTO_TASKS
from gazedrive.train.precision import (
    MARGIN,
    bf16_supported,
    cache_dir,
    machine_key,
    measured_speeds,
    precision_decision,
    time_training_steps,
)


@pytest.fixture
def own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("GAZEDRIVE_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache" / precision.CACHE_NAME


def test_a_timing_is_measured_once_cached_by_machine_and_survives_a_damaged_cache(own_cache):
    first = measured_speeds("driver")
    assert not first["cached"] and first["images_per_s"]["fp32"] > 0
    assert first["images_per_s"]["bf16"] > 0
    again = measured_speeds("driver")
    assert again["cached"] and again["images_per_s"] == first["images_per_s"]
    saved = json.loads(own_cache.read_text())
    assert saved["machines"][machine_key()]["driver"]["images_per_s"] == first["images_per_s"]
    own_cache.write_text("{not json")  # a damaged cache is measured anew, never a traceback
    assert not measured_speeds("driver")["cached"]
    assert cache_dir() == own_cache.parent


def test_auto_takes_bf16_only_where_native_validated_and_measured_faster(own_cache):
    for task in ("roadsal", "driver", "autotasksal", "salfcn"):
        decision = precision_decision(task, "auto")
        if not bf16_supported():
            assert decision["precision"] == "fp32" and "not native" in decision["why"]
        elif task not in BF16_AUTO_TASKS:
            assert decision["precision"] == "fp32" and "not validated" in decision["why"]
        else:
            rates = decision["measured"]["images_per_s"]
            faster = rates["bf16"] >= MARGIN * rates["fp32"]
            assert decision["precision"] == ("bf16" if faster else "fp32")
        if task != "autotasksal":  # which needs a Net2 run to make a config at all
            assert resolve_config(task, "x", precision="auto").precision == decision["precision"]
    assert precision_decision("driver", "bf16")["precision"] == "bf16"  # asked for: as asked
    with pytest.raises(ValueError, match="precision must be one of"):
        precision_decision("driver", "fp16")


def test_auto_is_timed_on_the_threads_the_run_will_train_with(own_cache):
    import torch

    before = torch.get_num_threads()
    other = 1 if before != 1 else 2
    decision = precision_decision("driver", "auto", threads=other)
    assert torch.get_num_threads() == before  # timed on `other`, then put back
    assert resolve_config("driver", "x", threads=other).precision == decision["precision"]
    if bf16_supported() and precision.timed_threads(other) != precision.timed_threads(None):
        machines = json.loads(own_cache.read_text())["machines"]
        assert machine_key(other) != machine_key() and "driver" in machines[machine_key(other)]
        assert machine_key() not in machines
        assert (
            decision["measured"]["images_per_s"]
            == (machines[machine_key(other)]["driver"]["images_per_s"])
        )
    # More threads than cores are timed (and cached) as the cores: they only share them.
    assert precision.timed_threads(10**6) == precision.usable_cores()
    assert resolve_config("driver", "x", threads=10**6).threads == 10**6


def test_the_timed_step_is_the_real_models_training_step():
    timing = time_training_steps("roadsal", batch=8, steps=1)
    assert timing["batch"] == 8 and set(timing["images_per_s"]) == {"fp32", "bf16"}


def test_a_runs_config_records_what_decided_its_precision(tiny_dataset, tmp_path_factory):
    run = trained("roadsal", salmaps_dataset(tiny_dataset, tmp_path_factory), tmp_path_factory)
    saved = json.loads((run / "config.json").read_text())
    choice = saved["precision_choice"]
    assert choice["native_bf16"] == bf16_supported() and choice["validated"] is True
    assert "measured" in choice and "≥ 1.1× faster" in choice["rule"]
    if saved["precision"] == "bf16":  # chosen by a measurement, which the run then names
        rates = choice["measured"]["images_per_s"]
        assert rates["bf16"] >= MARGIN * rates["fp32"]
