"""The paper's loss functions as small pure functions of tensors: the one definition that
training (``gazedrive.train.tasks``) calls and the by-hand tests check.

- :func:`cosine_loss` — eq. 2, RoadSal's loss: minus the cosine between the flattened
  predicted and actual saliency maps.
- :func:`action_mse` — eq. 4 / eq. 6: squared error of steering, throttle and brake,
  averaged over the three actions.
- :func:`attention_loss` — eq. 3, AutoTaskSal's LOSS1: the mean attention value; the text
  beside eq. 3 says "average of square", available as ``kind="mean_square"``.
- :func:`kept_fraction` — share of pixels with attention above a threshold (0.5), over the
  rows a driver can see (the HUD rows are zero in every input and are left out).
- :func:`speed_loss` — the auxiliary speed-prediction head's squared error (Codevilla et
  al. 2019), in normalised speed units.
- :func:`coverage_loss` — the coverage-based gaze loss (Saran et al. 2021, as their
  reference code computes it): KL(gaze ‖ softmax of the driver's coverage logits), the gaze
  map area-resampled to the logits' side and normalised to sum 1.
- :func:`gaze_reg_loss` — GABRIL's gaze regularisation (Banayeeanzade et al. 2025, as their
  reference code computes it): MSE between the gaze map and a map made from the driver's
  last convolution activations themselves (:func:`activation_map`), no extra parameters.
- :func:`kld_cc_loss` — SalFCN's saliency loss, KLD(target ‖ prediction) − CC, on maps
  normalised to sum 1 (the prediction is a log-density).
- :func:`gaze_keep` — gaze-modulated dropout's keep probability, ``p_min + (1 − p_min)·g``
  for the gaze map g at peak 1.

Every function takes ``reduction``: ``"mean"`` (the batch mean, the paper's loss) or
``"none"`` (one value per sample, which the training loop sums and all-reduces itself).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

LOSS1_KINDS = ("mean", "mean_square")
REDUCTIONS = ("mean", "none")


def _reduce(per_sample: torch.Tensor, reduction: str) -> torch.Tensor:
    if reduction == "none":
        return per_sample
    if reduction == "mean":
        return per_sample.mean()
    raise ValueError(f"reduction must be one of {', '.join(REDUCTIONS)}, got {reduction!r}")


def cosine_loss(
    predicted: torch.Tensor, actual: torch.Tensor, eps: float = 1e-8, reduction: str = "mean"
) -> torch.Tensor:
    """Eq. 2: ``-(PSM · ASM) / (‖PSM‖ ‖ASM‖)`` per map.

    Both inputs are (N, ...) and are flattened per sample. ``eps`` only guards an all-zero
    map; such targets are filtered out before training (frames without valid gaze).
    """
    p = predicted.reshape(predicted.shape[0], -1).float()
    a = actual.reshape(actual.shape[0], -1).float()
    dot = (p * a).sum(1)
    norms = p.norm(dim=1) * a.norm(dim=1)
    return _reduce(-(dot / norms.clamp_min(eps)), reduction)


def action_mse(
    predicted: torch.Tensor, actual: torch.Tensor, reduction: str = "mean"
) -> torch.Tensor:
    """Eq. 4: ``((Sp-Sg)² + (Tp-Tg)² + (Bp-Bg)²) / 3`` per sample."""
    return _reduce((predicted.float() - actual.float()).pow(2).mean(1), reduction)


def per_action_mse(
    predicted: torch.Tensor, actual: torch.Tensor, reduction: str = "mean"
) -> torch.Tensor:
    """Squared error of each action separately (steer, gas, brake): (3,) or (N, 3)."""
    sq = (predicted.float() - actual.float()).pow(2)
    if reduction not in REDUCTIONS:
        raise ValueError(f"reduction must be one of {', '.join(REDUCTIONS)}, got {reduction!r}")
    return sq if reduction == "none" else sq.mean(0)


def attention_loss(
    attention: torch.Tensor, kind: str = "mean", reduction: str = "mean"
) -> torch.Tensor:
    """LOSS1: eq. 3 (``"mean"``: Σ attention / (H·W)) or the text's mean of squares."""
    a = attention.float().flatten(1)
    if kind == "mean":
        return _reduce(a.mean(1), reduction)
    if kind == "mean_square":
        return _reduce(a.pow(2).mean(1), reduction)
    raise ValueError(f"LOSS1 kind must be one of {', '.join(LOSS1_KINDS)}, got {kind!r}")


