"""Weights files round-trip exactly; the paper's losses give numbers worked by hand."""

from __future__ import annotations

import math

import pytest
import torch

from gazedrive.errors import GazedriveError
from gazedrive.models.autotasksal import Net1
from gazedrive.models.driver import Driver
from gazedrive.models.io import load_extra, load_model, save_model
from gazedrive.models.losses import (
    action_mse,
    attention_loss,
    cosine_loss,
    kept_fraction,
    per_action_mse,
    speed_loss,
)
from gazedrive.models.roadsal import RoadSal


@pytest.mark.parametrize("cls", [RoadSal, Driver, Net1])
def test_save_load_round_trip_gives_identical_outputs(tmp_path, cls):
    torch.manual_seed(3)
    model = cls().eval()
    path = tmp_path / "w.safetensors"
    save_model(path, model, {"epoch": 7})
    loaded = load_model(path)
    assert type(loaded) is cls
    x = torch.rand(3, 3, 96, 96)
    with torch.no_grad():
        assert torch.equal(model(x), loaded(x))  # atol 0
    assert load_extra(path) == {"epoch": 7}
    # Training keeps weights channels_last (not contiguous): they are saved value for value.
    save_model(tmp_path / "cl.safetensors", model.to(memory_format=torch.channels_last))
    again = load_model(tmp_path / "cl.safetensors")
    for (name, a), b in zip(loaded.state_dict().items(), again.state_dict().values(), strict=True):
        assert torch.equal(a, b), name


def test_load_model_names_the_file_and_problem(tmp_path):
    bad = tmp_path / "junk.safetensors"
    bad.write_bytes(b"not a safetensors file")
    with pytest.raises(GazedriveError, match=r"junk\.safetensors"):
        load_model(bad)
    with pytest.raises(GazedriveError, match="not found"):
        load_model(tmp_path / "missing.safetensors")
    # A driver's tensors do not fit RoadSal: the message lists the mismatch.
    from gazedrive.models.io import load_weights

    path = tmp_path / "driver.safetensors"
    save_model(path, Driver())
    with pytest.raises(GazedriveError, match="do not match RoadSal"):
        load_weights(RoadSal(), path)


def test_cosine_loss_eq2_by_hand():
    p = torch.tensor([[1.0, 0.0, 0.0, 0.0], [2.0, 0.0, 0.0, 2.0]])
    a = torch.tensor([[1.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 1.0]])
    # Sample 1: cos = 1/√2; sample 2: the same direction, cos = 1 (scale does not matter).
    expected = -(1 / math.sqrt(2) + 1.0) / 2
    assert cosine_loss(p, a).item() == pytest.approx(expected, abs=1e-6)
    assert cosine_loss(a, a).item() == pytest.approx(-1.0, abs=1e-6)


def test_action_mse_eq4_and_attention_losses_by_hand():
    pred = torch.tensor([[0.5, 1.0, 0.0]])
    true = torch.tensor([[0.0, 0.0, 0.5]])
    # ((0.5)² + 1² + (0.5)²) / 3 = 1.5 / 3
    assert action_mse(pred, true).item() == pytest.approx(0.5)
    att = torch.tensor([[[[0.2, 0.8], [0.6, 0.4]]]])
    assert attention_loss(att, "mean").item() == pytest.approx(0.5)  # eq. 3
    assert attention_loss(att, "mean_square").item() == pytest.approx(
        (0.04 + 0.64 + 0.36 + 0.16) / 4
    )
    assert kept_fraction(att).item() == pytest.approx(0.5)  # 0.8 and 0.6 are above 0.5
    with pytest.raises(ValueError, match="mean_square"):
        attention_loss(att, "max")


def test_per_sample_reductions_and_speed_loss_by_hand():
    p = torch.tensor([[1.0, 0.0, 0.0, 0.0], [2.0, 0.0, 0.0, 2.0]])
    a = torch.tensor([[1.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 1.0]])
    assert cosine_loss(p, a, reduction="none").tolist() == pytest.approx([-1 / math.sqrt(2), -1])
    pred = torch.tensor([[0.5, 1.0, 0.0], [0.0, 0.0, 0.0]])
    true = torch.tensor([[0.0, 0.0, 0.5], [0.0, 0.3, 0.0]])
    assert action_mse(pred, true, reduction="none").tolist() == pytest.approx([0.5, 0.03])
    assert per_action_mse(pred, true, reduction="none")[1].tolist() == pytest.approx([0, 0.09, 0])
    att = torch.tensor([[[[0.2, 0.8], [0.6, 0.4]]], [[[0.9, 0.9], [0.0, 0.0]]]])
    assert attention_loss(att, reduction="none").tolist() == pytest.approx([0.5, 0.45])
    # Visible rows only (the HUD row below is zero in every input and is not counted).
    assert kept_fraction(att, visible_rows=1, reduction="none").tolist() == [0.5, 1.0]
    assert speed_loss(torch.tensor([0.5, 0.2]), torch.tensor([[0.3], [0.2]]), "none").tolist() == (
        pytest.approx([0.04, 0.0])
    )
    with pytest.raises(ValueError, match="reduction"):
        action_mse(pred, true, reduction="sum")


class Spy:
    """Wraps one function of gazedrive.models.losses, counting calls (the real one runs)."""

    def __init__(self, module, name: str, monkeypatch) -> None:
        self.calls, self.real = 0, getattr(module, name)
        monkeypatch.setattr(module, name, self)

    def __call__(self, *args, **kwargs):
        self.calls += 1
        return self.real(*args, **kwargs)


def test_training_computes_its_losses_with_the_loss_module(
    tiny_dataset, tmp_path_factory, monkeypatch
):
    """The per-sample losses of every task are the loss module's functions: replacing one of
    them changes what training computes (a copy inside train/tasks.py would not notice)."""
    from fixtures.training import salmaps_dataset, trained
    from gazedrive.models import losses
    from gazedrive.train.config import resolve_config
    from gazedrive.train.tasks import make_task

    data = salmaps_dataset(tiny_dataset, tmp_path_factory)
    spies = {
        n: Spy(losses, n, monkeypatch)
        for n in ("cosine_loss", "action_mse", "attention_loss", "speed_loss")
    }
    configs = {
        "roadsal": resolve_config("roadsal", str(data)),
        "driver": resolve_config("driver", str(data), speed_input=True, speed_head=True),
        "autotasksal": resolve_config(
            "autotasksal", str(data), net2=str(trained("model1", data, tmp_path_factory))
        ),
    }
    expected = {"roadsal": ["cosine_loss"], "driver": ["action_mse", "speed_loss"],
                "autotasksal": ["attention_loss", "action_mse"]}  # fmt: skip
    for name, config in configs.items():
        task = make_task(config)
        batch = {k: v[:8] for k, v in task.fit_data.items()}
        before = {n: s.calls for n, s in spies.items()}
        out = task.per_sample(task.module, batch, torch.float32)
        assert out["loss"].shape == (8,)
        for loss in expected[name]:
            assert spies[loss].calls > before[loss], f"{name} did not call losses.{loss}"
