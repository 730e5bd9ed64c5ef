"""The paper's ``voter`` and ``iterative_voter``, and the table of selectable strategies.

Every strategy is a function ``(points, image_wh, config, cache) -> Fit | FailReason``. The cache maps a point
selection (:meth:`PointSet.key`) to its outcome, so a candidate subset or a confidence level whose point set
did not change is never calibrated twice.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from functools import partial

import numpy as np

from pitchcal.calibrate._points import LINE_LINE_MASK, OFF_GROUND, PLANE_MASKS, PointSet
from pitchcal.calibrate.config import SolverConfig
from pitchcal.calibrate.planar import (
    Fit,
    fit_homography_camera,
    fit_multiplane,
    fit_opencv,
    reprojection_errors,
)
from pitchcal.calibrate.result import FailReason
from pitchcal.calibrate.sanity import camera_problem, ground_homography, points_in_front
from pitchcal.pitch import Plane

Outcome = Fit | FailReason
Cache = dict[bytes, Outcome]
Strategy = Callable[[PointSet, tuple[int, int], SolverConfig, Cache], Outcome]
BoolArray = np.ndarray


def _checked(fit: Outcome, points: PointSet, config: SolverConfig) -> Outcome:
    """A fit that passes the sanity limits and sees its points in front; else the reason."""
    if isinstance(fit, FailReason):
        return fit
    problem = camera_problem(fit.camera, config)
    if problem is not None:
        return problem
    if not points_in_front(fit.camera, points.with_mask(fit.used)):
        return FailReason.REFLECTED
    return fit


def _cached(cache: Cache, tag: str, points: PointSet, compute: Callable[[], Outcome]) -> Outcome:
    key = tag.encode() + points.key()
    if key not in cache:
        cache[key] = compute()
    return cache[key]


def _gated(fit: Outcome, config: SolverConfig) -> Outcome:
    if isinstance(fit, Fit) and not fit.error_px < config.max_rmse_px:
        return FailReason.RMSE_TOO_HIGH
    return fit


def solve_opencv(points: PointSet, image_wh: tuple[int, int], config: SolverConfig, cache: Cache) -> Outcome:
    """``opencv``: ground points above ``conf_thresh``, one planar view."""
    sel = points.with_mask(points.confidence > config.conf_thresh)
    fit = _cached(cache, "opencv", sel, lambda: _checked(fit_opencv(sel, image_wh, config), sel, config))
    return _gated(fit, config)


def solve_multiplane(
    points: PointSet, image_wh: tuple[int, int], config: SolverConfig, cache: Cache
) -> Outcome:
    """``multiplane``: ground and goal planes above ``conf_thresh``, each plane one view."""
    sel = points.with_mask(points.confidence > config.conf_thresh)
    fit = _cached(cache, "multi", sel, partial(_checked_multiplane, sel, image_wh, config))
    return _gated(fit, config)


def _accurate_mask(points: PointSet, config: SolverConfig) -> BoolArray:
    """Ground points kept by a ``ransac_threshold_px`` RANSAC homography, plus the crossbar points."""
    ground = points.on_plane(Plane.GROUND)
    accurate = points.mask & OFF_GROUND
    if ground.count >= 4:
        fit = ground_homography(ground.world[:, :2], ground.image, config.ransac_threshold_px, config)
        if fit is not None:
            accurate = accurate.copy()
            accurate[ground.indices[fit[1]]] = True
    return accurate


def voter_candidates(points: PointSet, config: SolverConfig) -> Iterator[tuple[str, BoolArray]]:
    """The voter's point subsets, lazily: all points; line-line intersections only; the ground points that a
    5 px RANSAC homography keeps, plus the crossbar points; all ground points."""
    yield "all", points.mask
    yield "line-line", points.mask & LINE_LINE_MASK
    yield "accurate", _accurate_mask(points, config)
    yield "ground", points.mask & PLANE_MASKS[Plane.GROUND]


def _checked_multiplane(points: PointSet, image_wh: tuple[int, int], config: SolverConfig) -> Outcome:
    return _checked(fit_multiplane(points, image_wh, config), points, config)


def _ranking_error(fit: Fit, points: PointSet, config: SolverConfig) -> float:
    """Truncated mean reprojection error over all selected points: how well the camera explains the pattern."""
    err = np.minimum(reprojection_errors(fit.camera, points), config.candidate_error_cap_px)
    return float(np.mean(err)) if len(err) else float("inf")


def run_voter(points: PointSet, image_wh: tuple[int, int], config: SolverConfig, cache: Cache) -> Outcome:
    """Calibrate each candidate subset (multiplane), drop the implausible ones, pick one.

    The "all" candidate wins when its own error is below ``prefer_all_px``; otherwise the candidate that best
    explains all points (truncated mean error). It must have an own error below ``max_rmse_px``. Without any
    candidate, the homography camera is the fallback when its error is below ``homography_fallback_px``.
    """
    fits: list[tuple[str, Fit]] = []
    reasons: list[FailReason] = []
    for name, mask in voter_candidates(points, config):
        sub = points.with_mask(mask)
        if sub.count < config.min_points:
            reasons.append(FailReason.TOO_FEW_POINTS)
            continue
        out = _gated(
            _cached(cache, "multi", sub, partial(_checked_multiplane, sub, image_wh, config)), config
        )
        if isinstance(out, FailReason):
            reasons.append(out)
            continue
        if name == "all" and out.error_px < config.prefer_all_px:
            # it wins whatever the other candidates give: do not compute them
            return Fit(out.camera, "voter/all", out.error_px, out.used)
        fits.append((name, out))
    if fits:
        best_name, best = min(fits, key=lambda nf: _ranking_error(nf[1], points, config))
        return Fit(best.camera, f"voter/{best_name}", best.error_px, best.used)
    hom = _cached(
        cache,
        "hom",
        points,
        lambda: _checked(fit_homography_camera(points, image_wh, config), points, config),
    )
    if isinstance(hom, Fit) and hom.error_px < config.homography_fallback_px:
        return Fit(hom.camera, "voter/homography", hom.error_px, hom.used)
    return _most_informative(reasons + ([hom] if isinstance(hom, FailReason) else [FailReason.RMSE_TOO_HIGH]))


def _most_informative(reasons: list[FailReason]) -> FailReason:
    """The failure to report: a plausibility or error failure beats 'too few points' of small subsets."""
    for r in reasons:
        if r is not FailReason.TOO_FEW_POINTS and r is not FailReason.DEGENERATE_PLANE:
            return r
    return reasons[0] if reasons else FailReason.TOO_FEW_POINTS


def solve_voter(points: PointSet, image_wh: tuple[int, int], config: SolverConfig, cache: Cache) -> Outcome:
    """``voter`` at ``conf_thresh``."""
    sel = points.with_mask(points.confidence > config.conf_thresh)
    if sel.count < config.min_points:
        return FailReason.TOO_FEW_POINTS
    return run_voter(sel, image_wh, config, cache)


def solve_iterative_voter(
    points: PointSet, image_wh: tuple[int, int], config: SolverConfig, cache: Cache
) -> Outcome:
    """``iterative_voter``: the voter at each of ``conf_threshs`` (decreasing), first plausible camera wins.

    A level whose point set equals the previous level's is skipped (it would fail the same way).
    """
    last: FailReason = FailReason.TOO_FEW_POINTS
    previous: BoolArray | None = None
    for level, thresh in enumerate(config.conf_threshs):
        sel = points.with_mask(points.confidence > thresh)
        if previous is not None and np.array_equal(sel.mask, previous):
            continue
        previous = sel.mask
        if sel.count < config.min_points:
            last = FailReason.TOO_FEW_POINTS
            continue
        out = run_voter(sel, image_wh, config, cache)
        if isinstance(out, Fit):
            return Fit(
                out.camera, f"iterative_voter@{level}/{out.name.split('/', 1)[1]}", out.error_px, out.used
            )
        last = out
    return last


STRATEGIES: dict[str, Strategy] = {
    "opencv": solve_opencv,
    "multiplane": solve_multiplane,
    "voter": solve_voter,
    "iterative_voter": solve_iterative_voter,
}
"""Strategy by :attr:`SolverConfig.algorithm` name."""
