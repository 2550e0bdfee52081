"""Saliency metrics: worked values, degenerate inputs, and agreement with pysaliency."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from gazedrive.eval.salmetrics import all_metrics, auc_judd, cc, kld, nss, sim, to_density


def gaussian(shape, centre, sigma):
    rows, cols = np.mgrid[0 : shape[0], 0 : shape[1]]
    return np.exp(-((rows - centre[0]) ** 2 + (cols - centre[1]) ** 2) / (2 * sigma**2))


def test_worked_values():
    m = gaussian((48, 48), (20, 30), 4.0)
    assert cc(m, m) == pytest.approx(1.0)
    assert cc(m, -m) == pytest.approx(-1.0)
    assert kld(m, m) == pytest.approx(0.0, abs=1e-12)
    assert sim(m, m) == pytest.approx(1.0)
    assert nss(m, [[20, 30]]) > 5  # a map peaked at the fixation
    assert auc_judd(m, [[20, 30]]) == pytest.approx(1.0)
    # 2x2 map [[4, 3], [2, 1]], fixation on the 3: ROC points (0,0), (1/3, 1), (1, 1).
    assert auc_judd(np.array([[4.0, 3.0], [2.0, 1.0]]), [[0, 1]]) == pytest.approx(5 / 6)
    # NSS by hand: values 1..4, mean 2.5, std sqrt(1.25); at the 4: 1.5 / sqrt(1.25).
    assert nss(np.array([[4.0, 3.0], [2.0, 1.0]]), [[0, 0]]) == pytest.approx(1.5 / np.sqrt(1.25))
    # SIM of two disjoint one-pixel maps is 0; of a map and uniform is the map's overlap.
    a, b = np.zeros((4, 4)), np.zeros((4, 4))
    a[0, 0], b[3, 3] = 1, 1
    assert sim(a, b) == 0.0
    assert sim(a, np.ones((4, 4))) == pytest.approx(1 / 16)


def test_degenerate_inputs_are_defined_not_nan():
    flat = np.ones((10, 10))
    m = gaussian((10, 10), (3, 3), 2.0)
    assert nss(flat, [[3, 3]]) == 0.0
    assert cc(flat, m) == 0.0 and cc(m, flat) == 0.0
    assert auc_judd(flat, [[3, 3]]) == 0.5
    assert np.isfinite(kld(flat, m)) and np.isfinite(sim(np.zeros((10, 10)), m))
    assert to_density(np.zeros((2, 2))).sum() == pytest.approx(1.0)
    for metric in (nss, auc_judd):
        with pytest.raises(ValueError, match="no fixations"):
            metric(m, np.empty((0, 2)))
    with pytest.raises(ValueError, match="NaN"):
        cc(np.full((3, 3), np.nan), m[:3, :3])
    with pytest.raises(ValueError, match="inside"):
        nss(m, [[10, 0]])
    with pytest.raises(ValueError, match="shape"):
        cc(m, m[:5])


def test_agrees_with_pysaliency():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pysaliency_metrics = pytest.importorskip("pysaliency.metrics")
    rng = np.random.default_rng(3)
    for _ in range(5):
        pred = rng.random((24, 32)) ** 3 + gaussian((24, 32), rng.uniform(0, 24, 2), 5)
        gt = gaussian((24, 32), rng.uniform(0, 24, 2), 3)
        fix = np.stack([rng.integers(0, 24, 6), rng.integers(0, 32, 6)], 1)
        ours = all_metrics(pred, gt, fix)
        assert ours["NSS"] == pytest.approx(
            np.mean(pysaliency_metrics.NSS(pred, fix[:, 1], fix[:, 0]))
        )
        assert ours["CC"] == pytest.approx(pysaliency_metrics.CC(pred, gt))
        assert ours["KLD"] == pytest.approx(pysaliency_metrics.MIT_KLDiv(pred, gt))
        assert ours["SIM"] == pytest.approx(pysaliency_metrics.SIM(pred, gt))
