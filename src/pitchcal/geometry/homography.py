"""Plane homographies that can be trusted: normalised DLT, seeded RANSAC, and the checks before any use.

The reference implementation projects pitch points through an unchecked ``cv2.findHomography`` and, when the
fit collapses, piles many keypoints onto one pixel. Here a homography is only used when it passes every check
of :func:`fit_trusted_homography`: enough inliers, spread in both planes, a low residual on its own inputs, a
well-determined solution (DLT null-space gap and condition number) and the orientation of a real camera.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.optimize import least_squares

from pitchcal.geometry._trf import trf_least_squares

FloatArray = np.ndarray
BoolArray = np.ndarray

__all__ = [
    "HomographyFit",
    "dlt",
    "apply",
    "orientation_signs",
    "ransac",
    "fit_trusted_homography",
    "triangle_orientation_vote",
]


def _normaliser(p: FloatArray) -> FloatArray:
    """Hartley normalisation: (3, 3) similarity moving the centroid to 0 and the mean distance to sqrt(2)."""
    c = p.mean(axis=0)
    d = float(np.mean(np.linalg.norm(p - c, axis=1)))
    s = math.sqrt(2.0) / d if d > 1e-12 else 1.0
    return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])


def _design(src: FloatArray, dst: FloatArray) -> FloatArray:
    n = len(src)
    a = np.zeros((2 * n, 9))
    x, y = src[:, 0], src[:, 1]
    u, v = dst[:, 0], dst[:, 1]
    a[0::2, 0:3] = np.column_stack([x, y, np.ones(n)])
    a[0::2, 6:9] = -u[:, None] * np.column_stack([x, y, np.ones(n)])
    a[1::2, 3:6] = np.column_stack([x, y, np.ones(n)])
    a[1::2, 6:9] = -v[:, None] * np.column_stack([x, y, np.ones(n)])
    return a


def dlt(src: FloatArray, dst: FloatArray) -> tuple[FloatArray, float] | None:
    """Normalised DLT homography ``dst ~ H src`` from (N >= 4, 2) correspondences.

    Returns:
        ``(H (3, 3), gap)`` where ``gap`` = second-smallest / largest singular value of the normalised design
        matrix (near 0 when the points do not determine a homography, e.g. all but one collinear), or None.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if len(src) < 4 or not (np.all(np.isfinite(src)) and np.all(np.isfinite(dst))):
        return None
    ts, td = _normaliser(src), _normaliser(dst)
    sn = (np.column_stack([src, np.ones(len(src))]) @ ts.T)[:, :2]
    dn = (np.column_stack([dst, np.ones(len(dst))]) @ td.T)[:, :2]
    a = _design(sn, dn)
    _, s, vt = np.linalg.svd(a)
    if len(s) < 9:  # 4 points: 8 rows, the null space is the 9th right vector
        s = np.concatenate([s, np.zeros(9 - len(s))])
    hn = vt[-1].reshape(3, 3)
    h = np.linalg.solve(td, hn @ ts)
    if not np.all(np.isfinite(h)) or np.linalg.norm(h) < 1e-300:
        return None
    h = h / np.linalg.norm(h)
    gap = float(s[7] / s[0]) if s[0] > 0 else 0.0
    return h, gap


