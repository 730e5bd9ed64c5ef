"""Plane homographies that can be trusted: normalised DLT (points, and points with lines), a seeded RANSAC,
the orientation of a real camera, and the checks before any use.

The one homography estimation module of pitchcal: the annotation pipeline and the solver both estimate here (and
refine through :func:`pitchcal.geometry.homography_refine.refine_homography`, the one refinement). The reference
implementation projects pitch points through an unchecked ``cv2.findHomography`` and, when the fit collapses,
piles many keypoints onto one pixel. Here a homography is only used when it passes every check of
:func:`fit_trusted_homography`: enough inliers, spread in both planes, a low residual on its own inputs, a
well-determined solution (DLT null-space gap and condition number) and the orientation of a real camera.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from pitchcal.geometry.homography_refine import refine_points
from pitchcal.geometry.ransac import minimal_samples, ransac

FloatArray = np.ndarray
BoolArray = np.ndarray
IntArray = np.ndarray
Spread = Literal["mean", "rms"]
"""Hartley scaling of the DLT: the mean or the RMS distance to the centroid becomes sqrt(2). The DLT minimises
an algebraic error, which is not invariant to this choice: on noisy, overdetermined data the two give different
homographies (at the noise level). The annotation pipeline uses ``"mean"``, the solver ``"rms"`` (measured: the
solver on ``"mean"`` moves the oracle's --lines cameras by up to 2e-3 relative), so neither pipeline's numbers
move; a change of either is a measured-number change of its own."""
LineScale = Literal["vector", "normal"]
"""Weight of a line's two DLT equations: the normalised homogeneous line scaled to a unit vector (the annotation
pipeline's seed) or to a unit normal ``(a, b)`` (the solver's: the equations then weigh like a point's)."""

__all__ = [
    "HomographyFit",
    "apply",
    "dlt",
    "dlt_points_lines",
    "dlt_samples",
    "fit_trusted_homography",
    "orientation_sign",
    "orientation_signs",
    "ransac_homography",
    "triangle_orientation_vote",
]


def _normaliser(p: FloatArray, spread: Spread = "mean") -> FloatArray:
    """(N, 2) -> (3, 3) Hartley normalisation: the similarity moving the centroid to 0 and the mean (``spread``
    ``"mean"``) or the root-mean-square (``"rms"``) distance from it to sqrt(2)."""
    return _normalisers(p[None], spread)[0]


def _normalisers(p: FloatArray, spread: Spread) -> FloatArray:
    """(S, N, 2) -> (S, 3, 3): :func:`_normaliser` of each of S point sets at once (the same float operations,
    so the same bits as one at a time)."""
    c = p.mean(axis=1)
    if spread == "mean":
        d = np.mean(np.linalg.norm(p - c[:, None], axis=2), axis=1)
    else:
        d = np.sqrt(np.mean(np.sum((p - c[:, None]) ** 2, axis=2), axis=1))
    wide = d > 1e-12
    s = np.where(wide, math.sqrt(2.0) / np.where(wide, d, 1.0), 1.0)
    t = np.zeros((len(p), 3, 3))
    t[:, 0, 0] = t[:, 1, 1] = s
    t[:, 0, 2], t[:, 1, 2], t[:, 2, 2] = -s * c[:, 0], -s * c[:, 1], 1.0
    return t


def _design(src: FloatArray, dst: FloatArray) -> FloatArray:
    """(N, 2) correspondences -> the (2N, 9) DLT design matrix."""
    return _designs(src[None], dst[None])[0]


def _designs(src: FloatArray, dst: FloatArray) -> FloatArray:
    """(S, N, 2) correspondences -> (S, 2N, 9): :func:`_design` of each set."""
    xy1 = np.concatenate([src, np.ones(src.shape[:2] + (1,))], axis=2)
    a = np.zeros((len(src), 2 * src.shape[1], 9))
    a[:, 0::2, 0:3] = xy1
    a[:, 0::2, 6:9] = -dst[..., 0:1] * xy1
    a[:, 1::2, 3:6] = xy1
    a[:, 1::2, 6:9] = -dst[..., 1:2] * xy1
    return a


def _normalised(points: FloatArray, t: FloatArray) -> FloatArray:
    """(N, 2) points mapped by the (3, 3) similarity ``t`` (or (S, N, 2) points by (S, 3, 3) similarities)."""
    return (np.concatenate([points, np.ones(points.shape[:-1] + (1,))], axis=-1) @ np.swapaxes(t, -1, -2))[..., :2]


def _solve(a: FloatArray, ts: FloatArray, td: FloatArray) -> tuple[FloatArray, float] | None:
    """The null vector of the normalised design ``a`` (R, 9), de-normalised: ``(H unit norm, gap)`` or None."""
    h, gap, found = _solve_all(a[None], ts[None], td[None])
    return (h[0], float(gap[0])) if found[0] else None


def _solve_all(a: FloatArray, ts: FloatArray, td: FloatArray) -> tuple[FloatArray, FloatArray, BoolArray]:
    """:func:`_solve` of S designs (S, R, 9) with their (S, 3, 3) similarities -> ((S, 3, 3) H, (S,) gap,
    (S,) found); one batched SVD and solve (LAPACK runs per matrix: the same bits as one at a time)."""
    _, s, vt = np.linalg.svd(a)
    if s.shape[1] < 9:  # 8 rows: the null space is the 9th right vector
        s = np.concatenate([s, np.zeros((len(s), 9 - s.shape[1]))], axis=1)
    h = np.linalg.solve(td, vt[:, -1].reshape(-1, 3, 3) @ ts)
    found = np.zeros(len(h), dtype=bool)
    gap = np.zeros(len(h))
    for i, hi in enumerate(h):
        norm = np.linalg.norm(hi) if np.all(np.isfinite(hi)) else 0.0  # per matrix: its BLAS dot, as before
        if norm >= 1e-300:
            h[i], found[i] = hi / norm, True
            gap[i] = float(s[i, 7] / s[i, 0]) if s[i, 0] > 0 else 0.0
    return h, gap, found


def dlt(
    src: FloatArray, dst: FloatArray, min_gap: float = 0.0, spread: Spread = "mean"
) -> tuple[FloatArray, float] | None:
    """Normalised DLT homography ``dst ~ H src`` from (N >= 4, 2) correspondences.

    Returns:
        ``(H (3, 3) unit Frobenius norm, gap)`` where ``gap`` = second-smallest / largest singular value of the
        normalised design matrix (near 0 when the points do not determine a homography, e.g. all but one
        collinear), or None (too few or non-finite points, or ``gap < min_gap``). ``spread``: see :data:`Spread`.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if len(src) < 4 or not (np.all(np.isfinite(src)) and np.all(np.isfinite(dst))):
        return None
    ts, td = _normaliser(src, spread), _normaliser(dst, spread)
    out = _solve(_design(_normalised(src, ts), _normalised(dst, td)), ts, td)
    return None if out is None or out[1] < min_gap else out


def dlt_samples(
    src: FloatArray, dst: FloatArray, samples: IntArray, min_gap: float = 0.0, spread: Spread = "mean"
) -> tuple[FloatArray, BoolArray]:
    """:func:`dlt` of each (S, k) index sample of (N, 2) correspondences at once: ((S, 3, 3) H, (S,) valid),
    H where :func:`dlt` gives one (bit for bit), NaN elsewhere. For a RANSAC's minimal samples: one per
    sample took ~0.2 ms, most of it NumPy's per-call overhead."""
    src = np.asarray(src, dtype=np.float64)[samples]
    dst = np.asarray(dst, dtype=np.float64)[samples]
    finite = np.all(np.isfinite(src), axis=(1, 2)) & np.all(np.isfinite(dst), axis=(1, 2))
    src, dst = np.where(finite[:, None, None], src, 0.0), np.where(finite[:, None, None], dst, 0.0)
    ts, td = _normalisers(src, spread), _normalisers(dst, spread)
    h, gap, found = _solve_all(_designs(_normalised(src, ts), _normalised(dst, td)), ts, td)
    valid = finite & found & (gap >= min_gap) & (samples.shape[1] >= 4)
    h[~valid] = np.nan
    return h, valid


def _line_feet(lines: FloatArray) -> FloatArray:
    """(L, 3) lines -> (L, 2) the foot of the perpendicular from the origin (a point on each line)."""
    ab = lines[:, :2]
    return -lines[:, 2:3] * ab / np.sum(ab * ab, axis=1, keepdims=True)


def dlt_points_lines(
    src: FloatArray,
    dst: FloatArray,
    world_lines: FloatArray,
    image_lines: FloatArray,
    min_gap: float = 0.0,
    spread: Spread = "mean",
    line_scale: LineScale = "vector",
) -> tuple[FloatArray, float] | None:
    """Normalised DLT from point and line correspondences together (``dst ~ H src``, ``l_src ~ Hᵀ l_dst``).

    Lines seed a homography where the intersection points alone cannot (too few, or all on one line). A point
    pair gives ``dst × (H src) = 0``; a line pair gives ``l_src × (Hᵀ l_dst) = 0`` (lines map by ``H⁻ᵀ``), each
    two independent equations. The normalising similarities come from the points and the lines' feet
    (``spread``: :data:`Spread`); ``line_scale``: :data:`LineScale`.

    Args:
        src, dst: (N, 2) points. world_lines, image_lines: (L, 3) homogeneous lines ``a x + b y + c = 0``;
            2N + 2L >= 8.

    Returns:
        ``(H, gap)`` as :func:`dlt`, or None.
    """
    src = np.asarray(src, dtype=np.float64).reshape(-1, 2)
    dst = np.asarray(dst, dtype=np.float64).reshape(-1, 2)
    wl = np.asarray(world_lines, dtype=np.float64).reshape(-1, 3)
    il = np.asarray(image_lines, dtype=np.float64).reshape(-1, 3)
    if 2 * len(src) + 2 * len(wl) < 8:
        return None
    ts = _normaliser(np.vstack([src, _line_feet(wl)]) if len(wl) else src, spread)
    td = _normaliser(np.vstack([dst, _line_feet(il)]) if len(il) else dst, spread)
    rows = []
    if len(src):
        rows.append(_design(_normalised(src, ts), _normalised(dst, td)))
    if len(wl):
        wn = wl @ np.linalg.inv(ts)  # l' = T^-T l, as rows
        inn = il @ np.linalg.inv(td)
        k = slice(0, 2) if line_scale == "normal" else slice(0, 3)
        wn /= np.linalg.norm(wn[:, k], axis=1, keepdims=True)
        inn /= np.linalg.norm(inn[:, k], axis=1, keepdims=True)
        for lw, li in zip(wn, inn, strict=True):
            m = np.zeros((3, 9))  # (Hᵀ l)_j = sum_r l_r H[r, j]
            for j in range(3):
                for r in range(3):
                    m[j, 3 * r + j] = li[r]
            cx = np.array([[0, -lw[2], lw[1]], [lw[2], 0, -lw[0]], [-lw[1], lw[0], 0]])
            rows.append(cx @ m)  # rank 2; the SVD takes care of the redundant row
    out = _solve(np.vstack(rows), ts, td)
    return None if out is None or out[1] < min_gap else out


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


def orientation_sign(h: FloatArray, points: FloatArray) -> float:
    """+1 / -1 when :func:`orientation_signs` is that at all (N, 2) points, 0 when mixed.

    A real camera maps the ground (seen from above) with one fixed orientation; a mirrored label set needs the
    other one (see :func:`pitchcal.calibrate.sanity.is_reflected`).
    """
    s = orientation_signs(h, points)
    if np.all(s > 0):
        return 1.0
    if np.all(s < 0):
        return -1.0
    return 0.0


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


def _minimal_homographies(
    sn: FloatArray, dn: FloatArray, samples: np.ndarray, min_gap: float
) -> tuple[FloatArray, BoolArray]:
    """(S, 3, 3) DLTs of the 4-point samples in normalised coordinates (batched SVD) and (S,) gap >= min_gap."""
    a = _design(sn, dn).reshape(len(sn), 2, 9)[samples].reshape(len(samples), 8, 9)
    _, sv, vt = np.linalg.svd(a)
    return vt[:, -1, :].reshape(-1, 3, 3), sv[:, 7] / np.maximum(sv[:, 0], 1e-300) > min_gap


def ransac_homography(
    src: FloatArray,
    dst: FloatArray,
    threshold: float = 5.0,
    iterations: int = 300,
    seed: int = 0,
    *,
    solver: bool = False,
) -> tuple[FloatArray, BoolArray] | None:
    """Seeded RANSAC homography (deterministic); all 4-subsets are tried when there are few points.

    Two settings of the one RANSAC (:func:`pitchcal.geometry.ransac.ransac`):

    - the annotation pipeline (default): 3 refits on the inliers, each polished by
      :func:`~pitchcal.geometry.homography_refine.refine_points`;
      ``"mean"`` spread, the ``"choice"`` sample stream;
    - ``solver=True``: first the DLT of all points, the answer when it explains every point (clean data needs no
      sampling); else 2 refits, plain DLTs (the camera refinement follows); ``"rms"`` spread, the
      ``"permutation"`` stream, the ranking ``count - 1e-6 x inlier error``.

    Args:
        src, dst: (N, 2). threshold: inlier distance (dst units, px).

    Returns:
        ``(H (3, 3) unit norm, inliers (N,) bool)``, or None when no sample has 4 inliers.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    n = len(src)
    if n < 4:
        return None
    spread: Spread = "rms" if solver else "mean"

    def refit(mask: BoolArray) -> FloatArray | None:
        res = dlt(src[mask], dst[mask], min_gap=_MIN_REFIT_GAP if solver else 0.0, spread=spread)
        if res is None:
            return None
        return res[0] if solver or mask.sum() <= 4 else refine_points(res[0], src[mask], dst[mask])

    def errors(h: FloatArray) -> FloatArray:
        e = np.linalg.norm(apply(h, src)[0] - dst, axis=1)
        return np.where(np.isfinite(e), e, np.inf)

    if solver:
        h_all = refit(np.ones(n, dtype=bool))
        if h_all is not None and np.all(errors(h_all) < threshold):
            return h_all, np.ones(n, dtype=bool)
    ts, td = _normaliser(src, spread), _normaliser(dst, spread)
    sn, dn = _normalised(src, ts), _normalised(dst, td)
    snh = np.column_stack([sn, np.ones(n)])

    def sample_errors(hn: FloatArray) -> FloatArray:
        ph = np.einsum("sij,nj->sni", hn, snh)
        with np.errstate(divide="ignore", invalid="ignore"):
            m = ph[..., :2] / ph[..., 2:3]
        err = np.linalg.norm(m - dn[None], axis=-1) / td[0, 0]  # normalised units -> pixels
        return np.where(np.isfinite(err), err, np.inf)

    return ransac(
        minimal_samples(n, 4, iterations, seed, "permutation" if solver else "choice"),
        lambda samples: _minimal_homographies(sn, dn, samples, _MIN_SAMPLE_GAP),
        sample_errors,
        threshold,
        refit,
        errors,
        rounds=2 if solver else 3,
        error_weight=1e-6 if solver else None,
    )


_MIN_SAMPLE_GAP = 1e-6
"""A 4-point sample with a smaller DLT gap is (nearly) degenerate: three of its points almost collinear."""
_MIN_REFIT_GAP = 1e-10
"""The solver's refits: a smaller gap means fewer than 4 of the inliers in general position."""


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
    rs = ransac_homography(src, dst, threshold=threshold, seed=seed)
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
