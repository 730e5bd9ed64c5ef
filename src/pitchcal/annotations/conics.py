"""The ellipses of the annotated circles: free Halir-Flusser fits of each arc, or the image of the known circle
through a trusted ground homography (alone, or fitted jointly with the line-line points)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from pitchcal.annotations._fits import line_fit
from pitchcal.annotations.corners import LineLinePoint
from pitchcal.geometry.conics import (
    ConicLineRoots,
    EllipseFit,
    FitFailure,
    circle_conic,
    ellipse_from_conic,
    fit_ellipse,
    image_conic,
    intersect_conic_line,
)
from pitchcal.geometry.homography_refine import fit_projected_circle
from pitchcal.geometry.lines import LineFit
from pitchcal.pitch import CONIC_MARKINGS, Marking, Pitch

FloatArray = np.ndarray

MAX_ELLIPSE_RMS_PX = 4.0
"""An ellipse (free or joint) whose arc points lie farther off it than this (rms, px) is not used."""


def _annotated_arcs(classes: Mapping[Marking, FloatArray]) -> list[tuple[Marking, FloatArray]]:
    """The circle classes annotated with at least 3 points (which parametrise the visible arc), by name."""
    out = []
    for m in sorted(CONIC_MARKINGS, key=lambda c: c.value):
        arc = classes.get(m)
        if arc is not None and len(arc) >= 3:
            out.append((m, arc))
    return out


def fit_conics(
    classes: Mapping[Marking, FloatArray], w: int, h: int, warnings: list[str]
) -> dict[Marking, EllipseFit]:
    """The free Halir-Flusser ellipse of every annotated arc that is plausible for a ``w`` x ``h`` view and fits
    its points within :data:`MAX_ELLIPSE_RMS_PX` (the others get a warning)."""
    out: dict[Marking, EllipseFit] = {}
    for m in sorted(CONIC_MARKINGS, key=lambda c: c.value):
        p = classes.get(m)
        if p is None:
            continue
        fit = fit_ellipse(p)
        if isinstance(fit, FitFailure):
            warnings.append(f"{m.value}: no ellipse ({fit.reason})")
            continue
        size = max(w, h)
        if fit.axes[0] > 20 * size or np.linalg.norm(fit.centre - [w / 2, h / 2]) > 20 * size:
            warnings.append(
                f"{m.value}: ellipse absurd for the view (semi-axes {fit.axes.round(0).tolist()} px)"
            )
            continue
        if fit.rms > MAX_ELLIPSE_RMS_PX:
            warnings.append(f"{m.value}: ellipse fits its points poorly (rms {fit.rms:.1f} px)")
            continue
        out[m] = fit
    return out


def circle_images(
    h: FloatArray, classes: Mapping[Marking, FloatArray], pitch: Pitch
) -> dict[Marking, EllipseFit]:
    """The ellipses a trusted ground homography ``h`` (pitch metres -> px) makes of the known circles, for every
    circle class annotated with at least 3 points (its points parametrise the visible arc)."""
    out: dict[Marking, EllipseFit] = {}
    for m, arc in _annotated_arcs(classes):
        c = pitch.circles[m]
        ic = image_conic(h, circle_conic(np.array(c.centre), c.radius))
        ef = ellipse_from_conic(ic, arc) if ic is not None else FitFailure("singular homography")
        if isinstance(ef, EllipseFit):
            out[m] = ef
    return out


def joint_circle_images(
    h0: FloatArray,
    inliers: list[int],
    ll: Mapping[int, LineLinePoint],
    classes: Mapping[Marking, FloatArray],
    pitch: Pitch,
    warnings: list[str],
) -> dict[Marking, EllipseFit]:
    """Each annotated circle's image fitted jointly with the line-line points ``inliers`` of the homography ``h0``
    (used when no annotation homography passed its gates); a fit whose arc or points disagree is not used."""
    out: dict[Marking, EllipseFit] = {}
    world = pitch.keypoints
    for m, arc in _annotated_arcs(classes):
        circle = pitch.circles[m]
        jf = fit_projected_circle(
            h0, world[inliers, :2], np.array([ll[k].point for k in inliers]), np.array(circle.centre),
            circle.radius, arc,
        )  # fmt: skip
        if isinstance(jf, FitFailure):
            warnings.append(f"{m.value}: {jf.reason}")
            continue
        if jf.arc_rms > MAX_ELLIPSE_RMS_PX or jf.point_rms > MAX_ELLIPSE_RMS_PX:
            warnings.append(
                f"{m.value}: arc and line-line points disagree (arc rms {jf.arc_rms:.1f} px, points rms "
                f"{jf.point_rms:.1f} px); free ellipse kept"
            )
            continue
        ef = ellipse_from_conic(jf.conic, arc)
        if isinstance(ef, EllipseFit):
            out[m] = ef
    return out


def line_conic_roots(
    ellipse: EllipseFit | None, line_points: FloatArray | None
) -> tuple[LineFit, ConicLineRoots | str] | None:
    """The full TLS fit of a straight class and its two unordered intersections with a fitted conic.

    Returns None when the conic or the line is missing or degenerate, ``(fit, reason)`` when the roots are
    complex or near-tangent. Shared by the left/right remap test and the line-conic points.
    """
    if ellipse is None or line_points is None or len(line_points) < 2:
        return None
    fit = line_fit(line_points)
    if fit is None:
        return None
    return fit, intersect_conic_line(ellipse.conic, fit.line)
