"""One seeded RANSAC for any model: the caller gives the minimal-sample estimator, the residual and the refit.

Deterministic (OpenCV's RANSAC cannot be seeded from Python): the samples depend only on the number of data,
the sample size, the iteration count and the seed. Scoring is vectorised: every minimal sample is estimated
and scored at once.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import lru_cache
from itertools import combinations
from typing import Literal, TypeVar

import numpy as np

FloatArray = np.ndarray
BoolArray = np.ndarray
IntArray = np.ndarray
Model = TypeVar("Model")
Draw = Literal["permutation", "choice"]

__all__ = ["minimal_samples", "ransac"]


@lru_cache(maxsize=256)
def minimal_samples(n: int, size: int, iterations: int, seed: int, draw: Draw = "permutation") -> IntArray:
    """(S, size) index samples of n data: every subset when there are at most ``iterations`` of them, else
    ``iterations`` random ones from ``default_rng(seed)``. Read-only (cached).

    ``draw`` names the random stream: ``"permutation"`` (the first ``size`` of seeded random permutations, one
    vectorised draw: the solver's) or ``"choice"`` (one ``rng.choice`` per sample: the annotation pipeline's).
    Both are uniform over the subsets; they are two streams only so that neither pipeline's results move
    (a switch changes which samples are tried, so the inliers where points lie near the threshold).
    """
    if math.comb(n, size) <= iterations:
        samples = np.array(list(combinations(range(n), size)), dtype=np.intp).reshape(-1, size)
    elif draw == "permutation":
        samples = np.argsort(np.random.default_rng(seed).random((iterations, n)), axis=1)[:, :size]
    else:
        rng = np.random.default_rng(seed)
        samples = np.array([rng.choice(n, size, replace=False) for _ in range(iterations)])
    samples.flags.writeable = False
    return samples


def ransac(
    samples: IntArray,
    fit_samples: Callable[[IntArray], tuple[FloatArray, BoolArray]],
    errors: Callable[[FloatArray], FloatArray],
    threshold: float,
    refit: Callable[[BoolArray], Model | None],
    model_errors: Callable[[Model], FloatArray],
    rounds: int = 2,
    min_inliers: int | None = None,
    error_weight: float | None = None,
) -> tuple[Model, BoolArray] | None:
    """Best minimal sample by inlier count (then the least inlier error), then refits on the inliers.

    Args:
        samples: (S, k) index samples (:func:`minimal_samples`).
        fit_samples: samples -> (models (S, ...), valid (S,) bool): the minimal estimates, all at once.
        errors: models (S, ...) -> (S, N) residual of every datum under each model (inf where undefined).
        threshold: inlier residual.
        refit: inlier mask (N,) -> model fitted on those data, or None.
        model_errors: one refitted model -> (N,) residuals.
        rounds: refits; each re-selects the inliers of the last model and stops when they no longer change.
        min_inliers: fewest inliers of a usable sample (default k).
        error_weight: the ranking of the samples: None, most inliers, then the least sum of inlier errors;
            a weight w, the largest ``count - w * inlier error sum`` (the solver's, w = 1e-6: samples whose
            errors differ by less than ~1e-9 tie and the first wins; this differs from None only among samples
            fitting their inliers almost exactly, e.g. four points and their own minimal homography, and
            unifying the two changed a synthetic frame's camera).

    Returns:
        ``(model, inliers (N,) bool)`` or None when no sample has enough inliers or the first refit fails.
    """
    need = samples.shape[1] if min_inliers is None else min_inliers
    models, valid = fit_samples(samples)
    err = errors(models)
    inl = (err < threshold) & valid[:, None]
    count = inl.sum(axis=1)
    if count.max(initial=0) < need:
        return None
    cost = np.where(inl, err, 0.0).sum(axis=1)
    best = np.lexsort((cost, -count))[0] if error_weight is None else np.argmax(count - error_weight * cost)
    mask = inl[int(best)]
    model: Model | None = None
    for _ in range(rounds):
        m = refit(mask)
        if m is None:
            break
        model = m
        e = model_errors(m)
        new = np.isfinite(e) & (e < threshold)
        if new.sum() < need or np.array_equal(new, mask):
            break
        mask = new
    return None if model is None else (model, mask)
