"""Saliency metrics with the standard definitions of the MIT/Tübingen saliency benchmark.

Definitions follow Bylinskii et al., "What do different evaluation metrics tell us about
saliency models?" (TPAMI 2018) and the conventions of pysaliency:

- **NSS**: mean of the prediction, standardised to zero mean and unit std, at fixations.
- **CC**: Pearson correlation between the prediction and the ground-truth map.
- **KLD**: KL(ground truth ‖ prediction) of the maps made into densities, with the MIT
  benchmark's regulariser ε = 2.2204e-16: Σ Q · log(ε + Q / (P + ε)).
- **SIM**: Σ min(P, Q) of the two densities (histogram intersection).
- **AUC-Judd**: ROC area with thresholds at the saliency values of the fixations; the
  true-positive rate is the fraction of fixations at or above a threshold, the
  false-positive rate the fraction of non-fixated pixels at or above it. Ties are counted
  exactly as pysaliency counts them (``general_roc`` with ``judd=1``, i.e.
  ``AUC_Judd(..., jitter=False)``): every pixel sharing a threshold's value is above it at
  once, so a block of equal values (the exact zeros far from a Gaussian map's peak) is
  crossed by one straight ROC segment, and a fixation on a constant region scores like
  chance rather than near 0. The MIT code and pysaliency's default add 1e-7 noise instead,
  which breaks ties at random (a different value for every seed).
  Duplicate fixations (two or more on one pixel): by default each counts, as in pysaliency
  and as our NSS counts them; ``unique=True`` counts each fixated pixel once, as the MIT
  benchmark's binary fixation maps do. The negatives are the non-fixated pixels either way.

Maps are 2-D arrays; fixations are integer (row, column) pairs. Degenerate inputs get a
defined value where the metric has an honest one (a constant prediction carries no
information: NSS 0, CC 0, AUC 0.5, which the exact tie count gives by itself) and an error
where it has none (no fixations).
"""

from __future__ import annotations

import numpy as np

EPS = 2.2204e-16  # MIT benchmark's regulariser (MATLAB eps)


def _check_map(name: str, saliency: np.ndarray) -> np.ndarray:
    saliency = np.asarray(saliency, dtype=np.float64)
    if saliency.ndim != 2:
        raise ValueError(f"{name} must be a 2-D map, got shape {saliency.shape}")
    if not np.all(np.isfinite(saliency)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return saliency


def _check_fixations(fixations: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    fixations = np.asarray(fixations)
    if fixations.size == 0:
        raise ValueError("no fixations: NSS and AUC are undefined without at least one")
    fixations = fixations.reshape(-1, 2).astype(np.int64)
    inside = (
        (fixations[:, 0] >= 0)
        & (fixations[:, 0] < shape[0])
        & (fixations[:, 1] >= 0)
        & (fixations[:, 1] < shape[1])
    )
    if not inside.all():
        raise ValueError(f"fixations must be (row, col) inside the {shape} map")
    return fixations


def to_density(saliency: np.ndarray) -> np.ndarray:
    """Shift a map to be non-negative and scale it to sum 1 (uniform when it is all zero)."""
    saliency = _check_map("saliency map", saliency)
    if saliency.min() < 0:
        saliency = saliency - saliency.min()
    total = saliency.sum()
    if total <= 0:
        return np.full_like(saliency, 1.0 / saliency.size)
    return saliency / total


def nss(prediction: np.ndarray, fixations: np.ndarray) -> float:
    prediction = _check_map("prediction", prediction)
    fix = _check_fixations(fixations, prediction.shape)
    std = prediction.std()
    if std == 0:
        return 0.0
    standardised = (prediction - prediction.mean()) / std
    return float(standardised[fix[:, 0], fix[:, 1]].mean())


def cc(prediction: np.ndarray, ground_truth: np.ndarray) -> float:
    p = _check_map("prediction", prediction)
    g = _check_map("ground truth", ground_truth)
    if p.shape != g.shape:
        raise ValueError(f"maps differ in shape: {p.shape} vs {g.shape}")
    if p.std() == 0 or g.std() == 0:
        return 0.0
    return float(np.corrcoef(p.ravel(), g.ravel())[0, 1])


def kld(prediction: np.ndarray, ground_truth: np.ndarray) -> float:
    p, q = to_density(prediction), to_density(ground_truth)
    if p.shape != q.shape:
        raise ValueError(f"maps differ in shape: {p.shape} vs {q.shape}")
    return float(np.sum(q * np.log(EPS + q / (p + EPS))))


def sim(prediction: np.ndarray, ground_truth: np.ndarray) -> float:
    p, q = to_density(prediction), to_density(ground_truth)
    if p.shape != q.shape:
        raise ValueError(f"maps differ in shape: {p.shape} vs {q.shape}")
    return float(np.minimum(p, q).sum())


def auc_judd(prediction: np.ndarray, fixations: np.ndarray, unique: bool = False) -> float:
    """AUC-Judd of a map at fixations (row, col); ``unique`` counts each pixel once."""
    prediction = _check_map("prediction", prediction)
    fix = _check_fixations(fixations, prediction.shape)
    fixated = np.zeros(prediction.shape, dtype=bool)
    fixated[fix[:, 0], fix[:, 1]] = True
    negatives = np.sort(prediction[~fixated])
    if negatives.size == 0:
        raise ValueError("every pixel is fixated: AUC has no negatives")
    positives = np.sort(prediction[fixated] if unique else prediction[fix[:, 0], fix[:, 1]])
    thresholds = positives[::-1]
    # Values at or above each threshold, ties included, with one binary search each.
    tp = (positives.size - np.searchsorted(positives, thresholds, side="left")) / positives.size
    fp = (negatives.size - np.searchsorted(negatives, thresholds, side="left")) / negatives.size
    tp = np.concatenate([[0.0], tp, [1.0]])
    fp = np.concatenate([[0.0], fp, [1.0]])
    return float(np.trapezoid(tp, fp))


METRICS = ("NSS", "CC", "KLD", "SIM", "AUC-Judd")


def all_metrics(prediction: np.ndarray, ground_truth: np.ndarray, fixations: np.ndarray) -> dict:
    """Every metric of one frame: ``ground_truth`` is the continuous map (eq. 1), ``fixations``
    the fixated (row, col) pixels."""
    return {
        "NSS": nss(prediction, fixations),
        "CC": cc(prediction, ground_truth),
        "KLD": kld(prediction, ground_truth),
        "SIM": sim(prediction, ground_truth),
        "AUC-Judd": auc_judd(prediction, fixations),
    }
