"""Stage 7: the homography fill. A trusted homography of the derived ground points (the annotation homography when
one passed its gates) checks the analytic conic points and fills the 13 extras and any missing ground point it
predicts precisely enough."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np

from pitchcal.annotations._fits import CLICK_SIGMA_PX, Box, FitCache, in_box, quality_from_std
from pitchcal.annotations.annotation_homography import MAX_FILL_RESIDUAL_PX, annotation_evidence
from pitchcal.annotations.conic_points import check_conic_points
from pitchcal.annotations.options import DeriveOptions
from pitchcal.annotations.result import SOURCE_HOMOGRAPHY, SOURCE_LINE_LINE, KeypointState
from pitchcal.geometry.homography import HomographyFit, apply, orientation_signs
from pitchcal.geometry.homography_refine import AnnotationHomography, prediction_std
from pitchcal.pitch import NUM_KEYPOINTS, Marking, Pitch, Plane

FloatArray = np.ndarray
StdFn = Callable[[FloatArray], FloatArray]
"""(N, 2) pitch metres -> (N,) px: a homography's prediction std."""

MAX_FILL_STD_PX = 5.0
"""A homography-filled point whose prediction std exceeds this (px) is not kept."""


def fill_from_homography(
    state: KeypointState,
    classes: Mapping[Marking, FloatArray],
    opts: DeriveOptions,
    pre: AnnotationHomography | None,
    fits: FitCache,
    warnings: list[str],
) -> FloatArray | None:
    """Project the missing ground points through a trusted homography of the derived ground points.

    Args:
        state: the keypoints so far (modified: conic points checked, missing ground points filled).
        classes: the annotated pixels per class (the lines and arcs a fitted homography is refined on).
        pre: the annotation homography, used as it is when given.

    Returns:
        The (3, 3) homography used (pitch m -> px), or None when no trusted one was found.
    """
    pitch = opts.pitch
    world = pitch.keypoints
    ground_all = [i for i in range(NUM_KEYPOINTS) if Plane.GROUND in pitch.keypoint_planes[i]]
    w, h = opts.image_wh
    # inputs: line-line points up to one image size outside the image (far ones are unstable), conic points
    # only near the image (beyond it they are extrapolations of a partial arc)
    wide: Box = (-w, -h, 2.0 * w, 2.0 * h)
    near: Box = (-0.25 * w, -0.25 * h, 1.25 * w, 1.25 * h)
    sources = state.sources
    have = [
        i
        for i in ground_all
        if np.all(np.isfinite(state.kp[i]))
        and in_box(state.kp[i], wide if sources[i] == SOURCE_LINE_LINE else near)
    ]
    # the analytic conic points are checked against the fill, never fitted by it, unless the line-line points
    # alone cannot seed a homography (the arcs then constrain the refinement as curves)
    have_ll = [i for i in have if sources[i] == SOURCE_LINE_LINE]
    if len(have_ll) >= 4:
        have = have_ll
    if pre is not None:
        # the annotation homography was fitted and checked already: use it as it is
        if have_ll:
            ref = world[have_ll, :2]
        else:  # the pitch point seen at the image centre
            ref, _ = apply(np.linalg.inv(pre.h), np.array([[w / 2, h / 2]]))
        return _project_fill(state, world, ground_all, pre.h, pre.std, ref)
    if len(have) < 4:
        return None
    hom = fits.trusted(world[have, :2], state.kp[have])
    if hom is None:
        warnings.append("homography fill: no homography could be fitted")
        return None
    chosen = _trusted_fill_homography(hom, have, state, classes, pitch, fits)
    if isinstance(chosen, list):
        warnings.append(f"homography fill skipped (untrusted: {'; '.join(chosen or hom.reasons)})")
        return None
    chosen_h, std_fn, src_all_in = chosen
    # analytic conic points that the homography of everything rejects are dropped (the fill replaces them)
    if opts.conic_check:
        check_conic_points(
            state, have, chosen_h, std_fn, pitch, opts.consistency_sigmas, "annotation", False, warnings
        )
    return _project_fill(state, world, ground_all, chosen_h, std_fn, src_all_in)


