"""Homographies refined on everything an annotation holds: points, line points and arc points, with the
first-order covariance of the result (prediction standard deviations for the keypoints it fills in).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from pitchcal.geometry.conics import sampson_distances
from pitchcal.geometry.homography import apply, homography_params, transfer_residuals, unparam, unparam_batch
from pitchcal.geometry.least_squares import fd_problem

FloatArray = np.ndarray

__all__ = [
    "AnnotationHomography",
    "annotation_residuals",
    "fit_annotation_homography",
    "line_through",
    "prediction_std",
]


def _jac(x: FloatArray, k: int, pts: FloatArray, eps: float = 1e-7) -> FloatArray:
    """(2N, 8) Jacobian of the mapped points with respect to the 8 free homography parameters."""
    base, _ = apply(unparam(x, k), pts)
    cols = []
    for j in range(len(x)):
        step = eps * max(1.0, abs(x[j]))
        xp = x.copy()
        xp[j] += step
        mp, _ = apply(unparam(xp, k), pts)
        cols.append(((mp - base) / step).ravel())
    return np.column_stack(cols)


def prediction_std(
    h: FloatArray, src: FloatArray, dst: FloatArray, query: FloatArray, min_sigma_px: float = 1.0
) -> FloatArray:
    """(M,) standard deviation (px, the larger principal axis) of the homography's prediction at query points.

    First-order propagation of the fit's uncertainty: ``Σ = σ² (JᵀJ)⁻¹`` over the 8 free parameters, ``σ`` the
    residual standard error of the (N, 2) correspondences (at least ``min_sigma_px``: clicks are not exact);
    large where the points extrapolate (a homography of a small region, far from it).
    """
    src = np.asarray(src, dtype=np.float64).reshape(-1, 2)
    dst = np.asarray(dst, dtype=np.float64).reshape(-1, 2)
    x, k = homography_params(h)
    j = _jac(x, k, src)
    m, _ = apply(h, src)
    res = (m - dst).ravel()
    dof = len(res) - 8
    sigma2 = float(res @ res / dof) if dof > 0 else 0.0
    sigma2 = max(sigma2, min_sigma_px**2)
    try:
        cov = sigma2 * np.linalg.pinv(j.T @ j)
    except np.linalg.LinAlgError:
        return np.full(len(query), np.inf)
    jq = _jac(x, k, np.asarray(query, dtype=np.float64).reshape(-1, 2)).reshape(-1, 2, 8)
    pc = np.einsum("nij,jk,nlk->nil", jq, cov, jq)
    ev = np.linalg.eigvalsh(pc)
    return np.sqrt(np.maximum(ev[:, -1], 0.0))


def line_through(a: FloatArray, b: FloatArray) -> FloatArray:
    """(3,) homogeneous line through two (2,) points."""
    return np.cross([a[0], a[1], 1.0], [b[0], b[1], 1.0])


def annotation_residuals(
    h: FloatArray,
    lines: list[tuple[FloatArray, FloatArray]],
    conics: list[tuple[FloatArray, FloatArray]],
) -> FloatArray:
    """Distances (px) of annotated image points to the images of known plane lines and conics under ``h``.

    Args:
        h: (3, 3) plane -> image. lines: (world line (3,), image points (N, 2)) pairs. conics: (world conic
            (3, 3), image points (M, 2)) pairs.

    Returns:
        (sum N + sum M,) point-to-line distances and Sampson distances, px (inf when ``h`` is singular).
    """
    try:
        hi = np.linalg.inv(h)
    except np.linalg.LinAlgError:
        n = sum(len(p) for _, p in lines) + sum(len(p) for _, p in conics)
        return np.full(n, np.inf)
    out = []
    for wl, pts in lines:
        li = hi.T @ wl
        nn = math.hypot(li[0], li[1])
        p = np.asarray(pts, dtype=np.float64)
        out.append(np.abs(p @ li[:2] + li[2]) / nn if nn > 0 else np.full(len(p), np.inf))
    for wc, pts in conics:
        out.append(sampson_distances(hi.T @ wc @ hi, pts))
    return np.concatenate(out) if out else np.zeros(0)


@dataclass
class AnnotationHomography:
    """A homography refined on points, lines and arcs, with the covariance of its 8 free parameters.

    Attributes:
        h: (3, 3). point_mean / curve_mean: mean residual (px) of the points / of the line and arc points.
        sigma: residual standard error (px, at least the click floor). cov: (8, 8). k: the fixed element.
    """

    h: FloatArray
    point_mean: float
    curve_mean: float
    sigma: float
    cov: FloatArray
    k: int

    def std(self, query: FloatArray) -> FloatArray:
        """(M,) prediction std (px, larger principal axis) at (M, 2) plane points."""
        x, _ = _param_fixed(self.h, self.k)
        jq = _jac(x, self.k, np.asarray(query, dtype=np.float64).reshape(-1, 2)).reshape(-1, 2, 8)
        pc = np.einsum("nij,jk,nlk->nil", jq, self.cov, jq)
        return np.sqrt(np.maximum(np.linalg.eigvalsh(pc)[:, -1], 0.0))


def _param_fixed(h: FloatArray, k: int) -> tuple[FloatArray, int]:
    hs = h / h.flat[k]
    return np.delete(hs.ravel(), k), k


class _Evidence:
    """Annotated lines and conics stacked once, for fast residuals in the refinement loop."""

    def __init__(self, lines: list[tuple[FloatArray, FloatArray]], conics: list[tuple[FloatArray, FloatArray]]):
        self.wl = np.array([wl for wl, _ in lines]).reshape(-1, 3)
        pts = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for _, p in lines]
        self.lp = np.concatenate(pts) if pts else np.zeros((0, 2))
        self.lidx = np.concatenate([np.full(len(p), i) for i, p in enumerate(pts)]) if pts else np.zeros(0, int)
        self.conics = [(wc, np.column_stack([np.asarray(p, float), np.ones(len(p))])) for wc, p in conics]

    def residuals(self, h: FloatArray) -> FloatArray:
        try:
            hi = np.linalg.inv(h)
        except np.linalg.LinAlgError:
            return np.full(len(self.lp) + sum(len(p) for _, p in self.conics), np.inf)
        out = []
        if len(self.lp):
            li = self.wl @ hi  # rows: (H^-T l)^T = l^T H^-1
            li = li / np.hypot(li[:, 0], li[:, 1])[:, None]
            g = li[self.lidx]
            out.append(np.abs(self.lp[:, 0] * g[:, 0] + self.lp[:, 1] * g[:, 1] + g[:, 2]))
        for wc, p in self.conics:
            c = hi.T @ wc @ hi
            pc = p @ c
            val = np.sum(pc * p, axis=1)
            with np.errstate(divide="ignore", invalid="ignore"):
                out.append(np.abs(val) / (2.0 * np.hypot(pc[:, 0], pc[:, 1])))
        return np.concatenate(out) if out else np.zeros(0)

    def residuals_batch(self, hs: FloatArray) -> FloatArray:
        """(B, R) :meth:`residuals` of (B, 3, 3) homographies at once (falls back per item when one is singular)."""
        try:
            hi = np.linalg.inv(hs)
        except np.linalg.LinAlgError:
            return np.stack([self.residuals(h) for h in hs])
        out = []
        if len(self.lp):
            li = self.wl @ hi
            li = li / np.hypot(li[..., 0], li[..., 1])[..., None]
            g = li[:, self.lidx]
            out.append(np.abs(self.lp[:, 0] * g[..., 0] + self.lp[:, 1] * g[..., 1] + g[..., 2]))
        for wc, p in self.conics:
            c = np.transpose(hi, (0, 2, 1)) @ wc @ hi
            pc = p @ c
            val = np.sum(pc * p, axis=2)
            with np.errstate(divide="ignore", invalid="ignore"):
                out.append(np.abs(val) / (2.0 * np.hypot(pc[..., 0], pc[..., 1])))
        return np.concatenate(out, axis=1) if out else np.zeros((len(hs), 0))


def fit_annotation_homography(
    h0: FloatArray,
    src: FloatArray,
    dst: FloatArray,
    lines: list[tuple[FloatArray, FloatArray]],
    conics: list[tuple[FloatArray, FloatArray]],
    f_scale_px: float = 2.0,
    min_sigma_px: float = 1.0,
) -> AnnotationHomography | None:
    """Refine a homography on points, annotated line points and annotated conic points together (soft-L1), with
    the first-order covariance of the result (for prediction stds).

    Lines and arcs constrain the homography where there are few intersection points (a wide view with the touch
    lines, the penalty box side and an arc), so it extrapolates far better than a fit of the points alone.

    Args:
        h0: (3, 3) start. src, dst: (N, 2) points. lines: (world line (3,), image points (M, 2)) pairs. conics:
            (world conic (3, 3), image points (M, 2)) pairs.
    """
    src = np.asarray(src, dtype=np.float64).reshape(-1, 2)
    dst = np.asarray(dst, dtype=np.float64).reshape(-1, 2)
    ev = _Evidence(lines, conics)
    x0, k = homography_params(h0)
    srch = np.column_stack([src, np.ones(len(src))])

    def resid_batch(xs: FloatArray) -> FloatArray:
        hs = unparam_batch(xs, k)
        r = np.concatenate([transfer_residuals(hs, srch, dst), ev.residuals_batch(hs)], axis=1)
        return np.where(np.isfinite(r), r, 1e3)

    resid, jac = fd_problem(resid_batch)

    try:
        r = least_squares(
            resid, x0, jac=jac, method="trf", tr_solver="exact", loss="soft_l1", f_scale=f_scale_px, max_nfev=60,
            x_scale="jac",
        )  # fmt: skip
    except (ValueError, np.linalg.LinAlgError):
        return None
    if not np.all(np.isfinite(r.x)):
        return None
    h = unparam(r.x, k)
    res = resid(r.x)
    n_pt = 2 * len(src)
    pt = res[:n_pt].reshape(-1, 2)
    point_mean = float(np.mean(np.linalg.norm(pt, axis=1))) if len(pt) else 0.0
    curve = np.abs(res[n_pt:])
    curve_mean = float(np.mean(np.minimum(curve, 50.0))) if len(curve) else 0.0
    dof = len(res) - 8
    robust = np.minimum(np.abs(res), 3 * f_scale_px)
    sigma = max(float(np.sqrt(robust @ robust / dof)) if dof > 0 else 0.0, min_sigma_px)
    j = r.jac
    try:
        cov = sigma**2 * np.linalg.pinv(j.T @ j)
    except np.linalg.LinAlgError:
        return None
    return AnnotationHomography(h=h, point_mean=point_mean, curve_mean=curve_mean, sigma=sigma, cov=cov, k=k)
