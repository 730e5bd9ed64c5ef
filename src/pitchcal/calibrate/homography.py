"""Ground-plane homographies for the solver: a normalised DLT and a seeded, vectorised RANSAC.

OpenCV's RANSAC is not seedable from Python; this one is, so calibration is deterministic.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

FloatArray = np.ndarray


def _normaliser(pts: FloatArray) -> FloatArray:
    """(N, 2) -> (3, 3) similarity taking the points to zero mean and RMS distance sqrt(2) (Hartley)."""
    c = pts.mean(axis=0)
    d = np.sqrt(np.mean(np.sum((pts - c) ** 2, axis=1)))
    s = np.sqrt(2.0) / d if d > 1e-12 else 1.0
    return np.array([[s, 0.0, -s * c[0]], [0.0, s, -s * c[1]], [0.0, 0.0, 1.0]])


def _dlt_rows(src: FloatArray, dst: FloatArray) -> FloatArray:
    """(..., N, 2) normalised src/dst -> (..., 2N, 9) DLT design matrices."""
    x, y = src[..., 0], src[..., 1]
    u, v = dst[..., 0], dst[..., 1]
    one, zero = np.ones_like(x), np.zeros_like(x)
    r1 = np.stack([-x, -y, -one, zero, zero, zero, u * x, u * y, u], axis=-1)
    r2 = np.stack([zero, zero, zero, -x, -y, -one, v * x, v * y, v], axis=-1)
    return np.concatenate([r1, r2], axis=-2)


def find_homography_dlt(src: FloatArray, dst: FloatArray) -> FloatArray | None:
    """``dst_H_src`` from >= 4 correspondences by the normalised DLT, or None when degenerate.

    Args:
        src: (N, 2) source points (e.g. pitch metres). dst: (N, 2) destination points (e.g. pixels).

    Returns:
        (3, 3) homography with H[2, 2] = 1 (or unit norm when H[2, 2] is ~0), or None.

    >>> h = np.array([[2.0, 0.1, 5.0], [0.0, 1.5, -3.0], [0.001, 0.0, 1.0]])
    >>> s = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [0.5, 0.2]])
    >>> d = apply_homography(h, s)
    >>> bool(np.allclose(find_homography_dlt(s, d), h))
    True
    """
    if len(src) < 4:
        return None
    ts, td = _normaliser(src), _normaliser(dst)
    sn = apply_homography(ts, src)
    dn = apply_homography(td, dst)
    a = _dlt_rows(sn, dn)
    _, sv, vt = np.linalg.svd(a)
    if len(sv) >= 8 and sv[7] < 1e-10 * max(sv[0], 1e-30):
        return None  # rank-deficient: fewer than 4 points in general position
    hn = vt[-1].reshape(3, 3)
    h = np.linalg.solve(td, hn @ ts)
    return _normalised(h)


def _normalised(h: FloatArray) -> FloatArray:
    return h / h[2, 2] if abs(h[2, 2]) > 1e-12 else h / np.linalg.norm(h)


def apply_homography(h: FloatArray, pts: FloatArray) -> FloatArray:
    """(3, 3) H, (N, 2) points -> (N, 2) mapped points (inf/NaN for points mapped to infinity)."""
    p = np.column_stack([pts, np.ones(len(pts))]) @ h.T
    with np.errstate(divide="ignore", invalid="ignore"):
        return p[:, :2] / p[:, 2:3]


def find_homography_ransac(
    src: FloatArray,
    dst: FloatArray,
    threshold_px: float,
    iterations: int,
    rng: np.random.Generator,
) -> tuple[FloatArray, np.ndarray] | None:
    """Robust ``dst_H_src``: best 4-point sample by inlier count, then a DLT refit on its inliers.

    All 4-subsets are tried when there are at most ``iterations`` of them, otherwise ``iterations`` random
    ones drawn from ``rng`` (seeded by the caller), so the result is deterministic.

    Args:
        src: (N, 2). dst: (N, 2) pixels. threshold_px: inlier distance in dst units.

    Returns:
        ``(H (3, 3), inliers (N,) bool)`` or None when no sample gives a homography.
    """
    n = len(src)
    if n < 4:
        return None
    h_all = find_homography_dlt(src, dst)  # clean data: every point an inlier, no sampling needed
    if h_all is not None:
        e = np.nan_to_num(np.linalg.norm(apply_homography(h_all, src) - dst, axis=1), nan=np.inf)
        if np.all(e < threshold_px):
            return h_all, np.ones(n, dtype=bool)
    ts, td = _normaliser(src), _normaliser(dst)
    sn, dn = apply_homography(ts, src), apply_homography(td, dst)
    all_subsets = list(combinations(range(n), 4)) if n <= 12 else []
    if all_subsets and len(all_subsets) <= iterations:
        samples = np.array(all_subsets)
    else:
        samples = np.argsort(rng.random((iterations, n)), axis=1)[:, :4]
    a = _dlt_rows(sn[samples], dn[samples])  # (S, 8, 9)
    _, sv, vt = np.linalg.svd(a)
    ok = sv[:, 7] > 1e-8 * sv[:, 0]
    hn = vt[:, -1].reshape(-1, 3, 3)
    # residuals in normalised dst units, converted to pixels by the normaliser scale
    ph = np.einsum("sij,nj->sni", hn, np.column_stack([sn, np.ones(n)]))
    with np.errstate(divide="ignore", invalid="ignore"):
        proj = ph[..., :2] / ph[..., 2:3]
    err = np.linalg.norm(proj - dn[None], axis=-1) / td[0, 0]
    err[~np.isfinite(err)] = np.inf
    inl = (err < threshold_px) & ok[:, None]
    counts = inl.sum(axis=1)
    if counts.max(initial=0) < 4:
        return None
    best = int(np.argmax(counts - 1e-6 * np.where(inl, err, 0.0).sum(axis=1)))
    mask = inl[best]
    h_best: FloatArray | None = None
    for _ in range(2):  # refit on the inliers, then re-select them
        h_new = find_homography_dlt(src[mask], dst[mask])
        if h_new is None:
            break
        h_best = h_new
        e = np.linalg.norm(apply_homography(h_new, src) - dst, axis=1)
        new_mask = np.nan_to_num(e, nan=np.inf) < threshold_px
        if new_mask.sum() < 4 or np.array_equal(new_mask, mask):
            break
        mask = new_mask
    return None if h_best is None else (h_best, mask)


def orientation_sign(h: FloatArray, src: FloatArray) -> float:
    """Sign of the Jacobian determinant of ``src -> H src`` over the points (+1, -1, or 0 if mixed).

    A real camera maps the ground (seen from above) with one fixed orientation; a mirrored label set needs the
    other one (see :func:`pitchcal.calibrate.sanity.is_reflected`).
    """
    w = np.column_stack([src, np.ones(len(src))]) @ h[2]
    s = np.sign(np.linalg.det(h)) * np.sign(w) ** 3
    if np.all(s > 0):
        return 1.0
    if np.all(s < 0):
        return -1.0
    return 0.0


def find_homography_points_lines(
    src_pts: FloatArray, dst_pts: FloatArray, src_lines: FloatArray, dst_lines: FloatArray
) -> FloatArray | None:
    """``dst_H_src`` from point and line correspondences by a normalised DLT (>= 4 constraints in all).

    A point pair gives ``dst × (H src) = 0``; a line pair gives ``src_line × (Hᵀ dst_line) = 0`` (lines map by
    ``H⁻ᵀ``). Each gives two independent equations.

    Args:
        src_pts, dst_pts: (N, 2). src_lines, dst_lines: (L, 3) homogeneous lines ``a x + b y + c = 0``.

    Returns:
        (3, 3) homography (H[2, 2] = 1 when possible) or None when the constraints are degenerate.

    >>> h = np.array([[2.0, 0.1, 5.0], [0.0, 1.5, -3.0], [0.001, 0.0, 1.0]])
    >>> s = np.array([[0.0, 0.0], [1.0, 0.0]])
    >>> sl = np.array([[1.0, 0.0, -0.5], [0.0, 1.0, -1.0], [1.0, 1.0, -3.0]])
    >>> dl = sl @ np.linalg.inv(h)
    >>> bool(np.allclose(find_homography_points_lines(s, apply_homography(h, s), sl, dl), h))
    True
    """
    n, nl = len(src_pts), len(src_lines)
    if n + nl < 4:
        return None
    both_src = np.concatenate([src_pts, _line_feet(src_lines)]) if nl else src_pts
    both_dst = np.concatenate([dst_pts, _line_feet(dst_lines)]) if nl else dst_pts
    ts, td = _normaliser(both_src), _normaliser(both_dst)
    rows = []
    if n:
        rows.append(_dlt_rows(apply_homography(ts, src_pts), apply_homography(td, dst_pts)))
    if nl:
        ls = src_lines @ np.linalg.inv(ts)  # lines transform by T^-T: l' = l T^-1 as rows
        ld = dst_lines @ np.linalg.inv(td)
        ls = ls / np.linalg.norm(ls[:, :2], axis=1, keepdims=True)
        ld = ld / np.linalg.norm(ld[:, :2], axis=1, keepdims=True)
        for big, small in zip(ls, ld, strict=True):
            m = np.zeros((3, 9))  # (H^T l)_j = sum_k l_k H[k, j]
            for j in range(3):
                for k in range(3):
                    m[j, 3 * k + j] = small[k]
            cross = np.array([[0, -big[2], big[1]], [big[2], 0, -big[0]], [-big[1], big[0], 0]])
            rows.append(cross @ m)  # rank 2; the SVD takes care of the redundant row
    a = np.concatenate(rows)
    if len(a) < 9:
        a = np.concatenate([a, np.zeros((9 - len(a), 9))])
    _, sv, vt = np.linalg.svd(a)
    if sv[7] < 1e-8 * sv[0]:
        return None  # fewer than 8 independent constraints
    hn = vt[-1].reshape(3, 3)
    h = np.linalg.solve(td, hn @ ts)
    return _normalised(h)


def _line_feet(lines: FloatArray) -> FloatArray:
    """(L, 3) lines -> (L, 2) the foot of the perpendicular from the origin (a point on each line)."""
    ab = lines[:, :2]
    return -lines[:, 2:3] * ab / np.sum(ab * ab, axis=1, keepdims=True)
