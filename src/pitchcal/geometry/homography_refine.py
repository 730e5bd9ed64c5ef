"""The one homography refinement: :func:`refine_homography` fits a plane -> image homography to points, points on
known lines and points on known conics in one residual vector (:class:`RefinementTerms`), one SciPy
``least_squares`` call, and reports the result by term (:class:`HomographyRefinement`).

Every refinement of pitchcal is a setting of it:

- :func:`refine_points`: points alone, Levenberg-Marquardt (the annotation RANSAC's refits);
- :func:`fit_annotation_homography`: points, annotated line points and arc points, soft-L1, with the first-order
  covariance of the result (prediction standard deviations for the keypoints it fills in);
- :func:`fit_projected_circle`: points and the arc of one known circle, soft-L1.

The parameterisation (:func:`homography_params`: the largest element held at 1, the other 8 free) and the
forward-difference Jacobian (:func:`pitchcal.geometry.least_squares.fd_problem`) are shared by all of them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from pitchcal.geometry.conics import (
    FitFailure,
    circle_conic,
    ellipse_geometry,
    image_conic,
    sampson_distances,
)
from pitchcal.geometry.least_squares import fd_problem

FloatArray = np.ndarray
LineEvidence = tuple[FloatArray, FloatArray]
"""(world line (3,) ``a x + b y + c = 0``, image points (M, 2) px on its image)."""
ConicEvidence = tuple[FloatArray, FloatArray]
"""(world conic (3, 3), image points (M, 2) px on its image)."""

__all__ = [
    "AnnotationHomography",
    "ConicEvidence",
    "HomographyRefinement",
    "LineEvidence",
    "ProjectedCircleFit",
    "RefinementTerms",
    "curve_residuals",
    "fit_annotation_homography",
    "fit_projected_circle",
    "homography_params",
    "line_through",
    "prediction_std",
    "refine_homography",
    "refine_points",
    "transfer_residuals",
    "unparam",
    "unparam_batch",
]

UNDEFINED_RESIDUAL_PX = 1e3
"""What the solver sees for a residual that is not finite (a point mapped to infinity, a singular homography)."""


def homography_params(h: FloatArray) -> tuple[FloatArray, int]:
    """The refiners' parameterisation: ``h`` scaled so that its largest element is 1, that element's flat index
    ``k`` held fixed, the other 8 free -> ``((8,) free parameters, k)``."""
    hs = h / h.flat[int(np.argmax(np.abs(h)))]
    k = int(np.argmax(np.abs(hs)))
    return np.delete(hs.ravel(), k), k


def unparam(x: FloatArray, k: int) -> FloatArray:
    """(8,) free parameters -> (3, 3) homography with element ``k`` fixed to 1 (inverse of :func:`homography_params`)."""
    return np.insert(x, k, 1.0).reshape(3, 3)


def unparam_batch(xs: FloatArray, k: int) -> FloatArray:
    """(B, 8) free parameters -> (B, 3, 3) homographies with element ``k`` fixed to 1 (batched :func:`unparam`)."""
    xs = np.asarray(xs, dtype=np.float64).reshape(-1, 8)
    out = np.empty((len(xs), 9))
    out[:, :k] = xs[:, :k]
    out[:, k] = 1.0
    out[:, k + 1 :] = xs[:, k:]
    return out.reshape(-1, 3, 3)


def transfer_residuals(hs: FloatArray, srch: FloatArray, dst: FloatArray) -> FloatArray:
    """(B, 2N) transfer residuals ``H src - dst`` (x, y per point) of (B, 3, 3) homographies, the point term;
    element for element the arithmetic of :func:`pitchcal.geometry.homography.apply` per homography (non-finite
    where w = 0).

    Args:
        hs: (B, 3, 3). srch: (N, 3) homogeneous source points (w = 1). dst: (N, 2) target points.
    """
    p = srch @ np.transpose(hs, (0, 2, 1))
    with np.errstate(divide="ignore", invalid="ignore"):
        return (p[..., :2] / p[..., 2:3] - dst).reshape(len(hs), -1)


def line_through(a: FloatArray, b: FloatArray) -> FloatArray:
    """(3,) homogeneous line through two (2,) points."""
    return np.cross([a[0], a[1], 1.0], [b[0], b[1], 1.0])


def _inverses(hs: FloatArray) -> tuple[FloatArray, np.ndarray | None]:
    """(B, 3, 3) inverses and the (B,) mask of singular homographies (None when none is; their rows are NaN)."""
    try:
        return np.linalg.inv(hs), None
    except np.linalg.LinAlgError:
        out = np.full(hs.shape, np.nan)
        singular = np.zeros(len(hs), dtype=bool)
        for b, h in enumerate(hs):
            try:
                out[b] = np.linalg.inv(h)
            except np.linalg.LinAlgError:
                singular[b] = True
        return out, singular


class RefinementTerms:
    """What a homography is fitted to, stacked once for fast batched residuals: the residual vector is the points'
    transfer residuals (x, y per point, px), then every line point's distance to its line's image, then every
    conic point's Sampson distance to its conic's image, in the order given.

    Args:
        points: (plane (N, 2), image (N, 2)) correspondences, or None. lines, conics: :data:`LineEvidence`,
            :data:`ConicEvidence`.
        normalise_conics: scale each image conic to unit Frobenius norm before its Sampson distance, in the
            ``"einsum"`` arithmetic (the known-circle fit's); otherwise the raw image conic's, in the ``"matmul"``
            one (the annotation fit's; :data:`~pitchcal.geometry.conics.SampsonArithmetic`). The two agree up to
            rounding; each keeps its callers' numbers bit for bit.
    """

    def __init__(
        self,
        points: tuple[FloatArray, FloatArray] | None = None,
        lines: Sequence[LineEvidence] = (),
        conics: Sequence[ConicEvidence] = (),
        normalise_conics: bool = False,
    ) -> None:
        src, dst = (np.zeros((0, 2)), np.zeros((0, 2))) if points is None else points
        src = np.asarray(src, dtype=np.float64).reshape(-1, 2)
        self.dst = np.asarray(dst, dtype=np.float64).reshape(-1, 2)
        self.srch = np.column_stack([src, np.ones(len(src))])
        self.wl = np.array([wl for wl, _ in lines]).reshape(-1, 3)
        pts = [np.asarray(p, dtype=np.float64).reshape(-1, 2) for _, p in lines]
        self.lp = np.concatenate(pts) if pts else np.zeros((0, 2))
        self.lidx = np.concatenate([np.full(len(p), i) for i, p in enumerate(pts)]) if pts else np.zeros(0, int)
        self.conics = [(wc, np.column_stack([np.asarray(p, float), np.ones(len(p))])) for wc, p in conics]
        self.normalise_conics = normalise_conics

    @property
    def n_points(self) -> int:
        return len(self.srch)

    @property
    def n_line_points(self) -> int:
        return len(self.lp)

    def residuals(self, hs: FloatArray) -> FloatArray:
        """(B, R) residuals of (B, 3, 3) homographies, :data:`UNDEFINED_RESIDUAL_PX` where not finite."""
        parts = [transfer_residuals(hs, self.srch, self.dst)]
        if len(self.lp) or self.conics:
            parts.append(self.curve_residuals(hs))
        r = np.concatenate(parts, axis=1) if len(parts) > 1 else parts[0]
        return np.where(np.isfinite(r), r, UNDEFINED_RESIDUAL_PX)

    def curve_residuals(self, hs: FloatArray) -> FloatArray:
        """(B, L + M) distances (px) of the line and conic points under (B, 3, 3) homographies (inf or NaN where
        undefined: a singular homography, a line or conic mapped to infinity)."""
        hi, singular = _inverses(hs)
        out = []
        if len(self.lp):
            li = self.wl @ hi  # rows: (H^-T l)^T = l^T H^-1
            li = li / np.hypot(li[..., 0], li[..., 1])[..., None]
            g = li[:, self.lidx]
            out.append(np.abs(self.lp[:, 0] * g[..., 0] + self.lp[:, 1] * g[..., 1] + g[..., 2]))
        for wc, p in self.conics:
            c = np.transpose(hi, (0, 2, 1)) @ wc @ hi
            out.append(_unit_conic_distances(c, p) if self.normalise_conics else sampson_distances(c, p, "matmul"))
        r = np.concatenate(out, axis=1) if out else np.zeros((len(hs), 0))
        if singular is not None:
            r[singular] = np.inf
        return r


def _unit_conic_distances(c: FloatArray, p: FloatArray) -> FloatArray:
    """(B, M) Sampson distances of (M, 3) homogeneous points to (B, 3, 3) conics scaled to unit Frobenius norm
    (inf where the norm is 0 or not finite); per conic the arithmetic of
    :func:`~pitchcal.geometry.conics.image_conic`."""
    flat = c.reshape(len(c), 9)  # Frobenius norms, bit for bit np.linalg.norm of each (3, 3)
    norms = np.sqrt((flat[:, None, :] @ flat[:, :, None])[:, 0, 0])
    ok = np.isfinite(norms) & (norms != 0)
    out = np.full((len(c), len(p)), np.inf)
    if ok.any():
        out[ok] = sampson_distances(c[ok] / norms[ok, None, None], p)
    return out


def curve_residuals(
    h: FloatArray, lines: Sequence[LineEvidence] = (), conics: Sequence[ConicEvidence] = ()
) -> FloatArray:
    """(sum M,) distances (px) of annotated points to the images of known plane lines and conics under ``h``
    (the line and conic terms of :class:`RefinementTerms`; inf where undefined)."""
    r = RefinementTerms(lines=lines, conics=conics).curve_residuals(np.asarray(h, dtype=np.float64)[None])[0]
    return np.where(np.isfinite(r), r, np.inf)


@dataclass(frozen=True)
class HomographyRefinement:
    """What :func:`refine_homography` found.

    Attributes:
        h: (3, 3) the refined homography, element ``k`` = 1 (not unit norm). x: (8,) its free parameters.
        jac: (R, 8) the solver's Jacobian at ``x`` (with a robust loss, scaled by it: ``JᵀJ`` approximates the
            cost's Hessian). n_points: N. n_line_points: the line points' count. evaluate: ``x`` -> (R,)
            residuals (the solver's).
    """

    h: FloatArray
    x: FloatArray
    k: int
    jac: FloatArray
    n_points: int
    n_line_points: int
    evaluate: Callable[[FloatArray], FloatArray] = field(repr=False, compare=False)

    @property
    def finite(self) -> bool:
        return bool(np.all(np.isfinite(self.x)))

    @cached_property
    def residuals(self) -> FloatArray | None:
        """(R,) at ``x`` in the order of :class:`RefinementTerms` (px), None when ``x`` is not finite (computed
        when first asked for)."""
        return self.evaluate(self.x) if self.finite else None

    def _residuals(self) -> FloatArray:
        if self.residuals is None:
            raise ValueError("the refinement did not converge to finite parameters")
        return self.residuals

    @property
    def point_residuals(self) -> FloatArray:
        """(N, 2) the points' transfer residuals (px)."""
        return self._residuals()[: 2 * self.n_points].reshape(-1, 2)

    @property
    def curve_residuals(self) -> FloatArray:
        """(L + M,) the line points' then the conic points' distances (px)."""
        return self._residuals()[2 * self.n_points :]

    @property
    def line_residuals(self) -> FloatArray:
        """(L,) the line points' distances to their lines' images (px)."""
        return self.curve_residuals[: self.n_line_points]

    @property
    def conic_residuals(self) -> FloatArray:
        """(M,) the conic points' Sampson distances to their conics' images (px), conic after conic."""
        return self.curve_residuals[self.n_line_points :]


def refine_homography(
    h0: FloatArray,
    points: tuple[FloatArray, FloatArray] | None = None,
    lines: Sequence[LineEvidence] = (),
    conics: Sequence[ConicEvidence] = (),
    *,
    normalise_conics: bool = False,
    method: str = "trf",
    loss: str = "linear",
    f_scale: float = 1.0,
    max_nfev: int | None = None,
    x_scale: float | str | None = None,
) -> HomographyRefinement | FitFailure:
    """Refine the plane -> image homography ``h0`` on point correspondences, line points and conic points together.

    The geometric (image-side) errors of :class:`RefinementTerms` are minimised by SciPy's ``least_squares``
    (``method``, ``loss``, ``f_scale``, ``max_nfev``, ``x_scale`` passed on; None: SciPy's default) over the 8
    free parameters of :func:`homography_params`, with a batched forward-difference Jacobian.

    Args:
        h0: (3, 3) start. points: (plane (N, 2), image (N, 2)) or None. lines, conics: known plane lines and
            conics with the image points on their images. normalise_conics: see :class:`RefinementTerms`.

    Returns:
        :class:`HomographyRefinement` (check ``finite``), or :class:`~pitchcal.geometry.conics.FitFailure` with
        the solver's error message when it raised.
    """
    from scipy.optimize import least_squares  # imported here: `import pitchcal` stays light
    terms = RefinementTerms(points, lines, conics, normalise_conics)
    x0, k = homography_params(h0)
    resid, jac = fd_problem(lambda xs: terms.residuals(unparam_batch(xs, k)))
    scale = {} if x_scale is None else {"x_scale": x_scale}  # SciPy < 1.16 takes no None
    try:
        r = least_squares(resid, x0, jac=jac, method=method, loss=loss, f_scale=f_scale, max_nfev=max_nfev, **scale)
    except (ValueError, np.linalg.LinAlgError) as exc:
        return FitFailure(str(exc))
    return HomographyRefinement(
        h=unparam(r.x, k), x=r.x, k=k, jac=r.jac, n_points=terms.n_points, n_line_points=terms.n_line_points,
        evaluate=resid,
    )  # fmt: skip


def refine_points(h: FloatArray, src: FloatArray, dst: FloatArray) -> FloatArray:
    """Levenberg-Marquardt refinement of the geometric (image-side) error of ``h`` on (N, 2) correspondences
    (the DLT minimises an algebraic error). Unit norm; ``h`` on failure."""
    fit = refine_homography(h, (src, dst), method="lm", max_nfev=200)
    if isinstance(fit, FitFailure) or not fit.finite:
        return h
    return fit.h / np.linalg.norm(fit.h)


def _jac(x: FloatArray, k: int, pts: FloatArray, eps: float = 1e-7) -> FloatArray:
    """(2N, 8) Jacobian of the mapped points with respect to the 8 free homography parameters (forward steps
    ``eps max(1, |x|)``)."""
    steps = eps * np.maximum(1.0, np.abs(x))
    xs = np.repeat(x[None, :], len(x) + 1, axis=0)
    xs[np.arange(1, len(x) + 1), np.arange(len(x))] += steps
    mapped = transfer_residuals(unparam_batch(xs, k), np.column_stack([pts, np.ones(len(pts))]), np.zeros_like(pts))
    return ((mapped[1:] - mapped[0]) / steps[:, None]).T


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
    res = transfer_residuals(h[None], np.column_stack([src, np.ones(len(src))]), dst)[0]
    dof = len(res) - 8
    sigma2 = float(res @ res / dof) if dof > 0 else 0.0
    sigma2 = max(sigma2, min_sigma_px**2)
    try:
        cov = sigma2 * np.linalg.pinv(j.T @ j)
    except np.linalg.LinAlgError:
        return np.full(len(query), np.inf)
    return _std(x, k, cov, query)


def _std(x: FloatArray, k: int, cov: FloatArray, query: FloatArray) -> FloatArray:
    """(M,) larger principal std (px) of the mapped (M, 2) query points under parameter covariance ``cov``."""
    jq = _jac(x, k, np.asarray(query, dtype=np.float64).reshape(-1, 2)).reshape(-1, 2, 8)
    pc = np.einsum("nij,jk,nlk->nil", jq, cov, jq)
    return np.sqrt(np.maximum(np.linalg.eigvalsh(pc)[:, -1], 0.0))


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
        hs = self.h / self.h.flat[self.k]
        return _std(np.delete(hs.ravel(), self.k), self.k, self.cov, query)


def fit_annotation_homography(
    h0: FloatArray,
    src: FloatArray,
    dst: FloatArray,
    lines: Sequence[LineEvidence],
    conics: Sequence[ConicEvidence],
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
    fit = refine_homography(
        h0, (src, dst), lines, conics, loss="soft_l1", f_scale=f_scale_px, max_nfev=60, x_scale="jac"
    )
    if isinstance(fit, FitFailure) or fit.residuals is None:
        return None
    res = fit.residuals
    pt = fit.point_residuals
    point_mean = float(np.mean(np.linalg.norm(pt, axis=1))) if len(pt) else 0.0
    curve = np.abs(fit.curve_residuals)
    curve_mean = float(np.mean(np.minimum(curve, 50.0))) if len(curve) else 0.0
    dof = len(res) - 8
    robust = np.minimum(np.abs(res), 3 * f_scale_px)
    sigma = max(float(np.sqrt(robust @ robust / dof)) if dof > 0 else 0.0, min_sigma_px)
    try:
        cov = sigma**2 * np.linalg.pinv(fit.jac.T @ fit.jac)
    except np.linalg.LinAlgError:
        return None
    return AnnotationHomography(h=fit.h, point_mean=point_mean, curve_mean=curve_mean, sigma=sigma, cov=cov, k=fit.k)


@dataclass(frozen=True)
class ProjectedCircleFit:
    """A known circle's image, fitted jointly with plane point correspondences.

    Attributes:
        h: (3, 3) refined plane -> image homography. conic: (3, 3) image conic of the circle (negative inside).
        arc_rms: RMS Sampson distance (px) of the arc points. point_rms: RMS residual (px) of the points.
    """

    h: FloatArray
    conic: FloatArray
    arc_rms: float
    point_rms: float


def fit_projected_circle(
    h0: FloatArray,
    plane_points: FloatArray,
    image_points: FloatArray,
    centre: FloatArray,
    radius: float,
    arc: FloatArray,
    f_scale_px: float = 3.0,
) -> ProjectedCircleFit | FitFailure:
    """Refine a plane homography on point correspondences and an arc of a known circle together.

    A general ellipse has 5 free parameters, which a short, noisy arc does not determine; the arc of a known
    circle (radius, centre on the plane) under a homography that must also map the known points is far better
    constrained. Robust (soft-L1) least squares on the point residuals and the arc points' Sampson distances to
    the circle's unit-norm image conic.

    Args:
        h0: (3, 3) initial homography (plane -> image). plane_points / image_points: (N, 2) correspondences.
        centre, radius: the circle on the plane. arc: (M, 2) annotated image points of the circle.
    """
    wc = circle_conic(centre, radius)
    fit = refine_homography(
        h0, (plane_points, image_points), conics=[(wc, np.asarray(arc, dtype=np.float64))], normalise_conics=True,
        loss="soft_l1", f_scale=f_scale_px, max_nfev=200,
    )  # fmt: skip
    if isinstance(fit, FitFailure):
        return FitFailure(f"joint fit failed: {fit.reason}")
    c = image_conic(fit.h, wc)
    geo = ellipse_geometry(c) if c is not None else None
    if c is None or geo is None or fit.residuals is None:
        return FitFailure("the circle's image is not an ellipse")
    if float(np.array([*geo[0], 1.0]) @ c @ np.array([*geo[0], 1.0])) > 0:
        c = -c
    return ProjectedCircleFit(
        h=fit.h / np.linalg.norm(fit.h),
        conic=c,
        arc_rms=float(np.sqrt(np.mean(fit.curve_residuals**2))),
        point_rms=float(np.sqrt(np.mean(np.sum(fit.point_residuals**2, axis=1)))),
    )
