"""One seeded RANSAC for any model: the caller gives the minimal-sample estimator, the residual and the refit.

Deterministic (OpenCV's RANSAC cannot be seeded from Python): the samples depend only on the number of data
(and their weights, for :func:`weighted_samples`), the sample size, the iteration count and the seed. Scoring is
vectorised: every minimal sample is estimated and scored at once.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Callable
from functools import lru_cache
from itertools import accumulate, combinations
from typing import Literal, TypeVar

import numpy as np

FloatArray = np.ndarray
BoolArray = np.ndarray
IntArray = np.ndarray
Model = TypeVar("Model")
Models = TypeVar("Models")
Draw = Literal["permutation", "choice"]

__all__ = ["minimal_samples", "ransac", "weighted_samples"]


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


def weighted_samples(p: FloatArray, size: int, iterations: int, seed: int) -> IntArray:
    """(S, size) sorted index samples drawn with probability ``p`` (sums to 1), repeats left out (the first kept).

    The samples of one ``rng.choice(n, size, replace=False, p=p)`` per iteration from ``default_rng(seed)``: the
    camera rescue's stream (confident points are drawn more often), which is why it is not
    :func:`minimal_samples`. ``Generator.choice`` costs ~60 us a call, 20-60 ms for the rescue's 300 draws: so
    its algorithm is replayed here on one block of the same uniforms (:func:`_choice_without_replacement`),
    which gives the same samples (``tests/geometry/test_ransac.py`` pins them against ``rng.choice``).
    """
    n = len(p)
    if size > n or int(np.count_nonzero(np.asarray(p) > 0)) < size:
        raise ValueError("Fewer non-zero entries in p than size")
    rng = np.random.default_rng(seed)
    weights = [float(v) for v in p]
    first_cdf = _normalised_cdf(weights)
    stream = _Uniforms(rng, iterations * size)
    drawn: dict[tuple[int, ...], None] = {}  # insertion-ordered set
    for _ in range(iterations):
        drawn.setdefault(tuple(sorted(_choice_without_replacement(weights, first_cdf, size, stream))), None)
    return np.array(list(drawn), dtype=np.intp).reshape(-1, size)


class _Uniforms:
    """``rng.random()``'s doubles one at a time, drawn in blocks (the same stream: each double takes the next
    64 bits, whatever the block size)."""

    def __init__(self, rng: np.random.Generator, block: int) -> None:
        self.rng, self.block = rng, max(block, 16)
        self.buffer: list[float] = []
        self.pos = 0

    def take(self, k: int) -> list[float]:
        if self.pos + k > len(self.buffer):
            self.buffer = self.buffer[self.pos :] + self.rng.random(self.block).tolist()
            self.pos = 0
        out = self.buffer[self.pos : self.pos + k]
        self.pos += k
        return out


def _normalised_cdf(weights: list[float]) -> list[float]:
    """``np.cumsum(p)`` then ``/= cdf[-1]``, in the same order of float operations (so bit for bit)."""
    cdf = list(accumulate(weights))
    last = cdf[-1]
    return [c / last for c in cdf]


def _choice_without_replacement(
    weights: list[float], first_cdf: list[float], size: int, stream: _Uniforms
) -> list[int]:
    """NumPy's ``Generator.choice(n, size, replace=False, p=weights)`` in draw order: ``size - found`` uniforms
    a round, each placed in the cdf of the weights not yet drawn (``searchsorted(side="right")``), the first of
    each repeated index kept, until ``size`` are found."""
    found: list[int] = []
    cdf = first_cdf
    while len(found) < size:
        x = stream.take(size - len(found))
        if found:
            left = list(weights)
            for i in found:
                left[i] = 0.0
            cdf = _normalised_cdf(left)
        found.extend(dict.fromkeys(bisect_right(cdf, v) for v in x))  # np.unique's first occurrences, in draw order
    return found


def _mean_inlier_error(err: FloatArray, inl: BoolArray) -> FloatArray:
    """(S,) mean error of each sample's inliers (inf without any), one ``np.mean`` per sample as a loop does."""
    mean = np.full(len(err), np.inf)
    for i in np.flatnonzero(inl.any(axis=1)):
        mean[i] = np.mean(err[i][inl[i]])
    return mean


def ransac(
    samples: IntArray,
    fit_samples: Callable[[IntArray], tuple[Models, BoolArray]],
    errors: Callable[[Models], FloatArray],
    threshold: float,
    refit: Callable[[BoolArray], Model | None],
    model_errors: Callable[[Model], FloatArray],
    rounds: int = 2,
    min_inliers: int | None = None,
    error_weight: float | None = None,
    mean_error: bool = False,
) -> tuple[Model, BoolArray] | None:
    """Best minimal sample by inlier count (then the least inlier error), then refits on the inliers.

    Args:
        samples: (S, k) index samples (:func:`minimal_samples`).
        fit_samples: samples -> (models (S, ...), valid (S,) bool): the minimal estimates, all at once (any
            sequence ``errors`` takes and ``models[i]`` indexes).
        errors: models (S, ...) -> (S, N) residual of every datum under each model (inf where undefined).
        threshold: inlier residual.
        refit: inlier mask (N,) -> model fitted on those data, or None.
        model_errors: one refitted model -> (N,) residuals.
        rounds: refits; each re-selects the inliers of the last model and stops when they no longer change.
            0: no refit, the best sample's own model and inliers (``refit`` and ``model_errors`` unused).
        min_inliers: fewest inliers of a usable sample (default k).
        error_weight: the ranking of the samples: None, most inliers, then the least sum of inlier errors;
            a weight w, the largest ``count - w * inlier error sum`` (the solver's, w = 1e-6: samples whose
            errors differ by less than ~1e-9 tie and the first wins; this differs from None only among samples
            fitting their inliers almost exactly, e.g. four points and their own minimal homography, and
            unifying the two changed a synthetic frame's camera).
        mean_error: rank the valid samples by count, then the least *mean* inlier error, the first of equals
            (the camera rescue's ranking; ``error_weight`` is then unused).

    Returns:
        ``(model, inliers (N,) bool)`` or None when no sample is valid, none has enough inliers or the first
        refit fails.
    """
    need = samples.shape[1] if min_inliers is None else min_inliers
    models, valid = fit_samples(samples)
    err = errors(models)
    inl = (err < threshold) & valid[:, None]
    count = inl.sum(axis=1)
    if not valid.any() or count.max(initial=0) < need:
        return None
    if mean_error:
        best = np.lexsort((_mean_inlier_error(err, inl), -count, ~valid))[0]
    else:
        cost = np.where(inl, err, 0.0).sum(axis=1)
        best = np.lexsort((cost, -count))[0] if error_weight is None else np.argmax(count - error_weight * cost)
    mask = inl[int(best)]
    if rounds == 0:
        return models[int(best)], mask  # type: ignore[index]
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
