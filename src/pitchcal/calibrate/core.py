"""``calibrate()``: one pipeline composed of the small strategy functions of this package.

validate -> select keypoint groups -> drop duplicates -> fill from lines -> orientation check (repair)
-> strategy (opencv | multiplane | voter | iterative_voter) -> joint refinement -> recheck of few-point
cameras against the pose prior -> gates -> confidence

Where the keypoints leave several candidate cameras about equally good (label conflicts of the symmetric
pitch, the rescue starts, a recheck), an optional *judge* (a camera -> score from other evidence, e.g.
:class:`pitchcal.evidence.ImageJudge`) picks among them; without one the lowest keypoint error wins.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from pitchcal.calibrate._points import GROUP_OF, PointSet, ground_spread_m
from pitchcal.calibrate.config import SolverConfig
from pitchcal.calibrate.lines import ground_line_correspondences, line_intersection_keypoints
from pitchcal.calibrate.planar import (
    Fit,
    fit_camera_ransac,
    fit_planar_views,
    fit_points_lines_camera,
    mean_error,
)
from pitchcal.calibrate.pose_prior import fit_camera_pose_prior
from pitchcal.calibrate.refine import RefineOutcome, marking_distances, refine_camera
from pitchcal.calibrate.result import CalibrationResult, FailReason
from pitchcal.calibrate.sanity import camera_problem, is_reflected, points_in_front
from pitchcal.calibrate.voter import STRATEGIES, Cache
from pitchcal.camera import Camera
from pitchcal.pitch import FLIP_TB_KEYPOINTS, NUM_KEYPOINTS, ROTATE_KEYPOINTS, SOCCERNET_PITCH, Marking, Plane

log = logging.getLogger(__name__)
FloatArray = np.ndarray

Judge = Callable[[Camera], float]
"""A camera (in the calibration's pixels) -> a score, higher meaning more likely right, from evidence the
keypoints do not carry."""

_TB_KEYPOINTS = FLIP_TB_KEYPOINTS
_ROT_KEYPOINTS = ROTATE_KEYPOINTS
_LEFT_HALF = (SOCCERNET_PITCH.keypoints[:, 0] < 0) | (
    (SOCCERNET_PITCH.keypoints[:, 0] == 0) & (SOCCERNET_PITCH.keypoints[:, 1] < 0)
)
"""Keypoints of the left half (the halfway line's: its top half); the 180° rotation maps them to the others."""
_TB_MARKINGS = SOCCERNET_PITCH.marking_permutation(1.0, -1.0)


def _as_observations(
    obs: Mapping[Marking, FloatArray] | None, what: str
) -> dict[Marking, FloatArray] | FailReason:
    """Validate line/conic input: (N, 2) arrays; NaN rows dropped; inf is INVALID_INPUT."""
    out: dict[Marking, FloatArray] = {}
    for marking, pts in (obs or {}).items():
        if not isinstance(marking, Marking):
            raise ValueError(f"{what} keys must be Marking, got {marking!r}")
        a = np.asarray(pts, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 2:
            raise ValueError(f"{what}[{marking.name}] must have shape (N, 2), got {a.shape}")
        if np.isinf(a).any():
            return FailReason.INVALID_INPUT
        a = a[~np.isnan(a).any(axis=1)]
        if len(a):
            out[marking] = a
    return out


def _invalid_keypoints(keypoints: FloatArray) -> bool:
    """Infinite coordinates, or a present point whose confidence is NaN or outside [0, 1]."""
    xy, conf = keypoints[:, :2], keypoints[:, 2]
    if np.isinf(xy).any():
        return True
    present = np.all(np.isfinite(xy), axis=1)
    c = conf[present]
    return bool(np.any(~np.isfinite(c)) or np.any(c < 0.0) or np.any(c > 1.0))


def _drop_duplicates(points: PointSet, tol_px: float) -> tuple[PointSet, list[int]]:
    """Drop every keypoint that lies within ``tol_px`` of another (a collapsed homography fill)."""
    idx = points.indices
    if len(idx) < 2:
        return points, []
    p = points.pixels[idx]
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    dup = idx[(d < tol_px).any(axis=1)]
    if len(dup) == 0:
        return points, []
    mask = points.mask.copy()
    mask[dup] = False
    return PointSet(points.pixels, points.confidence, mask), dup.tolist()


def _fill_from_lines(
    points: PointSet, lines: Mapping[Marking, FloatArray], image_wh: tuple[int, int], config: SolverConfig
) -> tuple[PointSet, list[int]]:
    """Missing line-line keypoints from intersections of the given lines (also outside the image)."""
    if not lines or not config.use_line_intersections:
        return points, []
    if config.fill_only_below and points.count >= config.fill_only_below:
        return points, []
    inter = line_intersection_keypoints(
        lines, image_wh, config.min_line_angle_deg, config.max_intersection_factor, config.max_corner_gap_px
    )
    fill = ~points.mask & np.all(np.isfinite(inter), axis=1)
    if not fill.any():
        return points, []
    pix = points.pixels.copy()
    conf = points.confidence.copy()
    pix[fill] = inter[fill]
    m = config.fill_margin_px
    inside = (inter[:, 0] >= -m) & (inter[:, 0] <= image_wh[0] + m)
    inside &= (inter[:, 1] >= -m) & (inter[:, 1] <= image_wh[1] + m)
    conf[fill] = np.where(inside[fill], config.line_point_confidence, config.outside_point_confidence)
    return PointSet(pix, conf, points.mask | fill), np.flatnonzero(fill).tolist()


def _relabel_top_bottom(
    points: PointSet, markings: dict[Marking, FloatArray]
) -> tuple[PointSet, dict[Marking, FloatArray]]:
    """Swap top and bottom labels (y -> -y): keypoint i becomes its mirror ``perm[i]``."""
    pix = np.full_like(points.pixels, np.nan)
    conf = np.zeros_like(points.confidence)
    mask = np.zeros_like(points.mask)
    pix[_TB_KEYPOINTS] = points.pixels
    conf[_TB_KEYPOINTS] = points.confidence
    mask[_TB_KEYPOINTS] = points.mask
    return PointSet(pix, conf, mask), {_TB_MARKINGS[m]: p for m, p in markings.items()}


def _spread_fraction(pixels: FloatArray, image_wh: tuple[int, int]) -> float:
    """Area fraction of the image covered by the bounding box of the observations (clipped to the image)."""
    if len(pixels) < 2:
        return 0.0
    w, h = image_wh
    p = np.clip(pixels, [0, 0], [w, h])
    span = p.max(axis=0) - p.min(axis=0)
    return float(span[0] * span[1] / (w * h))


def confidence_score(
    inlier_residuals_px: FloatArray, n_observations: int, spread: float, config: SolverConfig
) -> float:
    """Confidence in [0, 1] from the inlier residuals, the inlier share, their number and their spread.

    ``exp(-(rms / s_e)²) · (n_in / n) · (1 - exp(-n_in / s_n)) · min(1, spread / s_s)``: a camera that explains
    many well-spread observations to a few pixels scores near 1; few points, many outliers, a small image area
    or large residuals pull it down. ``bench/oracle.py`` tabulates the per-frame Acc@5 against it.

    Args:
        inlier_residuals_px: (K,) residuals of the observations the camera explains.
        n_observations: all observations (keypoints and line/conic points), inliers or not.
        spread: fraction of the image box the observations cover.
    """
    n_in = len(inlier_residuals_px)
    if n_in == 0 or n_observations == 0:
        return 0.0
    rms = float(np.sqrt(np.mean(inlier_residuals_px**2)))
    c = (
        np.exp(-((rms / config.confidence_error_scale_px) ** 2))
        * (n_in / n_observations)
        * (1.0 - np.exp(-n_in / config.confidence_points_scale))
        * min(1.0, spread / config.confidence_spread_scale)
    )
    return float(np.clip(c, 0.0, 1.0))


def calibrate(
    keypoints: FloatArray,
    lines: Mapping[Marking, FloatArray] | None = None,
    conics: Mapping[Marking, FloatArray] | None = None,
    image_size: tuple[int, int] = (960, 540),
    config: SolverConfig = SolverConfig(),
    judge: Judge | None = None,
) -> CalibrationResult:
    """Calibrate one frame from keypoints and, optionally, line and conic points.

    Args:
        keypoints: (57, 3) float64: x, y pixels (x right, y down) and confidence in [0, 1]; NaN x/y = missing.
        lines: straight class -> (N >= 2, 2) pixels on the marking.
        conics: conic class -> (N, 2) pixels on the circle/arc.
        image_size: (W, H); the principal point is fixed at (W/2, H/2).
        config: thresholds and the strategy (``config.algorithm``).
        judge: picks among candidate cameras the keypoints cannot tell apart (within
            ``config.judge_slack_points``); None: the lowest keypoint error.

    Returns:
        A :class:`CalibrationResult`: the camera, or None with the :class:`FailReason`. Never raises for data
        problems; wrong shapes or key types (caller bugs) raise ``ValueError``.

    The engine's one sequence, kept in one place (~60 lines of code) so that every exit (invalid input, the
    symmetric split, a reflection, a strategy's failure and its rescue, the recheck) can be read in order; its
    steps are the named functions it calls.
    """
    t0 = time.perf_counter()
    kp, image_wh = _checked_arguments(keypoints, image_size)
    algo = config.algorithm
    line_obs = _as_observations(lines, "lines")
    conic_obs = _as_observations(conics, "conics")
    if isinstance(line_obs, FailReason) or isinstance(conic_obs, FailReason) or _invalid_keypoints(kp):
        return CalibrationResult.failure(FailReason.INVALID_INPUT, algo)
    if config.symmetric_conflict_px > 0:
        offered = _usable(PointSet.from_keypoints(kp), config)
        pairs = _symmetric_conflicts(offered, config)
        if pairs:
            return _resolve_symmetric(kp, offered, pairs, lines, conics, image_wh, config, t0, judge)
    line_obs = {m: p for m, p in line_obs.items() if not m.is_conic}
    conic_obs = {m: p for m, p in conic_obs.items() if m.is_conic}
    diag: dict[str, Any] = {}
    points, filled_mask = _prepared_points(kp, line_obs, image_wh, config, diag)
    markings: dict[Marking, FloatArray] = {**line_obs, **conic_obs}
    t_prep = time.perf_counter()

    usable = _usable(points, config)
    early = _point_set_problem(usable, config)
    if early is not None:
        return _rescue_or_fail(early, usable, line_obs, markings, image_wh, config, diag, t0, judge)
    if config.check_orientation and is_reflected(usable, config):
        if not config.repair_reflected:
            return _fail(FailReason.REFLECTED, algo, diag, t0)
        given = (usable, line_obs, markings)
        points, markings, line_obs, filled_mask, usable = _relabelled_top_bottom(
            points, markings, filled_mask, config, diag
        )
        if is_reflected(usable, config):  # a mix, not a swap: the camera RANSAC may find a consistent subset
            return _rescue_or_fail(FailReason.REFLECTED, *given, image_wh, config, diag, t0, judge)

    cache: Cache = {}
    outcome = STRATEGIES[algo](points, image_wh, config, cache)
    t_solve = time.perf_counter()
    if isinstance(outcome, FailReason):
        return _rescue_or_fail(outcome, usable, line_obs, markings, image_wh, config, diag, t0, judge)
    fit: Fit = outcome
    timings = {"prepare": t_prep - t0, "solve": t_solve - t_prep}
    pool = _refinement_pool(usable, markings, filled_mask, config)
    camera, name, used = fit.camera, fit.name, points.with_mask(fit.used)
    if config.refine:
        outcome_r = refine_camera(
            camera, pool.world, pool.image, markings, image_wh, config, pool.confidence[pool.mask]
        )
        diag["refine"] = _refine_diagnostics(outcome_r)
        if outcome_r.accepted:
            camera = outcome_r.camera
            name += "+refine"
        timings["refine"] = time.perf_counter() - t_solve
    if _needs_recheck(camera, pool, config):
        t_check = time.perf_counter()
        better = _recheck(camera, pool, markings, image_wh, config, judge)
        timings["recheck"] = time.perf_counter() - t_check
        if better is not None:
            diag["rechecked_from"] = name
            camera, name, used = better
            pool = used
    return _finish(camera, name, used, pool, markings, image_wh, config, diag, timings, t0)


def _checked_arguments(
    keypoints: FloatArray, image_size: tuple[int, int]
) -> tuple[FloatArray, tuple[int, int]]:
    """The keypoints as float64 and the image size as ints; a wrong shape or size (a caller's bug) raises."""
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.shape != (NUM_KEYPOINTS, 3):
        raise ValueError(f"keypoints must have shape ({NUM_KEYPOINTS}, 3), got {kp.shape}")
    if len(image_size) != 2 or min(image_size) <= 0:
        raise ValueError(f"image_size must be (W, H) > 0, got {image_size}")
    return kp, (int(image_size[0]), int(image_size[1]))


def _relabelled_top_bottom(
    points: PointSet,
    markings: dict[Marking, FloatArray],
    filled_mask: np.ndarray,
    config: SolverConfig,
    diag: dict[str, Any],
) -> tuple[PointSet, dict[Marking, FloatArray], dict[Marking, FloatArray], np.ndarray, PointSet]:
    """A reflected labelling repaired by swapping top and bottom -> (points, markings, line markings, filled mask,
    usable points), all relabelled; noted in ``diag``."""
    points, markings = _relabel_top_bottom(points, markings)
    line_obs = {m: p for m, p in markings.items() if not m.is_conic}
    relabelled_filled = np.zeros_like(filled_mask)
    relabelled_filled[_TB_KEYPOINTS] = filled_mask
    diag["relabelled"] = "top-bottom"
    return points, markings, line_obs, relabelled_filled, _usable(points, config)


def _refinement_pool(
    usable: PointSet, markings: Mapping[Marking, FloatArray], filled_mask: np.ndarray, config: SolverConfig
) -> PointSet:
    """The points the refinement and the recheck see: keypoints of the selection that the fit left out may still
    be right, so everything usable of the refinement's groups; with markings, every usable point but those
    filled from the lines (the line points themselves enter the refinement; their intersections need not)."""
    if markings:
        return usable.with_mask(~filled_mask)
    return usable.with_mask(np.array([g in config.refine_keypoint_groups for g in GROUP_OF]))


def _prepared_points(
    kp: FloatArray,
    line_obs: Mapping[Marking, FloatArray],
    image_wh: tuple[int, int],
    config: SolverConfig,
    diag: dict[str, Any],
) -> tuple[PointSet, np.ndarray]:
    """The keypoints the strategies see: the configured groups, without points that share a pixel, with missing
    line-line points filled from the given lines -> (points, (57,) bool: filled from lines). Notes in ``diag``."""
    points = PointSet.from_keypoints(kp)
    points = points.with_mask(np.array([g in config.keypoint_groups for g in GROUP_OF]))
    points, dups = _drop_duplicates(points, config.duplicate_px)
    if dups:
        diag["dropped_duplicates"] = dups
    points, filled = _fill_from_lines(points, line_obs, image_wh, config)
    filled_mask = np.zeros(NUM_KEYPOINTS, dtype=bool)
    filled_mask[filled] = True
    if filled:
        diag["filled_from_lines"] = filled
    return points, filled_mask


def _symmetric_conflicts(points: PointSet, config: SolverConfig) -> list[tuple[int, int]]:
    """(left, right) index pairs that the 180° rotation swaps, both in ``points`` and within
    ``symmetric_conflict_px`` of each other in the image."""
    usable, pix = points.mask, points.pixels
    pairs = []
    for i in np.flatnonzero(usable & _LEFT_HALF):
        j = int(_ROT_KEYPOINTS[i])
        if usable[j] and np.linalg.norm(pix[i] - pix[j]) < config.symmetric_conflict_px:
            pairs.append((int(i), j))
    return pairs


def _resolve_symmetric(
    kp: FloatArray,
    everything: PointSet,
    pairs: list[tuple[int, int]],
    lines: Mapping[Marking, FloatArray] | None,
    conics: Mapping[Marking, FloatArray] | None,
    image_wh: tuple[int, int],
    config: SolverConfig,
    t0: float,
    judge: Judge | None = None,
) -> CalibrationResult:
    """Calibrate with both labels of each conflicting pair, with only the left ones and with only the right
    ones; keep the camera with the lowest truncated error over ``everything`` (the usable points; each camera
    can explain at most one label of a pair, so the comparison is fair), or the judge's choice among those the
    error cannot tell apart. Ties keep the unchanged input."""
    inner = replace(config, symmetric_conflict_px=0.0)
    left = [i for i, _ in pairs]
    right = [j for _, j in pairs]
    results = []
    for kept, drop in (("both", []), ("left", right), ("right", left)):
        variant = kp.copy()
        variant[drop] = np.nan
        results.append((kept, calibrate(variant, lines, conics, image_wh, inner, judge)))
    found = [(kept, res, res.camera) for kept, res in results if res.camera is not None]
    best_kept, best = results[0]  # no camera at all: the unchanged input's failure
    if found:
        costs = [_truncated_cost(cam, everything, config.rescue_inlier_px) for _, _, cam in found]
        best_kept, best, _ = found[_choose([cam for _, _, cam in found], costs, judge, config)]
    best.diagnostics["symmetric_conflicts"] = pairs
    best.diagnostics["kept_labels"] = best_kept
    best.timings["total"] = time.perf_counter() - t0
    return best


def _choose(cameras: Sequence[Camera], costs: Sequence[float], judge: Judge | None, config: SolverConfig) -> int:
    """The candidate to keep: the lowest keypoint cost; with a judge, its best among the candidates within
    ``judge_slack_points`` unexplained points of that cost (a tie keeps the earlier candidate)."""
    order = int(np.argmin(costs))
    if judge is None or len(cameras) < 2:
        return order
    slack = config.judge_slack_points * config.rescue_inlier_px**2
    close = [i for i, c in enumerate(costs) if c <= costs[order] + slack]
    if len(close) < 2:
        return order
    scores = [judge(cameras[i]) for i in close]
    return close[int(np.argmax(scores))]


def _usable(points: PointSet, config: SolverConfig) -> PointSet:
    """The points above the lowest confidence level any strategy of ``config`` uses."""
    return points.with_mask(points.confidence > config.usable_confidence)


def _refine_diagnostics(outcome: RefineOutcome) -> dict[str, Any]:
    return {
        "accepted": outcome.accepted,
        "cost_before": outcome.cost_before,
        "cost_after": outcome.cost_after,
        "nfev": outcome.nfev,
        "marking_points": outcome.n_marking_points,
    }


def _point_set_problem(usable: PointSet, config: SolverConfig) -> FailReason | None:
    """Too few points, too few ground points, or collinear ground points."""
    if usable.count < config.fewest_points:
        return FailReason.TOO_FEW_POINTS
    if usable.on_plane(Plane.GROUND).count < config.min_ground_points:
        return FailReason.DEGENERATE_PLANE
    if ground_spread_m(usable) < config.min_spread_m:
        return FailReason.DEGENERATE_PLANE
    return None


def _rescue_or_fail(
    reason: FailReason,
    usable: PointSet,
    lines: Mapping[Marking, FloatArray],
    markings: Mapping[Marking, FloatArray],
    image_wh: tuple[int, int],
    config: SolverConfig,
    diag: dict[str, Any],
    t0: float,
    judge: Judge | None = None,
) -> CalibrationResult:
    """When the strategy fails: multiplane with planar views of only 4 points, then (with lines) a joint
    point + line homography, then (unless points are simply too few) a camera RANSAC over all points with the
    sanity limits inside its loop, and last a camera from the real broadcast camera positions (4 points
    suffice); the first start the refinement can make plausible wins, or with a judge its choice among the
    plausible starts the keypoints cannot tell apart. Otherwise the failure ``reason``."""
    if not config.rescue or not config.refine or reason is FailReason.INVALID_INPUT:
        return _fail(reason, config.algorithm, diag, t0)
    t_solve = time.perf_counter()
    starts: list[Fit] = []
    if usable.on_plane(Plane.GROUND).count >= 4 and ground_spread_m(usable) >= config.min_spread_m:
        relaxed = fit_planar_views(
            usable, tuple(Plane), image_wh, replace(config, min_points_per_plane=4), "relaxed"
        )
        if isinstance(relaxed, Fit):
            starts.append(relaxed)
    if lines and config.use_line_intersections:
        pitch_lines, image_lines = ground_line_correspondences(lines)
        pl = fit_points_lines_camera(usable, pitch_lines, image_lines, image_wh)
        if isinstance(pl, Fit):
            starts.append(pl)
    if config.rescue_ransac_iterations > 0 and reason is not FailReason.TOO_FEW_POINTS:
        ransac = fit_camera_ransac(usable, image_wh, config)
        if isinstance(ransac, Fit):
            starts.append(ransac)
    rescued: list[tuple[Fit, PointSet, RefineOutcome]] = []
    for start in _rescue_starts(starts, usable, image_wh, config):
        # the outliers of the RANSAC and the pose prior must not enter their refinement; the other starts
        # refine on every usable point
        pool = usable.with_mask(start.used) if start.name in _INLIER_STARTS else usable
        refined = _refined_plausible(start.camera, pool, markings, image_wh, config)
        if refined is not None:
            rescued.append((start, pool, refined))
            if judge is None:
                break
    if not rescued:
        return _fail(reason, config.algorithm, diag, t0)
    costs = [_truncated_cost(r.camera, usable, config.rescue_inlier_px) for _, _, r in rescued]
    start, pool, refined = rescued[_choose([r.camera for _, _, r in rescued], costs, judge, config)]
    camera = refined.camera  # the start itself when the refinement could not improve it
    diag["rescued_from"] = reason.value
    diag["refine"] = _refine_diagnostics(refined)
    timings = {"refine": time.perf_counter() - t_solve}
    name = f"{start.name}+refine" if refined.accepted else start.name
    return _finish(camera, name, pool, pool, markings, image_wh, config, diag, timings, t0)


def _refined_plausible(
    start: Camera,
    pool: PointSet,
    markings: Mapping[Marking, FloatArray],
    image_wh: tuple[int, int],
    config: SolverConfig,
) -> RefineOutcome | None:
    """``start`` refined on ``pool`` (and the markings), or None when the result fails the sanity limits or has
    points of ``pool`` behind it."""
    refined = refine_camera(start, pool.world, pool.image, markings, image_wh, config, pool.confidence[pool.mask])
    if camera_problem(refined.camera, config) is not None:
        return None
    if pool.count and not points_in_front(refined.camera, pool):
        return None
    return refined


_INLIER_STARTS = ("ransac", "pose-prior")
"""Rescue starts that chose their points: only those enter the refinement."""


def _rescue_starts(
    starts: list[Fit], usable: PointSet, image_wh: tuple[int, int], config: SolverConfig
) -> Iterator[Fit]:
    """The rescue's starts in order, then the pose prior's (lazily: it costs ~20 ms, and without a judge the
    first plausible start ends the loop)."""
    yield from starts
    if config.pose_prior_min_points > 0 and usable.count >= config.pose_prior_min_points:
        prior = fit_camera_pose_prior(usable, image_wh, config)
        if isinstance(prior, Fit):
            yield prior


_RECHECK_MARGIN = 0.8
"""The pose prior's camera replaces a rechecked one only below this fraction of its truncated error."""


def _needs_recheck(camera: Camera, pool: PointSet, config: SolverConfig) -> bool:
    """Few points, and the camera leaves ``recheck_unexplained`` of them out or explains the others poorly."""
    if config.recheck_max_points <= 0 or not config.rescue or not config.refine:
        return False
    if not 0 < pool.count <= config.recheck_max_points:
        return False
    err = np.nan_to_num(camera.reprojection_errors(pool.world, pool.image), nan=np.inf)
    explained = err < config.rescue_inlier_px
    if int((~explained).sum()) >= config.recheck_unexplained:
        return True
    return not explained.any() or float(np.sqrt(np.mean(err[explained] ** 2))) > config.recheck_rmse_px


def _truncated_cost(camera: Camera, pool: PointSet, tau_px: float) -> float:
    """Confidence-weighted sum of squared errors capped at ``tau_px``: an unexplained point costs tau²."""
    err = np.nan_to_num(camera.reprojection_errors(pool.world, pool.image), nan=np.inf)
    return float(np.sum(pool.confidence[pool.mask] * np.minimum(err, tau_px) ** 2))


def _recheck(
    camera: Camera,
    pool: PointSet,
    markings: Mapping[Marking, FloatArray],
    image_wh: tuple[int, int],
    config: SolverConfig,
    judge: Judge | None = None,
) -> tuple[Camera, str, PointSet] | None:
    """The pose prior's camera, refined on the points it explains, with those points, when its truncated
    error over all of ``pool`` is below ``_RECHECK_MARGIN`` times the given camera's (or, with a judge, when
    the two errors are within its slack and the judge prefers it); else None. (The camera RANSAC as a second
    candidate changed no dev-set score and cost ~30 ms per rechecked frame.)"""
    if config.pose_prior_min_points <= 0 or pool.count < config.pose_prior_min_points:
        return None
    prior = fit_camera_pose_prior(pool, image_wh, config)
    if not isinstance(prior, Fit):
        return None
    refined = _refined_plausible(prior.camera, pool.with_mask(prior.used), markings, image_wh, config)
    if refined is None:
        return None
    cam = refined.camera
    tau = config.rescue_inlier_px
    costs = [_truncated_cost(camera, pool, tau), _truncated_cost(cam, pool, tau)]
    if judge is not None and abs(costs[1] - costs[0]) <= config.judge_slack_points * tau**2:
        if _choose([camera, cam], costs, judge, config) == 0:
            return None
    elif costs[1] >= _RECHECK_MARGIN * costs[0]:
        return None
    err = np.nan_to_num(cam.reprojection_errors(pool.world, pool.image), nan=np.inf)
    explained = np.zeros(NUM_KEYPOINTS, dtype=bool)
    explained[pool.indices[err < tau]] = True
    name = f"{prior.name}+refine" if refined.accepted else prior.name
    return cam, name, pool.with_mask(explained)


def _finish(
    camera: Camera,
    name: str,
    used: PointSet,
    pool: PointSet,
    markings: Mapping[Marking, FloatArray],
    image_wh: tuple[int, int],
    config: SolverConfig,
    diag: dict[str, Any],
    timings: dict[str, float],
    t0: float,
) -> CalibrationResult:
    """Final gates (sanity, error), inliers, rmse and confidence."""
    problem = camera_problem(camera, config)
    if problem is not None:
        return _fail(problem, name, diag, t0)
    rmse = mean_error(camera, used)
    if not rmse < config.max_final_rmse_px:
        return _fail(FailReason.RMSE_TOO_HIGH, name, diag, t0, rmse)
    err_all = camera.reprojection_errors(pool.world, pool.image)
    inliers = np.zeros(NUM_KEYPOINTS, dtype=bool)
    inliers[pool.indices] = err_all < config.refine_inlier_px
    d_mark = marking_distances(camera, markings, config)
    res = np.concatenate([err_all[err_all < config.refine_inlier_px], d_mark[d_mark < config.refine_gate_px]])
    n_all = len(err_all) + len(d_mark)
    obs_px = np.concatenate([pool.image, *markings.values()]) if markings else pool.image
    conf = confidence_score(res, n_all, _spread_fraction(obs_px, image_wh), config)
    timings["total"] = time.perf_counter() - t0
    inlier_rmse = float(np.mean(err_all[inliers[pool.indices]])) if inliers.any() else rmse
    diag["inlier_rmse"] = inlier_rmse
    return CalibrationResult(
        camera=camera, reason=None, rmse=rmse, inliers=inliers, algorithm=name, confidence=conf,
        timings=timings, diagnostics=diag,
    )  # fmt: skip


def _fail(
    reason: FailReason, algorithm: str, diag: dict[str, Any], t0: float, rmse: float = float("inf")
) -> CalibrationResult:
    r = CalibrationResult.failure(reason, algorithm, diag)
    r.rmse = rmse
    r.timings = {"total": time.perf_counter() - t0}
    return r


__all__ = ["calibrate", "confidence_score"]
