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


def _pysaliency():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return pytest.importorskip("pysaliency")


def pysaliency_auc_judd(pred: np.ndarray, fix: np.ndarray) -> float:
    """pysaliency's own AUC_Judd (exact ties: jitter off) of one map, through its model API."""
    ps = _pysaliency()
    from pysaliency.saliency_map_models import SaliencyMapModel

    class Fixed(SaliencyMapModel):
        def _saliency_map(self, stimulus):
            return pred

    stimuli = ps.Stimuli([np.zeros((*pred.shape, 3))])
    fixations = ps.Fixations.create_without_history(
        fix[:, 1].astype(float), fix[:, 0].astype(float), np.zeros(len(fix), dtype=int)
    )
    return float(Fixed(caching=False).AUC_Judd(stimuli, fixations, jitter=False))


def tied_maps(rng: np.random.Generator, shape=(24, 32)):
    """Maps with ties: a Gaussian clipped to exact zeros, and the same quantised to 5 levels;
    fixations with duplicates, several on the zeros."""
    pred = gaussian(shape, rng.uniform(0, shape[0], 2), rng.uniform(2, 6))
    pred[pred < 0.2] = 0.0
    quantised = np.round(pred * 4) / 4
    gt = gaussian(shape, rng.uniform(0, shape[0], 2), 3.0)
    gt[gt < 0.05] = 0.0
    fix = np.stack([rng.integers(0, shape[0], 8), rng.integers(0, shape[1], 8)], 1)
    fix = np.concatenate([fix, fix[:3], fix[:1]])  # duplicates: three twice, one three times
    return pred, quantised, gt, fix


@pytest.fixture
def trapz_for_pysaliency(monkeypatch):
    # pysaliency 0.2.22 calls np.trapz, which NumPy 2 renamed to np.trapezoid.
    monkeypatch.setattr(np, "trapz", np.trapezoid, raising=False)


def test_ties_zeros_and_duplicates_agree_with_pysaliency(trapz_for_pysaliency):
    ps = _pysaliency()
    rng = np.random.default_rng(7)
    for _ in range(6):
        pred, quantised, gt, fix = tied_maps(rng)
        for p in (pred, quantised):
            ours = all_metrics(p, gt, fix)
            # NSS: every fixation counts (duplicates too), as in pysaliency.
            assert ours["NSS"] == pytest.approx(np.mean(ps.metrics.NSS(p, fix[:, 1], fix[:, 0])))
            assert ours["CC"] == pytest.approx(ps.metrics.CC(p, gt))
            assert ours["KLD"] == pytest.approx(ps.metrics.MIT_KLDiv(p, gt))
            assert ours["SIM"] == pytest.approx(ps.metrics.SIM(p, gt))
            # AUC default: every fixation counts → pysaliency with the fixations as given.
            assert ours["AUC-Judd"] == pytest.approx(pysaliency_auc_judd(p, fix), abs=1e-12)
            # MIT convention: each fixated pixel once → pysaliency on de-duplicated fixations.
            once = np.unique(fix, axis=0)
            assert auc_judd(p, fix, unique=True) == pytest.approx(
                pysaliency_auc_judd(p, once), abs=1e-12
            )


def test_tied_fixations_score_like_chance_not_near_zero(trapz_for_pysaliency):
    # A Gaussian clipped to exact zeros; five fixations on the zeros, one twice. Every
    # negative pixel is ≥ 0, so the only ROC point is (1, 1): a straight line, AUC 0.5.
    m = gaussian((32, 32), (8, 8), 2.0)
    m[m < 0.01] = 0.0
    fix = np.array([[30, 30], [28, 2], [2, 28], [20, 25], [25, 20], [30, 30]])
    assert (m[fix[:, 0], fix[:, 1]] == 0).all()
    assert auc_judd(m, fix) == pytest.approx(0.5)
    assert auc_judd(m, fix, unique=True) == pytest.approx(0.5)
    assert pysaliency_auc_judd(m, fix) == pytest.approx(0.5)
    # Add one fixation on the peak: thresholds 1 (peak) and 0. ROC points (0, 0),
    # (0, 1/7) at the peak (no negative reaches 1), (1, 1) at 0: area = (1/7 + 1)/2 = 4/7.
    peaked = np.concatenate([fix, [[8, 8]]])
    assert auc_judd(m, peaked) == pytest.approx(4 / 7)
    assert pysaliency_auc_judd(m, peaked) == pytest.approx(4 / 7)
    # Counted once per pixel: 6 positives, the peak is 1 of them → (1/6 + 1)/2 = 7/12.
    assert auc_judd(m, peaked, unique=True) == pytest.approx(7 / 12)


def test_partial_ties_by_hand():
    # Map [3, 1, 1, 0], fixation on the first 1: negatives 3, 1, 0. At threshold 1 the tied
    # negative counts as above: ROC (0, 0), (2/3, 1), (1, 1) → 1/3 + 1/3 = 2/3.
    assert auc_judd(np.array([[3.0, 1.0, 1.0, 0.0]]), [[0, 1]]) == pytest.approx(2 / 3)
    # Fixations on both 1s (each once): same single threshold, negatives 3, 0 → ROC
    # (0, 0), (1/2, 1), (1, 1) → 1/4 + 1/2 = 3/4.
    assert auc_judd(np.array([[3.0, 1.0, 1.0, 0.0]]), [[0, 1], [0, 2]]) == pytest.approx(3 / 4)