def kept_fraction(
    attention: torch.Tensor,
    threshold: float = 0.5,
    visible_rows: int | None = None,
    reduction: str = "mean",
) -> torch.Tensor:
    """Fraction of attention values (N, 1, H, W) above ``threshold`` in the top
    ``visible_rows`` rows (all rows when None): the pixels the driver still sees."""
    a = attention if visible_rows is None else attention[..., :visible_rows, :]
    return _reduce((a > threshold).float().flatten(1).mean(1), reduction)


def speed_loss(
    predicted: torch.Tensor, actual: torch.Tensor, reduction: str = "mean"
) -> torch.Tensor:
    """Squared error of the predicted normalised speed (N,) or (N, 1)."""
    return _reduce((predicted.float().reshape(-1) - actual.float().reshape(-1)).pow(2), reduction)


COVERAGE_EPS = 2.2204e-16  # clip before the log, as the CGL reference code does


def coverage_loss(
    logits: torch.Tensor, gaze: torch.Tensor, reduction: str = "mean"
) -> torch.Tensor:
    """KL(G ‖ A) per sample: G the gaze map (N, H, W) area-resampled to the logits' side
    (N, h, w) and divided by its sum, A the spatial softmax of the logits; frames without
    gaze (an all-zero map) give 0. The gaze's KL to itself is 0, so 0 is the optimum."""
    g = F.adaptive_avg_pool2d(gaze.float().unsqueeze(1), logits.shape[-2:])[:, 0].flatten(1)
    total = g.sum(1, keepdim=True)
    g = torch.where(total > 0, g / total.clamp_min(COVERAGE_EPS), torch.zeros_like(g))
    log_a = torch.log_softmax(logits.float().flatten(1), dim=1)
    log_g = torch.log(g.clamp(COVERAGE_EPS, 1.0))
    return _reduce((g * (log_g - log_a)).sum(1), reduction)


def gaze_keep(gaze: torch.Tensor, keep_min: float) -> torch.Tensor:
    """Gaze map (N, H, W) ≥ 0 → keep probabilities (N, 1, H, W) in [keep_min, 1]: the map is
    divided by its peak; a frame without gaze (all zero) keeps everything (no modulation)."""
    if not 0.0 < keep_min <= 1.0:
        raise ValueError(f"keep_min must be in (0, 1], got {keep_min}")
    g = gaze.float().unsqueeze(1)
    peak = g.amax(dim=(2, 3), keepdim=True)
    g = torch.where(peak > 0, g / peak.clamp_min(1e-12), torch.ones_like(g))
    return keep_min + (1.0 - keep_min) * g


GAZE_REG_BETA = 50.0  # GABRIL's softmax temperature (their --gaze_beta default)
GAZE_REG_WEIGHT = 10.0  # GABRIL's λ beside the action MSE (their --gaze_lambda default)


def activation_map(
    features: torch.Tensor, size: tuple[int, int] | torch.Size, beta: float = GAZE_REG_BETA
) -> torch.Tensor:
    """GABRIL's saliency map of a network's own activations: (N, C, h, w) → (N, H, W) in
    [0, 1]. The absolute activations summed over the channels, a softmax over the h·w
    positions at temperature ``beta``, bicubic upsampling to ``size``, and min–max
    normalisation per frame (0 at the coldest pixel, 1 at the hottest).

    Upsampling is linear and min–max ignores a positive scale, so the softmax's denominator
    cancels: the map is ``minmax(up(exp(s / β)))`` for the channel sums s, and β only sets
    the contrast (a cell Δ hotter weighs exp(Δ / β) more; with β far above the spread of s
    the map is close to ``minmax(up(s))`` itself). The softmax is how it is computed
    because it subtracts the maximum first, so exp cannot overflow. Gradients flow through
    every step (the minimum and maximum included), as in the reference."""
    if features.ndim != 4:
        raise ValueError(f"features must be (N, C, h, w), got shape {tuple(features.shape)}")
    if not beta > 0:
        raise ValueError(f"beta must be > 0, got {beta}")
    sums = features.float().abs().sum(1)
    n, h, w = sums.shape
    heat = torch.softmax(sums.reshape(n, h * w) / beta, dim=1).reshape(n, 1, h, w)
    if (h, w) != tuple(size):
        heat = F.interpolate(heat, size=tuple(size), mode="bicubic", align_corners=False)
    flat = heat.flatten(1)
    low, high = flat.amin(1, keepdim=True), flat.amax(1, keepdim=True)
    # A flat map (every cell equal: dead activations) has no hottest pixel; the guard makes it
    # all 0 instead of 0 / 0 (the reference divides unguarded).
    return ((flat - low) / (high - low).clamp_min(1e-12)).reshape(n, *tuple(size))


