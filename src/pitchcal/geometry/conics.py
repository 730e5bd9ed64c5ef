"""Ellipses from annotated arcs: Halir-Flusser fit, conic-line intersections and tangents from a point.

A conic is the symmetric (3, 3) matrix ``C`` with ``p^T C p = 0`` for homogeneous pixels ``p = (x, y, 1)``
(``a x² + b xy + c y² + d x + e y + f = 0`` gives ``C = [[a, b/2, d/2], [b/2, c, e/2], [d/2, e/2, f]]``).
Everything is solved analytically; complex and near-degenerate solutions are rejected, never rounded to their
real part (one of the reference implementation's failure modes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from pitchcal.geometry.lines import unique_points

FloatArray = np.ndarray

__all__ = [
    "EllipseFit",
    "FitFailure",
    "conic_from_coefficients",
    "fit_ellipse",
    "intersect_conic_line",
    "tangent_points",
    "sampson_distances",
    "SampsonArithmetic",
    "ellipse_points",
    "ConicLineRoots",
    "ellipse_from_conic",
    "ellipse_geometry",
    "circle_conic",
    "image_conic",
]

_C1_INV = np.array([[0.0, 0.0, 0.5], [0.0, -1.0, 0.0], [0.5, 0.0, 0.0]])


@dataclass(frozen=True)
class FitFailure:
    """Why no ellipse was fitted (a data problem, reported, never raised)."""

    reason: str

    def __bool__(self) -> bool:
        return False


@dataclass(frozen=True)
class EllipseFit:
    """A fitted ellipse in pixels.

    Attributes:
        conic: (3, 3) symmetric conic matrix, scaled to unit Frobenius norm, negative inside the ellipse.
        centre: (2,) px. axes: (2,) semi-axes (major, minor) px. angle: major-axis angle (rad, from +x).
        rms: RMS Sampson (first-order geometric) distance of the points to the ellipse (px).
        n: number of distinct points fitted. arc_span: angular span (rad) of the points seen from the centre.
    """

    conic: FloatArray
    centre: FloatArray
    axes: FloatArray
    angle: float
    rms: float
    n: int
    arc_span: float

    def __bool__(self) -> bool:
        return True

    def value(self, points: FloatArray) -> FloatArray:
        """(N,) ``p^T C p`` of (N, 2) points (negative inside)."""
        p = np.column_stack([np.asarray(points, dtype=np.float64).reshape(-1, 2), np.ones(len(points))])
        return np.einsum("ni,ij,nj->n", p, self.conic, p)

    def contains(self, point: FloatArray) -> bool:
        return bool(self.value(np.asarray(point).reshape(1, 2))[0] < 0)


def conic_from_coefficients(coef: FloatArray) -> FloatArray:
    """(6,) ``(a, b, c, d, e, f)`` -> (3, 3) symmetric conic matrix."""
    a, b, c, d, e, f = (float(v) for v in coef)
    return np.array([[a, b / 2, d / 2], [b / 2, c, e / 2], [d / 2, e / 2, f]])


SampsonArithmetic = Literal["einsum", "matmul"]
"""Two float orders of the one Sampson distance ``|pᵀ C p| / |∇(pᵀ C p)|``: ``"einsum"`` (the value as one
einsum, the gradient's norm: the ellipse fit's and the known-circle fit's) or ``"matmul"`` (``C p`` first, then
its products with ``p`` and twice the hypot of its first two: the annotation homography's). They agree up to
rounding; each keeps its callers' numbers bit for bit."""


def sampson_distances(conic: FloatArray, points: FloatArray, arithmetic: SampsonArithmetic = "einsum") -> FloatArray:
    """First-order geometric distances (px) of (N, 2) points (or (N, 3) homogeneous ones, w = 1) to a conic: (N,)
    for a (3, 3) conic, (B, N) for (B, 3, 3) conics (per conic the same products and sums as one at a time). The
    one Sampson distance of the ellipse fit and the homography refinement's conic term (``arithmetic``:
    :data:`SampsonArithmetic`)."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        p = np.column_stack([p.reshape(-1, 2), np.ones(len(p))])
    if arithmetic == "matmul":
        pc = p @ conic
        val = np.sum(pc * p, axis=-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.abs(val) / (2.0 * np.hypot(pc[..., 0], pc[..., 1]))
    if conic.ndim == 2:
        val = np.einsum("ni,ij,nj->n", p, conic, p)
    else:
        val = np.einsum("ni,bij,nj->bn", p, conic, p)
    grad = 2.0 * (p @ conic)[..., :2]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.abs(val) / np.linalg.norm(grad, axis=-1)


def ellipse_geometry(conic: FloatArray) -> tuple[FloatArray, FloatArray, float] | None:
    """``(centre (2,), semi-axes (2,) major first, major-axis angle rad)`` of an ellipse's conic, None when the
    conic is not a real ellipse."""
    a2 = conic[:2, :2]
    try:
        centre = np.linalg.solve(a2, -conic[:2, 2])
    except np.linalg.LinAlgError:
        return None
    f0 = float(np.array([*centre, 1.0]) @ conic @ np.array([*centre, 1.0]))
    evals, evecs = np.linalg.eigh(a2)
    if not (evals[0] * evals[1] > 0) or f0 == 0:
        return None
    sq = -f0 / evals
    if np.any(sq <= 0):
        return None
    axes = np.sqrt(sq)
    order = np.argsort(-axes)
    axes = axes[order]
    major = evecs[:, order[0]]
    return centre, axes, math.atan2(major[1], major[0])


def fit_ellipse(points: FloatArray, min_points: int = 5) -> EllipseFit | FitFailure:
    """Halir-Flusser direct least-squares ellipse fit, on normalised coordinates for conditioning.

    Args:
        points: (N, 2) pixels (order irrelevant; NaN and duplicate points are dropped).

    Returns:
        :class:`EllipseFit`, or :class:`FitFailure` with the reason (too few points, collinear points, no
        ellipse solution, degenerate conic).
    """
    p = unique_points(points)
    if len(p) < min_points:
        return FitFailure(f"{len(p)} distinct points, need {min_points}")
    mean = p.mean(axis=0)
    centred = p - mean
    s = np.linalg.svd(centred, compute_uv=False)
    if s[0] < 1e-9 or s[1] / s[0] < 1e-3:
        return FitFailure("points are collinear")
    scale = math.sqrt(2.0) / float(np.mean(np.linalg.norm(centred, axis=1)))
    q = centred * scale
    x, y = q[:, 0], q[:, 1]
    d1 = np.column_stack([x * x, x * y, y * y])
    d2 = np.column_stack([x, y, np.ones_like(x)])
    s1, s2, s3 = d1.T @ d1, d1.T @ d2, d2.T @ d2
    try:
        t = -np.linalg.solve(s3, s2.T)
    except np.linalg.LinAlgError:
        return FitFailure("singular scatter matrix")
    m = _C1_INV @ (s1 + s2 @ t)
    evals, evecs = np.linalg.eig(m)
    evecs = np.real(evecs)
    cond = 4 * evecs[0] * evecs[2] - evecs[1] ** 2
    ok = np.flatnonzero((cond > 0) & (np.abs(np.imag(evals)) < 1e-9))
    if len(ok) != 1:
        return FitFailure(f"no unique ellipse solution ({len(ok)} candidates)")
    a1 = evecs[:, ok[0]]
    coef = np.concatenate([a1, t @ a1])
    cn = conic_from_coefficients(coef)
    norm = np.array([[scale, 0.0, -scale * mean[0]], [0.0, scale, -scale * mean[1]], [0.0, 0.0, 1.0]])
    conic = norm.T @ cn @ norm
    return ellipse_from_conic(conic, p)


def ellipse_from_conic(conic: FloatArray, points: FloatArray) -> EllipseFit | FitFailure:
    """An :class:`EllipseFit` for a given conic and the (N, 2) points it was fitted to (rms, arc span)."""
    p = unique_points(points)
    conic = conic / np.linalg.norm(conic)
    geo = ellipse_geometry(conic)
    if geo is None:
        return FitFailure("degenerate conic")
    centre, axes, angle = geo
    # negative inside
    if float(np.array([*centre, 1.0]) @ conic @ np.array([*centre, 1.0])) > 0:
        conic = -conic
    if len(p) == 0:
        return FitFailure("no points")
    ang = np.sort(np.arctan2(p[:, 1] - centre[1], p[:, 0] - centre[0]))
    gaps = np.diff(np.concatenate([ang, [ang[0] + 2 * math.pi]]))
    arc_span = float(2 * math.pi - gaps.max())
    rms = float(np.sqrt(np.mean(sampson_distances(conic, p) ** 2)))
    return EllipseFit(
        conic=conic, centre=centre, axes=axes, angle=angle, rms=rms, n=len(p), arc_span=arc_span
    )


@dataclass(frozen=True)
class ConicLineRoots:
    """The real intersections of a line with a conic.

    Attributes:
        points: (2, 2) the two intersections, ordered along the line direction used.
        separation: distance between them (px).
        crossing: (2,) sine of the angle between the line and the conic's tangent at each root
            (1 = perpendicular crossing, 0 = tangent).
    """

    points: FloatArray
    separation: float
    crossing: FloatArray


def intersect_conic_line(
    conic: FloatArray, line: FloatArray, min_separation_px: float = 1.0
) -> ConicLineRoots | str:
    """Intersections of a conic with a line ``(a, b, c)``; a reason string when complex or near-tangent.

    The line is parametrised from its point nearest the conic's centre (or the origin) with a unit direction,
    and the quadratic is solved in the numerically stable form.
    """
    n = np.asarray(line, dtype=np.float64)
    nn = math.hypot(n[0], n[1])
    if nn < 1e-15 or not np.all(np.isfinite(n)):
        return "degenerate line"
    n = n / nn
    d = np.array([-n[1], n[0], 0.0])
    geo = ellipse_geometry(conic)
    ref = geo[0] if geo is not None else np.zeros(2)
    foot = ref - (float(n[:2] @ ref) + n[2]) * n[:2]
    p0 = np.array([foot[0], foot[1], 1.0])
    a = float(d @ conic @ d)
    b = 2.0 * float(d @ conic @ p0)
    c = float(p0 @ conic @ p0)
    if abs(a) < 1e-18:
        return "line parallel to an asymptote"
    disc = b * b - 4 * a * c
    if disc <= 0:
        return "line misses the conic (complex roots)"
    sq = math.sqrt(disc)
    q = -0.5 * (b + math.copysign(sq, b))
    t = np.sort(np.array([q / a, c / q if q != 0 else -b / (2 * a)]))
    sep = float(t[1] - t[0])
    if sep < min_separation_px:
        return f"line nearly tangent to the conic (roots {sep:.2f} px apart)"
    pts = foot[None, :] + t[:, None] * d[None, :2]
    ph = np.column_stack([pts, np.ones(2)])
    grad = (ph @ conic)[:, :2]
    gn = grad / np.linalg.norm(grad, axis=1, keepdims=True)
    crossing = np.abs(gn @ d[:2])  # |cos(normal, direction)| = sin(tangent, direction)
    return ConicLineRoots(points=pts, separation=sep, crossing=crossing)


def tangent_points(conic: FloatArray, point: FloatArray, min_separation_px: float = 1.0) -> FloatArray | str:
    """(2, 2) points where the tangents from an external point touch the conic (via its polar line).

    Returns a reason string when the point is inside (or on) the conic or the polar line is degenerate.
    """
    p = np.array([point[0], point[1], 1.0])
    if not np.all(np.isfinite(p)):
        return "external point is not finite"
    geo = ellipse_geometry(conic)
    if geo is None:
        return "conic is not an ellipse"
    c = np.array([*geo[0], 1.0])
    if float(p @ conic @ p) * float(c @ conic @ c) >= 0:
        return "external point is inside the ellipse"
    polar = conic @ p
    roots = intersect_conic_line(conic, polar, min_separation_px)
    if isinstance(roots, str):
        return roots
    return roots.points


def ellipse_points(fit: EllipseFit, n: int = 180) -> FloatArray:
    """(n, 2) points along the fitted ellipse (for drawing)."""
    t = np.linspace(0.0, 2 * math.pi, n)
    ca, sa = math.cos(fit.angle), math.sin(fit.angle)
    x = fit.axes[0] * np.cos(t)
    y = fit.axes[1] * np.sin(t)
    return np.column_stack([fit.centre[0] + ca * x - sa * y, fit.centre[1] + sa * x + ca * y])


def circle_conic(centre: FloatArray, radius: float) -> FloatArray:
    """(3, 3) conic of a circle in its plane (negative inside)."""
    cx, cy = float(centre[0]), float(centre[1])
    return np.array([[1.0, 0.0, -cx], [0.0, 1.0, -cy], [-cx, -cy, cx * cx + cy * cy - radius * radius]])


def image_conic(h: FloatArray, plane_conic: FloatArray) -> FloatArray | None:
    """The image of a plane conic under the homography ``h`` (plane -> image): ``H^-T C H^-1``, unit norm."""
    try:
        hi = np.linalg.inv(h)
    except np.linalg.LinAlgError:
        return None
    c = hi.T @ plane_conic @ hi
    n = np.linalg.norm(c)
    if not np.isfinite(n) or n == 0:
        return None
    return c / n