def apply(h: FloatArray, points: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Map (N, 2) points: returns ((N, 2) mapped points, (N,) homogeneous w)."""
    p = np.column_stack([np.asarray(points, dtype=np.float64).reshape(-1, 2), np.ones(len(points))]) @ h.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return p[:, :2] / p[:, 2:3], p[:, 2]


def orientation_signs(h: FloatArray, points: FloatArray) -> FloatArray:
    """(N,) sign of the Jacobian determinant of ``h`` at (N, 2) source points: ``sign(det H / w³)``.

    For the world-to-image ground homography of a real camera above the pitch (SoccerNet frame, z down) it is
    +1 at every visible point; -1 means a reflected (non-realisable) labelling.
    """
    _, w = apply(h, points)
    return np.sign(np.linalg.det(h)) * np.sign(w) ** 3


def triangle_orientation_vote(
    world: FloatArray, image: FloatArray, min_area_m2: float = 2.0, min_area_px2: float = 20.0
) -> tuple[int, int]:
    """Count point triples whose image orientation agrees / disagrees with the world one.

    A real camera's ground mapping preserves orientation (see :func:`orientation_signs`), so each triangle of
    ground points keeps its sign; this needs no homography, only 3 points. Degenerate triangles are skipped.

    Returns:
        ``(agree, disagree)`` counts.
    """
    n = len(world)
    if n < 3:
        return 0, 0
    idx = np.array(list(itertools.combinations(range(n), 3)))
    if len(idx) > 4000:
        idx = idx[np.random.default_rng(0).choice(len(idx), 4000, replace=False)]

    def area(p: FloatArray) -> FloatArray:
        a, b, c = p[idx[:, 0]], p[idx[:, 1]], p[idx[:, 2]]
        return 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))

    aw, ai = area(np.asarray(world)), area(np.asarray(image))
    ok = (np.abs(aw) >= min_area_m2) & (np.abs(ai) >= min_area_px2)
    same = np.sign(aw[ok]) == np.sign(ai[ok])
    return int(same.sum()), int((~same).sum())


def _refine(h: FloatArray, src: FloatArray, dst: FloatArray) -> FloatArray:
    """Gauss-Newton / LM refinement of the geometric (image-side) error, h[2, 2]-free parametrisation."""
    scale = h.flat[np.argmax(np.abs(h))]
    h0 = h / scale
    k = int(np.argmax(np.abs(h0)))

    def unpack(x: FloatArray) -> FloatArray:
        return np.insert(x, k, 1.0).reshape(3, 3)

    srch = np.column_stack([src, np.ones(len(src))])

    def resid_batch(xs: FloatArray) -> FloatArray:
        # element for element the arithmetic of apply() per homography
        p = srch @ np.transpose(unparam_batch(xs, k), (0, 2, 1))
        with np.errstate(divide="ignore", invalid="ignore"):
            r = (p[..., :2] / p[..., 2:3] - dst).reshape(len(xs), -1)
        return np.where(np.isfinite(r), r, 1e3)

    def resid(x: FloatArray) -> FloatArray:
        return resid_batch(x[None, :])[0]

    def jac(x: FloatArray) -> FloatArray:
        return fd_jacobian(resid_batch, x)

    try:
        r = least_squares(resid, np.delete(h0.ravel(), k), jac=jac, method="lm", max_nfev=200)
    except (ValueError, np.linalg.LinAlgError):
        return h
    out = unpack(r.x)
    if not np.all(np.isfinite(out)):
        return h
    out = out / np.linalg.norm(out)
    return out


@lru_cache(maxsize=256)
def _ransac_samples(n: int, iterations: int, seed: int) -> FloatArray:
    """(S, 4) the minimal samples of :func:`ransac` for n points (deterministic, so computed once per n)."""
    if math.comb(n, 4) <= iterations:
        samples = np.array(list(itertools.combinations(range(n), 4)))
    else:
        rng = np.random.default_rng(seed)
        samples = np.array([rng.choice(n, 4, replace=False) for _ in range(iterations)])
    samples.flags.writeable = False
    return samples


def ransac(
    src: FloatArray,
    dst: FloatArray,
    threshold: float = 5.0,
    iterations: int = 300,
    seed: int = 0,
) -> tuple[FloatArray, BoolArray] | None:
    """Seeded RANSAC homography (deterministic); all 4-subsets are tried when there are few points.

    Returns:
        ``(H, inliers (N,) bool)`` refined on the inliers, or None when no non-degenerate sample exists.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    n = len(src)
    if n < 4:
        return None
    samples = _ransac_samples(n, iterations, seed)
    # all minimal samples at once: batched normalised DLT (S, 8, 9) and batched scoring
    ts, td = _normaliser(src), _normaliser(dst)
    sn = (np.column_stack([src, np.ones(n)]) @ ts.T)[:, :2]
    dn = (np.column_stack([dst, np.ones(n)]) @ td.T)[:, :2]
    a_all = _design(sn, dn).reshape(n, 2, 9)
    a = a_all[samples].reshape(len(samples), 8, 9)
    _, sv, vt = np.linalg.svd(a)
    hn = vt[:, -1, :].reshape(-1, 3, 3)
    good = sv[:, 7] / np.maximum(sv[:, 0], 1e-300) > 1e-6
    if not good.any():
        return None
    hn = hn[good]
    ph = np.einsum("sij,nj->sni", hn, np.column_stack([sn, np.ones(n)]))
    with np.errstate(divide="ignore", invalid="ignore"):
        m = ph[..., :2] / ph[..., 2:3]
    # residuals in pixels: undo the destination normalisation scale
    err = np.linalg.norm(m - dn[None], axis=-1) / td[0, 0]
    err[~np.isfinite(err)] = np.inf
    inl_all = err < threshold
    count = inl_all.sum(axis=1)
    cost = np.minimum(err, threshold).sum(axis=1)
    order = np.lexsort((cost, -count))
    bi = int(order[0])
    best: tuple[int, float, BoolArray] | None = (int(count[bi]), -float(cost[bi]), inl_all[bi])
    if best is None or best[0] < 4:
        return None
    inl = best[2]
    h = None
    for _ in range(3):
        res = dlt(src[inl], dst[inl])
        if res is None:
            return None
        h = _refine(res[0], src[inl], dst[inl]) if inl.sum() > 4 else res[0]
        m, _ = apply(h, src)
        err = np.linalg.norm(m - dst, axis=1)
        new = np.isfinite(err) & (err < threshold)
        if new.sum() < 4 or np.array_equal(new, inl):
            break
        inl = new
    assert h is not None
    return h, inl


@dataclass
class HomographyFit:
    """A homography with the outcome of every trust check.

    Attributes:
        h: (3, 3) source -> destination (world metres -> image pixels), unit Frobenius norm.
        inliers: (N,) bool. residuals: (N,) px. mean_residual: over the inliers (px).
        spread_src / spread_dst: smallest principal std of the inliers (m / px). gap: DLT null-space gap.
        condition: condition number of the normalised homography. orientation: fraction of inliers with the
        orientation of a real camera (1.0 = all). trusted: every check passed. reasons: the failed checks.
    """

    h: FloatArray
    inliers: BoolArray
    residuals: FloatArray
    mean_residual: float
    spread_src: float
    spread_dst: float
    gap: float
    condition: float
    orientation: float
    trusted: bool
    reasons: list[str] = field(default_factory=list)


def _minor_std(p: FloatArray) -> float:
    if len(p) < 3:
        return 0.0
    s = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    return float(s[-1] / math.sqrt(len(p)))


def fit_trusted_homography(
    src: FloatArray,
    dst: FloatArray,
    *,
    threshold: float = 5.0,
    min_inliers: int = 5,
    min_inlier_ratio: float = 0.6,
    max_mean_residual: float = 3.0,
    min_spread_src: float = 1.0,
    min_spread_dst: float = 4.0,
    min_gap: float = 1e-4,
    max_condition: float = 1e7,
    seed: int = 0,
) -> HomographyFit | None:
    """RANSAC + refinement, then every trust check (see the module docstring).

    Args:
        src: (N, 2) world ground coordinates (m). dst: (N, 2) image pixels.

    Returns:
        :class:`HomographyFit` (``trusted`` tells whether it may be used), or None when nothing could be fitted.
    """
    src = np.asarray(src, dtype=np.float64).reshape(-1, 2)
    dst = np.asarray(dst, dtype=np.float64).reshape(-1, 2)
    ok = np.all(np.isfinite(src), axis=1) & np.all(np.isfinite(dst), axis=1)
    src, dst = src[ok], dst[ok]
    if len(src) < 4:
        return None
    rs = ransac(src, dst, threshold=threshold, seed=seed)
    if rs is None:
        return None
    h, inl = rs
    m, w = apply(h, src)
    res = np.linalg.norm(m - dst, axis=1)
    res[~np.isfinite(res)] = np.inf
    reasons: list[str] = []
    n_in = int(inl.sum())
    if n_in < min_inliers:
        reasons.append(f"{n_in} inliers < {min_inliers}")
    if n_in < min_inlier_ratio * len(src):
        reasons.append(f"inlier ratio {n_in}/{len(src)} < {min_inlier_ratio}")
    mean_res = float(np.mean(res[inl])) if n_in else math.inf
    if not mean_res < max_mean_residual:
        reasons.append(f"mean residual {mean_res:.2f} px >= {max_mean_residual}")
    sp_s, sp_d = _minor_std(src[inl]), _minor_std(dst[inl])
    if sp_s < min_spread_src:
        reasons.append(f"inliers nearly collinear on the pitch (minor std {sp_s:.2f} m)")
    if sp_d < min_spread_dst:
        reasons.append(f"inliers nearly collinear in the image (minor std {sp_d:.2f} px)")
    d = dlt(src[inl], dst[inl]) if n_in >= 4 else None
    gap = d[1] if d is not None else 0.0
    if gap < min_gap:
        reasons.append(f"points do not determine a homography (gap {gap:.1e})")
    hn = _normaliser(dst[inl]) @ h @ np.linalg.inv(_normaliser(src[inl])) if n_in >= 2 else h
    sv = np.linalg.svd(hn, compute_uv=False)
    cond = float(sv[0] / sv[2]) if sv[2] > 0 else math.inf
    if not cond < max_condition:
        reasons.append(f"ill-conditioned (condition {cond:.1e})")
    signs = orientation_signs(h, src[inl])
    orient = float(np.mean(signs > 0)) if n_in else 0.0
    if orient < 1.0:
        reasons.append(f"reflected orientation at {int(np.sum(signs <= 0))} of {n_in} inliers")
    return HomographyFit(
        h=h,
        inliers=inl,
        residuals=res,
        mean_residual=mean_res,
        spread_src=sp_s,
        spread_dst=sp_d,
        gap=gap,
        condition=cond,
        orientation=orient,
        trusted=not reasons,
        reasons=reasons,
    )


def _param(h: FloatArray) -> tuple[FloatArray, int]:
    hs = h / h.flat[int(np.argmax(np.abs(h)))]
    k = int(np.argmax(np.abs(hs)))
    return np.delete(hs.ravel(), k), k


def _unparam(x: FloatArray, k: int) -> FloatArray:
    return np.insert(x, k, 1.0).reshape(3, 3)


def _jac(x: FloatArray, k: int, pts: FloatArray, eps: float = 1e-7) -> FloatArray:
    """(2N, 8) Jacobian of the mapped points with respect to the 8 free homography parameters."""
    base, _ = apply(_unparam(x, k), pts)
    cols = []
    for j in range(len(x)):
        step = eps * max(1.0, abs(x[j]))
        xp = x.copy()
        xp[j] += step
        mp, _ = apply(_unparam(xp, k), pts)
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
    x, k = _param(h)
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
        c = hi.T @ wc @ hi
        p = np.column_stack([np.asarray(pts, dtype=np.float64), np.ones(len(pts))])
        val = np.einsum("ni,ij,nj->n", p, c, p)
        grad = 2.0 * (p @ c)[:, :2]
        with np.errstate(divide="ignore", invalid="ignore"):
            out.append(np.abs(val) / np.linalg.norm(grad, axis=1))
    return np.concatenate(out) if out else np.zeros(0)


def refine_on_annotation(
    h0: FloatArray,
    src: FloatArray,
    dst: FloatArray,
    lines: list[tuple[FloatArray, FloatArray]],
    conics: list[tuple[FloatArray, FloatArray]],
    f_scale_px: float = 2.0,
) -> FloatArray:
    """Refine a homography on points, annotated line points and annotated conic points together (soft-L1).

    Lines and arcs constrain the homography where there are few intersection points (a wide view with the touch
    lines, the penalty box side and an arc), so it extrapolates far better than a fit of the points alone.
    """
    src = np.asarray(src, dtype=np.float64).reshape(-1, 2)
    dst = np.asarray(dst, dtype=np.float64).reshape(-1, 2)
    x0, k = _param(h0)

    def resid(x: FloatArray) -> FloatArray:
        h = _unparam(x, k)
        m, _ = apply(h, src)
        r = np.concatenate([(m - dst).ravel(), annotation_residuals(h, lines, conics)])
        return np.where(np.isfinite(r), r, 1e3)

    try:
        r = least_squares(resid, x0, loss="soft_l1", f_scale=f_scale_px, max_nfev=100)
    except (ValueError, np.linalg.LinAlgError):
        return h0
    out = _unparam(r.x, k)
    return out / np.linalg.norm(out) if np.all(np.isfinite(out)) else h0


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


def unparam_batch(xs: FloatArray, k: int) -> FloatArray:
    """(B, 8) free parameters -> (B, 3, 3) homographies with element ``k`` fixed to 1 (batched :func:`_unparam`)."""
    xs = np.asarray(xs, dtype=np.float64).reshape(-1, 8)
    out = np.empty((len(xs), 9))
    out[:, :k] = xs[:, :k]
    out[:, k] = 1.0
    out[:, k + 1 :] = xs[:, k:]
    return out.reshape(-1, 3, 3)


def fd_jacobian(resid_batch: Callable[[FloatArray], FloatArray], x: FloatArray) -> FloatArray:
    """(R, n) forward-difference Jacobian (see :func:`fd_residuals_jacobian`)."""
    return fd_residuals_jacobian(resid_batch, x)[1]


def fd_problem(
    resid_batch: Callable[[FloatArray], FloatArray],
) -> tuple[
    Callable[[FloatArray], FloatArray],
    Callable[[FloatArray], FloatArray],
    Callable[[FloatArray], tuple[FloatArray, FloatArray]],
]:
    """``(fun, jac, fun_jac)`` for :func:`pitchcal.geometry._trf.trf_least_squares` from one batched residual
    ``(B, n) -> (B, R)``: the residual at one ``x``, its forward-difference Jacobian, and both in one call."""

    def fun(x: FloatArray) -> FloatArray:
        return resid_batch(x[None, :])[0]

    def jac(x: FloatArray) -> FloatArray:
        return fd_jacobian(resid_batch, x)

    def fun_jac(x: FloatArray) -> tuple[FloatArray, FloatArray]:
        return fd_residuals_jacobian(resid_batch, x)

    return fun, jac, fun_jac


def fd_residuals_jacobian(
    resid_batch: Callable[[FloatArray], FloatArray], x: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """(R,) residuals and (R, n) forward-difference Jacobian of a batched residual at ``x`` (n,), as scipy's
    ``jac='2-point'``.

    The same steps as ``scipy.optimize.approx_derivative`` (``sqrt(eps) * sign(x) * max(1, |x|)``, the step
    actually represented), but the n + 1 residual vectors are computed in one batched call instead of n + 1
    Python calls: the optimiser follows the same path, several times faster.
    """
    x = np.asarray(x, dtype=np.float64)
    sign = (x >= 0).astype(float) * 2 - 1
    h = _FD_REL_STEP * sign * np.maximum(1.0, np.abs(x))
    xs = np.repeat(x[None, :], len(x) + 1, axis=0)
    idx = np.arange(len(x))
    xs[idx + 1, idx] = x + h
    dx = (x + h) - x
    f = resid_batch(xs)
    return f[0], ((f[1:] - f[0]) / dx[:, None]).T


_FD_REL_STEP = float(np.finfo(np.float64).eps) ** 0.5


def fit_annotation_homography(
    h0: FloatArray,
    src: FloatArray,
    dst: FloatArray,
    lines: list[tuple[FloatArray, FloatArray]],
    conics: list[tuple[FloatArray, FloatArray]],
    f_scale_px: float = 2.0,
    min_sigma_px: float = 1.0,
) -> AnnotationHomography | None:
    """:func:`refine_on_annotation` plus the first-order covariance of the result (for prediction stds)."""
    src = np.asarray(src, dtype=np.float64).reshape(-1, 2)
    dst = np.asarray(dst, dtype=np.float64).reshape(-1, 2)
    ev = _Evidence(lines, conics)
    x0, k = _param(h0)
    srch = np.column_stack([src, np.ones(len(src))])

    def resid_batch(xs: FloatArray) -> FloatArray:
        hs = unparam_batch(xs, k)
        p = srch @ np.transpose(hs, (0, 2, 1))
        with np.errstate(divide="ignore", invalid="ignore"):
            m = p[..., :2] / p[..., 2:3]
        r = np.concatenate([(m - dst).reshape(len(hs), -1), ev.residuals_batch(hs)], axis=1)
        return np.where(np.isfinite(r), r, 1e3)

    resid, jac, fun_jac = fd_problem(resid_batch)

    try:
        r = trf_least_squares(
            resid, jac, x0, loss="soft_l1", f_scale=f_scale_px, max_nfev=60, x_scale="jac", fun_jac=fun_jac
        )
    except (ValueError, np.linalg.LinAlgError):
        return None
    if not np.all(np.isfinite(r.x)):
        return None
    h = _unparam(r.x, k)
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


def dlt_points_lines(
    src: FloatArray, dst: FloatArray, world_lines: FloatArray, image_lines: FloatArray
) -> tuple[FloatArray, float] | None:
    """Normalised DLT from point and line correspondences together (``dst ~ H src``, ``l_src ~ Hᵀ l_dst``).

    Lines seed a homography where the intersection points alone cannot (too few, or all on one line).

    Args:
        src, dst: (N, 2) points. world_lines, image_lines: (L, 3) homogeneous lines; 2N + 2L >= 8.

    Returns:
        ``(H, gap)`` as :func:`dlt`, or None.
    """
    src = np.asarray(src, dtype=np.float64).reshape(-1, 2)
    dst = np.asarray(dst, dtype=np.float64).reshape(-1, 2)
    wl = np.asarray(world_lines, dtype=np.float64).reshape(-1, 3)
    il = np.asarray(image_lines, dtype=np.float64).reshape(-1, 3)
    if 2 * len(src) + 2 * len(wl) < 8:
        return None
    # normalising transforms from the points and the lines' feet nearest the origin of each frame
    def feet(lines: FloatArray) -> FloatArray:
        n2 = lines[:, 0] ** 2 + lines[:, 1] ** 2
        return -lines[:, :2] * (lines[:, 2] / n2)[:, None]

    ts = _normaliser(np.vstack([src, feet(wl)]) if len(wl) else src)
    td = _normaliser(np.vstack([dst, feet(il)]) if len(il) else dst)
    rows = []
    if len(src):
        sn = (np.column_stack([src, np.ones(len(src))]) @ ts.T)[:, :2]
        dn = (np.column_stack([dst, np.ones(len(dst))]) @ td.T)[:, :2]
        rows.append(_design(sn, dn))
    if len(wl):
        wn = wl @ np.linalg.inv(ts)  # l' = T^-T l, as rows
        inn = il @ np.linalg.inv(td)
        wn /= np.linalg.norm(wn, axis=1, keepdims=True)
        inn /= np.linalg.norm(inn, axis=1, keepdims=True)
        for lw, li in zip(wn, inn, strict=True):
            m = np.zeros((3, 9))
            for j in range(3):
                for r in range(3):
                    m[j, 3 * r + j] = li[r]
            cx = np.array([[0, -lw[2], lw[1]], [lw[2], 0, -lw[0]], [-lw[1], lw[0], 0]])
            rows.append(cx @ m)
    a = np.vstack(rows)
    _, s, vt = np.linalg.svd(a)
    if len(s) < 9:
        s = np.concatenate([s, np.zeros(9 - len(s))])
    hn = vt[-1].reshape(3, 3)
    h = np.linalg.solve(td, hn @ ts)
    if not np.all(np.isfinite(h)) or np.linalg.norm(h) == 0:
        return None
    return h / np.linalg.norm(h), float(s[7] / s[0]) if s[0] > 0 else 0.0
