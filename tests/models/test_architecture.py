"""RoadSal, the driver and Net1: layer structure, shapes, parameter counts worked by hand."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from gazedrive.models.autotasksal import INITIAL_LOGIT, AutoTaskSal, Net1
from gazedrive.models.driver import Driver
from gazedrive.models.roadsal import RoadSal


def n_params(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def test_roadsal_layer_structure_and_parameter_count():
    model = RoadSal()
    # Section 2.3 with SalNet's shallow sizes: 32@5×5, 64@3×3, 64@3×3, then the FC.
    assert [type(m).__name__ for m in model.children()] == ["Conv2d", "Conv2d", "Conv2d", "Linear"]
    assert model.conv1.weight.shape == (32, 3, 5, 5)
    assert model.conv2.weight.shape == (64, 32, 3, 3)
    assert model.conv3.weight.shape == (64, 64, 3, 3)
    # 64 channels × 12 × 12 = 9216 flattened values; maxout over pairs → 4608; FC → 48·48.
    assert model.fc.weight.shape == (2304, 4608)
    by_hand = (
        (3 * 5 * 5 * 32 + 32)  # conv1: 2 432
        + (32 * 3 * 3 * 64 + 64)  # conv2: 18 496
        + (64 * 3 * 3 * 64 + 64)  # conv3: 36 928
        + (4608 * 2304 + 2304)  # fc: 10 619 136
    )
    assert by_hand == 10_676_992
    assert n_params(model) == by_hand


def test_roadsal_shapes_through_every_stage():
    model = RoadSal().eval()
    x = torch.rand(2, 3, 96, 96)
    shapes = []
    h = x
    with torch.no_grad():
        for conv in (model.conv1, model.conv2, model.conv3):
            h = conv(h)
            shapes.append(tuple(h.shape[1:]))
            h = F.relu(F.max_pool2d(h, 2))
            shapes.append(tuple(h.shape[1:]))
        features = model.features(x)
        out = model(x)
    assert shapes == [
        (32, 96, 96),
        (32, 48, 48),
        (64, 48, 48),
        (64, 24, 24),
        (64, 24, 24),
        (64, 12, 12),
    ]
    assert features.shape == (2, 4608)
    assert out.shape == (2, 48, 48)
    # Maxout over pairs: each feature is the max of channels 2k and 2k+1 at one position.
    pairs = h.reshape(2, 32, 2, 12, 12)
    assert torch.equal(features, torch.maximum(pairs[:, :, 0], pairs[:, :, 1]).flatten(1))
    # The FC is linear (no activation): outputs can be negative.
    assert torch.allclose(out.flatten(1), model.fc(features))


def test_roadsal_pool_then_relu_order_matches_the_paper():
    """conv → max-pool → ReLU; (ReLU commutes with max, so this equals ReLU → pool)."""
    model = RoadSal().eval()
    x = torch.rand(1, 3, 96, 96)
    with torch.no_grad():
        a = F.relu(F.max_pool2d(model.conv1(x), 2))
        b = F.max_pool2d(F.relu(model.conv1(x)), 2)
    assert torch.equal(a, b)


def test_driver_is_pilotnet_sized_for_96_pixels():
    model = Driver().eval()
    convs = [tuple(c.weight.shape) for c in model.convs]
    assert convs == [(24, 3, 5, 5), (36, 24, 5, 5), (48, 36, 5, 5), (64, 48, 3, 3), (64, 64, 3, 3)]
    assert model.config.conv_output_side() == 5  # 96 → 46 → 21 → 9 → 7 → 5
    by_hand = (
        (3 * 25 * 24 + 24)
        + (24 * 25 * 36 + 36)
        + (36 * 25 * 48 + 48)
        + (48 * 9 * 64 + 64)
        + (64 * 9 * 64 + 64)
        + (1600 * 100 + 100)
        + (100 * 50 + 50)
        + (50 * 10 + 10)
        + (10 * 3 + 3)
    )
    assert by_hand == 297_041
    assert n_params(model) == by_hand
    assert model(torch.rand(4, 3, 96, 96)).shape == (4, 3)


def test_net1_is_fully_convolutional_with_a_frame_sized_map_in_0_1():
    model = Net1().eval()
    assert all(isinstance(m, torch.nn.Conv2d) for m in model.children())
    assert n_params(model) == (3 * 25 * 16 + 16) + (16 * 9 * 32 + 32) + (32 * 9 * 32 + 32) + (
        32 + 1
    )
    with torch.no_grad():
        a = model(torch.rand(3, 3, 96, 96))
        other = model(torch.rand(1, 3, 64, 80))  # fully convolutional: any size divisible by 4
    assert a.shape == (3, 1, 96, 96)
    assert other.shape == (1, 1, 64, 80)
    assert float(a.min()) > 0 and float(a.max()) < 1
    # It starts by keeping nearly everything: sigmoid(2) ≈ 0.88 plus small conv noise.
    assert abs(float(a.mean()) - torch.sigmoid(torch.tensor(INITIAL_LOGIT)).item()) < 0.05


def test_autotasksal_freezes_net2_and_trains_only_net1():
    net2 = Driver()
    model = AutoTaskSal(Net1(), net2)
    model.train()
    assert not net2.training
    x, actions = torch.rand(2, 3, 96, 96), torch.rand(2, 3)
    out = model.losses(x, actions, lambda1=0.5, lambda2=2.0)
    out["loss"].backward()
    assert all(p.grad is None for p in net2.parameters())
    assert all(p.grad is not None for p in model.net1.parameters())
    assert torch.allclose(out["loss"], 0.5 * out["loss1"] + 2.0 * out["loss2"])
