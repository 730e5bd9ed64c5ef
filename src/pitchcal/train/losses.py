"""Heatmap losses: masked MSE, Adaptive Wing Loss with its weighted loss map (Wang et al. 2019), GMSE.

All take ``pred`` and ``target`` (N, C, H, W) and per-channel ``weights`` (N, C) (0 = unknown channel, ignored)
and return a scalar: the weighted mean over all elements of the known channels.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = [
    "adaptive_wing",
    "awl_weight_map",
    "cross_entropy",
    "gmse",
    "heatmap_loss",
    "mse",
    "weighted_cross_entropy",
]


def _reduce(per_element: torch.Tensor, weights: torch.Tensor | None) -> torch.Tensor:
    if weights is None:
        return per_element.mean()
    w = weights[..., None, None].to(per_element.dtype)
    denom = w.sum() * per_element.shape[-1] * per_element.shape[-2]
    return (per_element * w).sum() / denom.clamp_min(1.0)


def mse(pred: torch.Tensor, target: torch.Tensor, weights: torch.Tensor | None = None) -> torch.Tensor:
    """Mean squared error over the known channels (the reference's keypoint loss)."""
    return _reduce((pred - target) ** 2, weights)


def awl_weight_map(target: torch.Tensor, threshold: float = 0.2, weight: float = 10.0) -> torch.Tensor:
    """The AWL weighted loss map: ``W·M + 1`` with M the 3x3 grey dilation of ``target > threshold``."""
    mask = (target > threshold).to(target.dtype)
    n, c, h, w = mask.shape
    dil = F.max_pool2d(mask.reshape(n * c, 1, h, w), 3, stride=1, padding=1).reshape(n, c, h, w)
    return weight * dil + 1.0


def adaptive_wing(
    pred: torch.Tensor,
    target: torch.Tensor,
    weights: torch.Tensor | None = None,
    *,
    alpha: float = 2.1,
    omega: float = 14.0,
    epsilon: float = 1.0,
    theta: float = 0.5,
    use_weight_map: bool = True,
) -> torch.Tensor:
    """Adaptive Wing Loss (Wang, Bo, Fuxin, ICCV 2019), eq. 6, optionally with the weighted loss map (eq. 7).

    ``AWing(y, ŷ) = ω ln(1 + |(y−ŷ)/ε|^(α−y))`` if ``|y−ŷ| < θ``, else ``A|y−ŷ| − C`` with A, C making it
    continuous and smooth at θ; y is the target.
    """
    y = target
    delta = (y - pred).abs()
    p = alpha - y
    ratio = theta / epsilon
    a = omega * (1.0 / (1.0 + ratio**p)) * p * (ratio ** (p - 1.0)) / epsilon
    c = theta * a - omega * torch.log1p(ratio**p)
    small = omega * torch.log1p((delta / epsilon) ** p)
    large = a * delta - c
    loss = torch.where(delta < theta, small, large)
    if use_weight_map:
        loss = loss * awl_weight_map(target)
    return _reduce(loss, weights)


def gmse(
    pred: torch.Tensor, target: torch.Tensor, weights: torch.Tensor | None = None, sigma: float = 4.0
) -> torch.Tensor:
    """Gaussian-weighted MSE, as the reference line model: ``(p − t)² · exp(−(p − t)² / 2σ²)``."""
    sq = (pred - target) ** 2
    return _reduce(sq * torch.exp(-sq / (2 * sigma**2)), weights)


def cross_entropy(
    pred: torch.Tensor, target: torch.Tensor, weights: torch.Tensor | None = None, eps: float = 1e-8
) -> torch.Tensor:
    """Soft-target cross-entropy over the channels, ``−Σ_c w_c t_c log p_c`` per pixel, mean over pixels.

    For softmax outputs (keypoints + background). Its gradient on the logits is ``p·Σt − t``, which does not
    vanish while the softmax is still flat, unlike MSE on probabilities (∝ p): a fast warm-up stage.
    """
    per = -(target * torch.log(pred.clamp_min(eps)))
    if weights is not None:
        per = per * weights[..., None, None].to(per.dtype)
    return per.sum(dim=1).mean()


def weighted_cross_entropy(
    pred: torch.Tensor, target: torch.Tensor, weights: torch.Tensor | None = None, eps: float = 1e-8
) -> torch.Tensor:
    """:func:`cross_entropy` with the AWL weighted loss map per pixel (``W·M + 1`` on the keypoint channels).

    The weight is per pixel, the same for every channel, so the per-pixel optimum ``p = t / Σt`` (and hence the
    confidences) is unchanged; it only stops the ~95 % background pixels from dominating the gradient.
    """
    per = -(target * torch.log(pred.clamp_min(eps)))
    if weights is not None:
        per = per * weights[..., None, None].to(per.dtype)
    fg = target[:, :-1].amax(dim=1, keepdim=True)
    return (per.sum(dim=1, keepdim=True) * awl_weight_map(fg)).mean()


def heatmap_loss(
    name: str, pred: torch.Tensor, target: torch.Tensor, weights: torch.Tensor | None = None
) -> torch.Tensor:
    """A loss by config name: ``mse``, ``awl``, ``gmse``, ``ce``, ``wce`` or a sum such as ``awl+gmse``."""
    fns = {"mse": mse, "awl": adaptive_wing, "gmse": gmse, "ce": cross_entropy, "wce": weighted_cross_entropy}
    total = pred.new_zeros(())
    for part in name.split("+"):
        if part not in fns:
            raise ValueError(f"unknown loss {part!r}; expected one of {sorted(fns)} joined by '+'")
        total = total + fns[part](pred, target, weights)
    return total