def gaze_reg_loss(
    features: torch.Tensor,
    gaze: torch.Tensor,
    beta: float = GAZE_REG_BETA,
    reduction: str = "mean",
) -> torch.Tensor:
    """GABRIL's regulariser per sample: the mean over pixels of (M − G)², M the
    :func:`activation_map` of ``features`` (N, C, h, w) at the gaze map's size, G the gaze
    map (N, H, W) ≥ 0 divided by its peak (so both maps run from 0 to 1). A frame without
    gaze (all-zero map) gives 0, as :func:`coverage_loss` does; the reference leaves such
    frames out of its batch mean instead. The gaze map is a constant: only M carries a
    gradient.

    How it differs from :func:`coverage_loss` (Saran et al. 2021): coverage trains an added
    1×1 convolution on the second convolution's activations (21×21) and compares that head's
    spatial softmax with the gaze, pooled down to 21×21, by KL(gaze ‖ head); the head may
    weight the channels that already follow the gaze, and the others need not change.
    GABRIL adds no parameters: the map is the last convolution's activations (the ones the
    FC layers read) themselves, all channels summed, upsampled to the gaze map's resolution
    and compared by squared error, so the only way to lower it is to make the driver's own
    features strong where the gaze is and weak elsewhere.

    From the reference code (GitHub Gonglitian/GABRIL-CARLA: ``get_gaze_mask`` in
    ``vlm_gaze/data_utils/gaze_utils.py`` and the behavior-cloning trainer's ``Reg`` branch,
    ``prob_dist_type`` MSE, its default; the KL / TV / JS options are not carried over):
    ``loss = action MSE + λ · reg`` with λ = 10, β = 50. Here the map is coarser than
    theirs (the PilotNet's last map is 64 × 5 × 5 at 96 px, theirs 20 × 38), and post-ReLU,
    so the absolute value changes nothing; β = 50 was set for their encoder's scale."""
    if gaze.ndim != 3 or gaze.shape[0] != features.shape[0]:
        raise ValueError(
            f"gaze must be (N, H, W) with N = {features.shape[0]}, got {tuple(gaze.shape)}"
        )
    m = activation_map(features, gaze.shape[-2:], beta).flatten(1)
    g = gaze.float().flatten(1)
    peak = g.amax(1, keepdim=True)
    per_sample = (m - g / peak.clamp_min(1e-12)).pow(2).mean(1)
    return _reduce(torch.where(peak[:, 0] > 0, per_sample, torch.zeros_like(per_sample)), reduction)


def kld_cc_loss(
    log_density: torch.Tensor, target: torch.Tensor, reduction: str = "mean"
) -> torch.Tensor:
    """KLD(T ‖ P) − CC(P, T) per map: P = exp(log_density) (N, h, w), summing to 1; T the
    target map (N, h, w) ≥ 0 divided by its sum. 0 − 1 = −1 is the optimum (P = T)."""
    t = target.float().flatten(1)
    t = t / t.sum(1, keepdim=True).clamp_min(COVERAGE_EPS)
    log_p = log_density.float().flatten(1)
    p = log_p.exp()
    kld = (t * (torch.log(t.clamp_min(COVERAGE_EPS)) - log_p)).sum(1)
    pc, tc = p - p.mean(1, keepdim=True), t - t.mean(1, keepdim=True)
    cc = (pc * tc).sum(1) / (pc.norm(dim=1) * tc.norm(dim=1)).clamp_min(1e-12)
    return _reduce(kld - cc, reduction)
