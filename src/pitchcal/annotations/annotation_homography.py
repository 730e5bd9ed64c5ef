"""Stage 5: the ground homographies of an annotation. The line-line homography (RANSAC on the ground line-line
points) seeds the annotation homography, refined on those points, every annotated ground line (point-to-line
distances) and every arc (Sampson distances to the projected circle), robustly; with too few or collinear points
a point + line DLT seeds it. It is used only if it fits all of them (mean < 3 px) with a real camera's orientation.
Its parameter covariance gives a prediction std at any pitch point."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from pitchcal.annotations._fits import CLICK_SIGMA_PX, FitCache, line_fit
from pitchcal.annotations.conic_points import fuse
from pitchcal.annotations.corners import LineLinePoint
from pitchcal.annotations.options import DeriveOptions
from pitchcal.annotations.result import KeypointState
from pitchcal.geometry.conics import circle_conic
from pitchcal.geometry.homography import HomographyFit, apply, dlt_points_lines, orientation_signs
from pitchcal.geometry.homography_refine import (
    AnnotationHomography,
    curve_residuals,
    fit_annotation_homography,
    line_through,
)
from pitchcal.pitch import Marking, Pitch, Plane

FloatArray = np.ndarray

MAX_FILL_RESIDUAL_PX = 3.0
"""A fill homography must fit its points and the annotated lines and arcs this well (mean, px)."""


@dataclass
class GroundHomographies:
    """The homographies (pitch m -> px) of one labelling.

    Attributes:
        ll_ground: the ground line-line keypoints within one image size of the image (the homographies' points).
        line_line: the trusted RANSAC homography of those points, or None. inliers: its inlier keypoints.
        annotation: the annotation homography that passed every gate, or None.
        rejected: annotation homographies of everything that failed their gates (the outlier-class search
            starts from the first).
    """

    ll_ground: list[int]
    line_line: HomographyFit | None = None
    inliers: list[int] = field(default_factory=list)
    annotation: AnnotationHomography | None = None
    rejected: list[AnnotationHomography] = field(default_factory=list)


def ground_homographies(
    state: KeypointState,
    ll: dict[int, LineLinePoint],
    ll_ground: list[int],
    classes: Mapping[Marking, FloatArray],
    trust_labels: bool,
    opts: DeriveOptions,
    fits: FitCache,
    warnings: list[str],
) -> GroundHomographies:
    """The line-line and annotation homographies of a labelling (none when its labels are not trusted).

    With an annotation homography seeded by the line-line one, the line-line points it disowns are dropped from
    ``state`` and ``ll`` (with ``conic_check``), and with ``fuse_line_line`` the others are fused with its
    prediction.
    """
    pitch = opts.pitch
    world = pitch.keypoints
    out = GroundHomographies(ll_ground)
    if trust_labels and len(ll_ground) >= 4:
        hom_ll = fits.trusted(world[ll_ground, :2], np.array([ll[k].point for k in ll_ground]))
        if hom_ll is not None and hom_ll.trusted:
            out.line_line = hom_ll
            out.inliers = [k for k, ok in zip(ll_ground, hom_ll.inliers, strict=True) if ok]
    if not opts.joint_conics:
        return out
    if out.line_line is not None:
        _refine_line_line_homography(state, ll, out, classes, opts, fits, warnings)
    elif trust_labels:
        # too few (or collinear) intersection points: seed from points and lines together
        out.annotation = line_seeded_homography(ll, ll_ground, classes, pitch, warnings, out.rejected)
    return out


def _refine_line_line_homography(
    state: KeypointState,
    ll: dict[int, LineLinePoint],
    homs: GroundHomographies,
    classes: Mapping[Marking, FloatArray],
    opts: DeriveOptions,
    fits: FitCache,
    warnings: list[str],
) -> None:
    """The annotation homography seeded by the line-line one (``homs.line_line``), refined on its inliers, every
    annotated ground line and every arc; kept in ``homs.annotation`` when it passes the gates, else appended to
    ``homs.rejected``."""
    assert homs.line_line is not None
    world = opts.pitch.keypoints
    inl = homs.inliers
    src_in = world[inl, :2]
    lines_obs, conics_obs = annotation_evidence(classes, opts.pitch)
    ah = fits.annotation(
        homs.line_line.h, src_in, np.array([ll[k].point for k in inl]), lines_obs, conics_obs
    )
    if ah is None:
        return
    mp, _ = apply(ah.h, src_in)
    res_pts = np.linalg.norm(mp - np.array([ll[k].point for k in inl]), axis=1)
    if not (
        float(np.median(res_pts)) < MAX_FILL_RESIDUAL_PX
        and ah.curve_mean < MAX_FILL_RESIDUAL_PX
        and bool(np.all(orientation_signs(ah.h, src_in) > 0))
    ):
        homs.rejected.append(ah)
        warnings.append(
            f"annotation homography rejected (points {ah.point_mean:.1f} px, lines/arcs {ah.curve_mean:.1f} px "
            "off on average): conics fitted per arc"
        )
        return
    homs.annotation = ah
    # line-line points the annotation homography (robust to them) disowns are wrong: drop them
    for k, r in zip(inl, res_pts, strict=True):
        if opts.conic_check and r > max(3.0 * math.hypot(ll[k].std, CLICK_SIGMA_PX), 6.0):
            warnings.append(f"kp {k}: line-line point {r:.1f} px off the annotation homography, dropped")
            del ll[k]
            state.drop(k)
    if opts.fuse_line_line:
        kept = [k for k in inl if k in ll]
        if kept:
            pred_ll, _ = apply(ah.h, world[kept, :2])
            std_ll = ah.std(world[kept, :2])
            for k, p_h, s_h in zip(kept, pred_ll, std_ll, strict=True):
                fuse(state, k, float(max(ll[k].std, CLICK_SIGMA_PX)), p_h, float(s_h))


def line_seeded_homography(
    ll: Mapping[int, LineLinePoint],
    ll_ground: list[int],
    classes: Mapping[Marking, FloatArray],
    pitch: Pitch,
    warnings: list[str],
    rejected: list[AnnotationHomography] | None = None,
) -> AnnotationHomography | None:
    """An annotation homography seeded by a point + line DLT, accepted only if it fits everything annotated
    (a fitted one that fails the checks is appended to ``rejected``)."""
    lines_obs, conics_obs = annotation_evidence(classes, pitch)
    img_lines = []
    for _, pts in lines_obs:
        f = line_fit(pts)
        img_lines.append(f.line if f is not None else np.full(3, np.nan))
    keep = [i for i, ln in enumerate(img_lines) if np.all(np.isfinite(ln))]
    src = pitch.keypoints[ll_ground, :2]
    dst = np.array([ll[k].point for k in ll_ground]).reshape(-1, 2)
    n_constraints = 2 * len(src) + 2 * len(keep) + sum(min(len(p), 5) for _, p in conics_obs)
    if 2 * len(src) + 2 * len(keep) < 8 or n_constraints < 12:
        return None
    seed = dlt_points_lines(
        src, dst, np.array([lines_obs[i][0] for i in keep]), np.array([img_lines[i] for i in keep])
    )
    if seed is None or seed[1] < 1e-4:
        return None
    ah = fit_annotation_homography(seed[0], src, dst, lines_obs, conics_obs)
    if ah is None:
        return None
    # orientation and sanity at every annotated ground point, back-projected onto the pitch
    pts = np.concatenate([p for _, p in lines_obs] + [p for _, p in conics_obs])
    try:
        back, _ = apply(np.linalg.inv(ah.h), pts)
    except np.linalg.LinAlgError:
        return None
    ok = (
        (len(src) == 0 or ah.point_mean < MAX_FILL_RESIDUAL_PX)
        and ah.curve_mean < MAX_FILL_RESIDUAL_PX
        and bool(np.all(np.isfinite(back)))
        and bool(np.all(orientation_signs(ah.h, back) > 0))
        and bool(np.all((np.abs(back[:, 0]) < 80.0) & (np.abs(back[:, 1]) < 60.0)))
    )
    if not ok:
        if rejected is not None:
            rejected.append(ah)
        warnings.append(
            f"line-seeded homography rejected (points {ah.point_mean:.1f} px, lines/arcs {ah.curve_mean:.1f} px)"
        )
        return None
    return ah


def class_residuals(
    hom: FloatArray, classes: Mapping[Marking, FloatArray], pitch: Pitch
) -> dict[Marking, float]:
    """Median residual (px) of each annotated ground class (line points, arc Sampson distances) under ``hom``."""
    out: dict[Marking, float] = {}
    for m, pts in classes.items():
        one = {m: pts}
        lines_obs, conics_obs = annotation_evidence(one, pitch)
        if lines_obs or conics_obs:
            r = curve_residuals(hom, lines_obs, conics_obs)
            out[m] = float(np.median(r)) if len(r) else math.nan
    return out


def annotation_evidence(
    classes: Mapping[Marking, FloatArray], pitch: Pitch
) -> tuple[list[tuple[FloatArray, FloatArray]], list[tuple[FloatArray, FloatArray]]]:
    """(world line, image points) of the annotated ground straight classes and (world conic, points) of the arcs."""
    lines: list[tuple[FloatArray, FloatArray]] = []
    conics: list[tuple[FloatArray, FloatArray]] = []
    for m, pts in classes.items():
        if m.is_conic:
            if len(pts) >= 3:
                c = pitch.circles[m]
                conics.append((circle_conic(np.array(c.centre), c.radius), pts))
        elif pitch.marking_plane(m) is Plane.GROUND and len(pts) >= 2:
            a, b = pitch.segments[m]
            lines.append((line_through(a[:2], b[:2]), pts))
    return lines, conics