def _trusted_fill_homography(
    hom: HomographyFit,
    have: list[int],
    state: KeypointState,
    classes: Mapping[Marking, FloatArray],
    pitch: Pitch,
    fits: FitCache,
) -> tuple[FloatArray, StdFn, FloatArray] | list[str]:
    """The fill homography from the RANSAC fit ``hom`` of the points ``have``: refined on them and every annotated
    ground line and arc when that passes the gates, else the points' own fit when it is trusted and the lines and
    arcs do not contradict it.

    Returns:
        ``(h (3, 3), its prediction std, (M, 2) pitch m of the inlier points)``, or the reasons it is untrusted.
    """
    world = pitch.keypoints
    n_inl = int(hom.inliers.sum())
    inl_ll = hom.inliers & np.array([state.sources[i] == SOURCE_LINE_LINE for i in have])
    src_in, dst_in = world[have, :2][inl_ll], state.kp[have][inl_ll]
    src_all_in, dst_all_in = world[have, :2][hom.inliers], state.kp[have][hom.inliers]
    fatal = [
        r for r in hom.reasons if "reflected" in r or "determine" in r or "ratio" in r or "collinear" in r
    ]
    if fatal or n_inl < 4:
        return fatal
    # refine on the points and every annotated ground line and arc: far better determined than the points
    lines_obs, conics_obs = annotation_evidence(classes, pitch)
    ah = fits.annotation(hom.h, src_in, dst_in, lines_obs, conics_obs)
    n_classes = len(lines_obs) + len(conics_obs)
    if (
        ah is not None
        and ah.point_mean < MAX_FILL_RESIDUAL_PX
        and ah.curve_mean < MAX_FILL_RESIDUAL_PX
        and bool(np.all(orientation_signs(ah.h, src_all_in) > 0))
        and (n_inl >= 5 or n_classes >= 4)
    ):
        return ah.h, ah.std, src_all_in
    if hom.trusted and (ah is None or n_classes < 2 or ah.curve_mean < MAX_FILL_RESIDUAL_PX):
        # the points alone, unless the annotated lines and arcs contradict them
        h_pts = hom.h

        def std_fn(q: FloatArray) -> FloatArray:
            return prediction_std(h_pts, src_all_in, dst_all_in, q)

        return h_pts, std_fn, src_all_in
    reasons = list(hom.reasons)
    if ah is not None:
        reasons.append(
            f"refined on the annotation: points {ah.point_mean:.1f} px, lines/arcs {ah.curve_mean:.1f} px off"
        )
    return reasons


def _project_fill(
    state: KeypointState,
    world: FloatArray,
    ground_all: list[int],
    chosen_h: FloatArray,
    std_fn: StdFn,
    src_all_in: FloatArray,
) -> FloatArray:
    """Fill the missing ground points that the homography predicts precisely enough; returns ``chosen_h``."""
    _, w_in = apply(chosen_h, src_all_in)
    w_min = float(np.min(np.abs(w_in)))
    todo = [i for i in ground_all if not np.all(np.isfinite(state.kp[i]))]
    if not todo:
        return chosen_h
    proj, wv = apply(chosen_h, world[todo, :2])
    stds = std_fn(world[todo, :2])
    for i, p, wi, sd in zip(todo, proj, wv, stds, strict=True):
        if not (wi * np.sign(w_in[0]) > 0.2 * w_min) or not np.all(np.isfinite(p)):
            continue  # behind the camera or near the horizon
        if not sd <= MAX_FILL_STD_PX:
            continue  # too uncertain (far from everything annotated)
        state.set(i, p, 0.9 * quality_from_std(math.hypot(float(sd), CLICK_SIGMA_PX)), SOURCE_HOMOGRAPHY)
    return chosen_h
