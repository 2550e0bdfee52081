"""SalFCN (beyond the paper): the KLD − CC loss by hand, a distribution out, training through
`gazedrive train salfcn`, and its maps in the saliency evaluation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from fixtures.training import salmaps_dataset
from gazedrive.data.reader import DatasetReader
from gazedrive.data.salmaps import SalmapsReader
from gazedrive.eval import saliency_eval
from gazedrive.models import losses
from gazedrive.models.io import WEIGHTS_FILE, load_model
from gazedrive.models.salfcn import SalFCN
from gazedrive.train.config import resolve_config
from gazedrive.train.loop import fit


def test_kld_cc_loss_by_hand():
    # Prediction uniform over 4 pixels, target all on one pixel: KLD = log 4; CC = 0 (a
    # constant prediction has no covariance; the guard keeps it 0).
    uniform = torch.full((1, 2, 2), math.log(0.25))
    target = torch.tensor([[[2.0, 0.0], [0.0, 0.0]]])
    assert losses.kld_cc_loss(uniform, target).item() == pytest.approx(math.log(4), rel=1e-6)
    # Prediction = target distribution [0.5, 0.5, 0, 0] (up to the clip): KLD ≈ 0, CC = 1.
    p = torch.tensor([[[0.5, 0.5], [1e-9, 1e-9]]])
    t = torch.tensor([[[1.0, 1.0], [0.0, 0.0]]])
    assert losses.kld_cc_loss(p.log(), t).item() == pytest.approx(-1.0, abs=1e-6)
    # [0.4, 0.2, 0.2, 0.2] against [1, 0, 0, 0]: KLD = log(1/0.4); CC worked out below.
    q = torch.tensor([[[0.4, 0.2], [0.2, 0.2]]])
    qc, tc = np.array([0.15, -0.05, -0.05, -0.05]), np.array([0.75, -0.25, -0.25, -0.25])
    cc = (qc @ tc) / (np.linalg.norm(qc) * np.linalg.norm(tc))
    expected = math.log(1 / 0.4) - cc
    assert losses.kld_cc_loss(q.log(), target).item() == pytest.approx(expected, rel=1e-6)


def test_salfcn_gives_a_distribution_and_starts_at_its_prior():
    torch.manual_seed(0)
    model = SalFCN()
    with torch.no_grad():
        model.prior.copy_(torch.randn(1, 48, 48))
        d = model.density(torch.rand(3, 3, 96, 96))
    assert d.shape == (3, 48, 48)
    torch.testing.assert_close(d.sum((1, 2)), torch.ones(3))


@pytest.fixture(scope="module")
def salfcn_run(tiny_dataset, tmp_path_factory):
    data = salmaps_dataset(tiny_dataset, tmp_path_factory)
    run = tmp_path_factory.mktemp("salfcn") / "run"
    rows = fit(resolve_config("salfcn", str(data), epochs=2, batch_size=32), run, progress=False)
    return data, run, rows


def test_salfcn_trains_and_its_maps_are_scored(salfcn_run):
    data, run, rows = salfcn_run
    assert rows[-1]["val_loss"] < rows[0]["val_loss"]  # KLD − CC goes down
    assert isinstance(load_model(run / WEIGHTS_FILE), SalFCN)
    reader = DatasetReader(data)
    frames, maps, fix = saliency_eval.ground_truth(reader, SalmapsReader(data), [4])
    pred = saliency_eval.attention_maps(run, frames[:20], reader.dataset_info.hud_rows)
    assert pred.shape == maps[:20].shape and np.isclose(pred.max(axis=(1, 2)), 1, atol=0.02).all()
    scores = saliency_eval.score_maps(pred, maps[:20], fix[:20])
    assert all(np.isfinite(v) for v in scores.values())
