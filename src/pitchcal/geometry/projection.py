"""The one projection of world points into pinhole cameras, batched over cameras, with one behind-camera rule.

A point at depth <= :data:`BEHIND_EPS` (behind the camera or on its plane) has no image: its pixel is NaN, never
a finite pixel from a clamped depth (a clamp puts points behind the camera back into the picture). The camera
refinement, the pose prior and :meth:`pitchcal.camera.Camera.project` all go through :func:`project_points`.
Every world -> camera-frame transform with its depth test is :func:`camera_frame` (the SoccerNet metric in
:mod:`pitchcal.polylines` and the image refinement's analytic residuals start from it, then keep their own
pixel arithmetic: the metric the official kit's float32 rounding, the refinement its residual's derivatives).
"""

from __future__ import annotations

import numpy as np

FloatArray = np.ndarray
BoolArray = np.ndarray

BEHIND_EPS = 1e-3
"""Smallest depth (m, along the optical axis) that has an image."""

__all__ = ["BEHIND_EPS", "camera_frame", "distort", "project_points"]

_FEW_POINTS = 2
"""With more cameras than this and at most this many points each (a pose per observation, as in the video's
bundle adjustment), the rotation is applied by einsum, else by matmul: numpy's batched matmul pays per matrix
(measured: 3x slower than einsum for 3,000 cameras of one point, einsum 5-15x slower for 11 cameras of 5,000)."""


def camera_frame(
    points: FloatArray, rotation: FloatArray, centre: FloatArray, min_depth: float = BEHIND_EPS
) -> tuple[FloatArray, BoolArray]:
    """World points -> camera-frame points ``R (X - C)`` and which lie in front (depth > ``min_depth``).

    One camera or a batch: the arithmetic is ``(X - C) @ R.T`` either way, so the projection, the metric and
    the refiners that start from this transform get the same floats.

    Args:
        points: (P, 3) world points, or (B, P, 3) one set per camera (batched only).
        rotation: (3, 3) world -> camera, or (B, 3, 3). centre: (3,) camera centre (world), or (B, 3).
        min_depth: smallest depth (m, along the optical axis) counted as in front.

    Returns:
        ``(pc, in_front)``: (P, 3) / (B, P, 3) camera-frame points and (P,) / (B, P) bool.
    """
    if np.ndim(rotation) == 2:
        pc = (points - centre) @ rotation.T
    else:
        d = (points[None] if np.ndim(points) == 2 else points) - centre[:, None, :]
        if d.shape[1] <= _FEW_POINTS < d.shape[0]:  # many cameras, a point or two each (per-observation poses)
            pc = np.einsum("bij,bpj->bpi", rotation, d)  # numpy's batched matmul pays per matrix
        else:
            pc = d @ np.transpose(rotation, (0, 2, 1))
    return pc, pc[..., 2] > min_depth


def distort(xy: FloatArray, dist: FloatArray) -> FloatArray:
    """Ideal normalised coordinates -> distorted ones, SoccerNet layout ``[k1..k6, p1, p2, s1..s4]``.

    Args:
        xy: (..., N, 2). dist: (..., K), the K <= 12 leading coefficients (the rest are zero; with K <= 2 only
            the radial terms are computed, the same numbers as with zeros).

    Returns:
        (..., N, 2): ``x f(r) + tangential + thin prism``, ``f = (1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + ...)``.
    """
    dist = np.asarray(dist, dtype=np.float64)
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    r4 = r2 * r2
    if dist.shape[-1] <= 2:  # radial k1 (k2) only: the refinement's hot loop
        f = 1 + dist[..., 0:1] * r2 if dist.shape[-1] else np.ones_like(r2)
        if dist.shape[-1] == 2:
            f = f + dist[..., 1:2] * r4
        return xy * f[..., None]  # (x f, y f): the same products as stacking them
    pad = np.zeros(dist.shape[:-1] + (12,))
    pad[..., : dist.shape[-1]] = dist
    k1, k2, k3, k4, k5, k6, p1, p2, s1, s2, s3, s4 = (pad[..., i : i + 1] for i in range(12))
    r6 = r4 * r2
    f = (1 + k1 * r2 + k2 * r4 + k3 * r6) / (1 + k4 * r2 + k5 * r4 + k6 * r6)
    xd = x * f + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + s1 * r2 + s2 * r4
    yd = y * f + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + s3 * r2 + s4 * r4
    return np.stack([xd, yd], axis=-1)


def project_points(
    points: FloatArray,
    rotation: FloatArray,
    centre: FloatArray,
    focal: FloatArray,
    principal_point: FloatArray,
    distortion: FloatArray | None = None,
) -> tuple[FloatArray, BoolArray]:
    """Project world points through B cameras at once.

    Args:
        points: (P, 3) world points seen by every camera, or (B, P, 3) one set per camera.
        rotation: (B, 3, 3) world -> camera. centre: (B, 3) camera centres (world).
        focal: (B,) one focal length or (B, 2) ``(fx, fy)``, pixels.
        principal_point: (2,) or (B, 2) pixels.
        distortion: None, or (B, K) (or (1, K): the same for all) leading SoccerNet coefficients (see
            :func:`distort`; K = 1 or 2 for k1, k2).

    Returns:
        ``(uv, in_front)``: (B, P, 2) pixels, NaN where the depth is <= :data:`BEHIND_EPS`, and (B, P) bool.
    """
    rotation = np.asarray(rotation, dtype=np.float64)
    centre = np.asarray(centre, dtype=np.float64)
    pc, in_front = camera_frame(np.asarray(points, dtype=np.float64), rotation, centre)
    z = pc[..., 2:3]
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = pc[..., :2] / np.where(z > BEHIND_EPS, z, np.nan)
    if distortion is not None and np.shape(distortion)[-1]:
        xy = distort(xy, distortion)
    f = np.asarray(focal, dtype=np.float64)
    f = f[:, None, None] if f.ndim == 1 else f[:, None, :]
    pp = np.asarray(principal_point, dtype=np.float64)
    return f * xy + (pp if pp.ndim == 1 else pp[:, None, :]), in_front
