"""Straight lines in homogeneous form: total-least-squares fits, intersections and the two-step refinement.

A line is ``l = (a, b, c)`` with ``a² + b² = 1`` and ``a x + b y + c = 0``, so vertical lines need no special
case (the reference's ``y = kx + b`` fits break on them) and ``l · (x, y, 1)`` is the signed distance in pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

FloatArray = np.ndarray

__all__ = [
    "LineFit",
    "fit_line",
    "intersect",
    "intersection_angle",
    "intersection_std",
    "refined_intersection",
    "project_onto_line",
    "segment_extremities",
    "signed_distance",
    "unique_points",
]

DUPLICATE_TOL_PX = 1e-6


@dataclass(frozen=True)
class LineFit:
    """A fitted line and how well it fits.

    Attributes:
        line: (3,) ``(a, b, c)``, ``a² + b² = 1``.
        centroid: (2,) mean of the points.
        direction: (2,) unit vector along the line.
        rms: RMS orthogonal distance of the points (px).
        n: number of distinct points.
        extent: spread of the points along the line (px).
        t2: sum of the squared coordinates of the points along the line from the centroid (px², for the fit's
            uncertainty).
    """

    line: FloatArray
    centroid: FloatArray
    direction: FloatArray
    rms: float
    n: int
    extent: float
    t2: float = 0.0

    def offset_std(self, point: FloatArray, sigma: float) -> float:
        """Std (px) of the fitted line's perpendicular position at ``point`` for click noise ``sigma``."""
        t = float((np.asarray(point, dtype=np.float64) - self.centroid) @ self.direction)
        return sigma * math.sqrt(1.0 / self.n + t * t / max(self.t2, 1e-12))


def unique_points(points: FloatArray, tol: float = DUPLICATE_TOL_PX) -> FloatArray:
    """(N, 2) -> (M, 2): finite points with (near-)duplicates removed, first occurrence kept, order kept."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 2:
        return p
    d = np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)
    close = d <= tol
    np.fill_diagonal(close, False)
    if not close.any():  # the usual case: no duplicates, nothing to remove
        return p
    keep = np.ones(len(p), dtype=bool)
    for i in range(len(p)):
        if keep[i]:
            dup = d[i] <= tol
            dup[: i + 1] = False
            keep &= ~dup
    return p[keep]


def fit_line(points: FloatArray) -> LineFit | None:
    """Total-least-squares line through (N, 2) points (N >= 2 distinct); None when degenerate.

    The normal is the smallest right singular vector of the centred points, so the fit is invariant to rotation
    and exact for vertical lines.
    """
    p = unique_points(points)
    if len(p) < 2:
        return None
    centroid = p.mean(axis=0)
    centred = p - centroid
    _, s, vt = np.linalg.svd(centred, full_matrices=False)
    if s[0] < 1e-9:
        return None
    direction = vt[0]
    normal = np.array([-direction[1], direction[0]])
    c = -float(normal @ centroid)
    line = np.array([normal[0], normal[1], c])
    dist = centred @ normal
    t = centred @ direction
    return LineFit(
        line=line,
        centroid=centroid,
        direction=direction,
        rms=float(np.sqrt(np.mean(dist**2))),
        n=len(p),
        extent=float(t.max() - t.min()),
        t2=float(t @ t),
    )


def signed_distance(line: FloatArray, points: FloatArray) -> FloatArray:
    """(N,) signed distances (px) of (N, 2) points to a normalised line."""
    p = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    return p @ line[:2] + line[2]


def intersection_angle(l1: FloatArray, l2: FloatArray) -> float:
    """Acute angle (rad) between two lines."""
    s = abs(float(l1[0] * l2[1] - l1[1] * l2[0]))
    c = abs(float(l1[0] * l2[0] + l1[1] * l2[1]))
    return math.atan2(s, c)


def intersect(l1: FloatArray, l2: FloatArray, min_angle: float = math.radians(0.5)) -> FloatArray | None:
    """(2,) intersection of two lines, or None when they are (near-)parallel (angle below ``min_angle``)."""
    if intersection_angle(l1, l2) < min_angle:
        return None
    x = np.cross(l1, l2)
    if abs(x[2]) < 1e-15:
        return None
    return x[:2] / x[2]


def refined_intersection(
    p1: FloatArray,
    p2: FloatArray,
    n_near: int = 2,
    min_angle: float = math.radians(0.5),
    fits: tuple[LineFit | None, LineFit | None] | None = None,
) -> tuple[FloatArray, LineFit, LineFit] | None:
    """The two-step intersection of two annotated polylines.

    Step 1 fits each line on all its points and intersects them. Step 2 refits each line on its ``n_near``
    points nearest that coarse intersection (markings are slightly curved by lens distortion and clicks drift,
    so the local fit is the better model of the corner) and intersects again; if step 2 is degenerate the
    coarse result is kept.

    Args:
        p1, p2: (N, 2) annotated points of the two classes (N >= 2 distinct).

        fits: the full fits of p1 and p2 when already known (saves refitting).

    Returns:
        ``(point (2,), fit1, fit2)`` with the fits actually used, or None (degenerate or parallel lines).
    """
    f1, f2 = fits if fits is not None else (fit_line(p1), fit_line(p2))
    if f1 is None or f2 is None:
        return None
    x0 = intersect(f1.line, f2.line, min_angle)
    if x0 is None:
        return None
    local: list[LineFit] = []
    for p, f in ((p1, f1), (p2, f2)):
        q = unique_points(p)
        if len(q) > n_near:
            d = np.linalg.norm(q - x0, axis=1)
            near = fit_line(q[np.argsort(d)[:n_near]])
            # keep the local fit only when it is not much shorter than the click noise would allow
            local.append(near if near is not None and near.extent > 5.0 else f)
        else:
            local.append(f)
    x1 = intersect(local[0].line, local[1].line, min_angle)
    if x1 is None:
        return x0, f1, f2
    return x1, local[0], local[1]


def intersection_std(f1: LineFit, f2: LineFit, point: FloatArray, sigma: float = 1.0) -> float:
    """Std (px, the larger principal axis) of the intersection of two fitted lines for click noise ``sigma``.

    Each line's perpendicular error at the point (from its fit) moves the intersection by ``N⁻¹ e`` with ``N`` the
    stacked normals: large for near-parallel lines and for corners far beyond the clicked segments.
    """
    s1 = f1.offset_std(point, max(sigma, f1.rms * math.sqrt(f1.n / max(f1.n - 2, 1))))
    s2 = f2.offset_std(point, max(sigma, f2.rms * math.sqrt(f2.n / max(f2.n - 2, 1))))
    n = np.array([f1.line[:2], f2.line[:2]])
    try:
        ni = np.linalg.inv(n)
    except np.linalg.LinAlgError:
        return math.inf
    cov = ni @ np.diag([s1 * s1, s2 * s2]) @ ni.T
    return float(math.sqrt(max(np.linalg.eigvalsh(cov)[-1], 0.0)))


def project_onto_line(fit: LineFit, points: FloatArray) -> FloatArray:
    """(N,) coordinates of (N, 2) points along the fitted line (from its centroid, px)."""
    return (np.asarray(points, dtype=np.float64).reshape(-1, 2) - fit.centroid) @ fit.direction


def segment_extremities(fit: LineFit, points: FloatArray) -> FloatArray:
    """(2, 2): the points projected on the fitted line, the two extreme ones (orderless segment ends)."""
    t = project_onto_line(fit, points)
    return np.stack([fit.centroid + t.min() * fit.direction, fit.centroid + t.max() * fit.direction])
