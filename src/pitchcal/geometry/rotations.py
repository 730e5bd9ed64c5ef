"""Rotations, the one module that converts them: Rodrigues vector <-> matrix, the nearest rotation of a 3x3
matrix, slerp over a time series, the mean of a shot's rotations and the angle of one; OpenCV's and SciPy's
rotation code is called here and nowhere else.

Each conversion keeps the arithmetic its callers were measured with, so that their cameras stay bit-identical:

- :func:`rotation_matrices` (vector -> matrix) is the closed-form Rodrigues formula, batched: the refinements
  call it per residual evaluation. :func:`rotation_vectors` (matrix -> vector) goes through SciPy's quaternion
  path, which stays exact near a half turn where the closed-form inverse loses precision.
- At the boundary with OpenCV the vectors stay OpenCV's own: :func:`opencv_rotation_matrix` and
  :func:`opencv_rotation_vector` are ``cv2.Rodrigues``, for what ``cv2.calibrateCamera`` returns and what
  ``cv2.solvePnPRefineLM`` takes (``calibrate.planar``) and for ``Camera.from_opencv`` / ``to_opencv``. The two
  conversions differ by rounding (up to 9e-16 on a matrix), and that is measurable: the planar fits on the
  closed form moved the noisy ``--lines`` oracle row from 0.9023 to 0.9014 (the chaotic row: a last-bit change
  flips discrete choices there).
- The video code composes on SciPy's unit quaternions: a shot's track is rotation vectors about its weighted
  mean rotation (:func:`mean_rotation`, :func:`rotation_vectors_about`, :func:`rotations_about`), interpolated
  by :func:`slerp` (SciPy's ``Slerp``); :func:`rotation_angle` is SciPy's ``magnitude``. A mean rotation is
  handed around as its quaternion ``(x, y, z, w)`` so that it goes back into SciPy unchanged.

SciPy and OpenCV are imported inside the functions: ``import pitchcal`` stays light.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = np.ndarray

__all__ = [
    "interpolate_rotation",
    "mean_rotation",
    "nearest_rotation",
    "opencv_rotation_matrix",
    "opencv_rotation_vector",
    "rotation_angle",
    "rotation_matrices",
    "rotation_vectors",
    "rotation_vectors_about",
    "rotations_about",
    "slerp",
]


def rotation_matrices(rvecs: FloatArray) -> FloatArray:
    """(..., 3) Rodrigues vectors -> (..., 3, 3) rotation matrices (the vectorised Rodrigues formula).

    Per rotation it costs about what scipy's ``Rotation.from_rotvec`` does for a handful; for thousands prefer
    converting one rotation per camera and indexing (``rotation_matrices(rv)[owner]``)."""
    rvecs = np.asarray(rvecs, dtype=np.float64)
    v = rvecs.reshape(-1, 3)
    theta = np.sqrt(np.add.reduce(v * v, axis=1))  # np.linalg.norm's own arithmetic, without its overhead
    small = theta < 1e-12
    any_small = bool(small.any())
    k = v / (np.where(small, 1.0, theta) if any_small else theta)[:, None]
    kk = np.zeros((len(v), 3, 3))
    kk[:, 0, 1], kk[:, 0, 2] = -k[:, 2], k[:, 1]
    kk[:, 1, 0], kk[:, 1, 2] = k[:, 2], -k[:, 0]
    kk[:, 2, 0], kk[:, 2, 1] = -k[:, 1], k[:, 0]
    s = np.sin(theta)
    c = 1.0 - np.cos(theta)
    if any_small:
        s[small] = 0.0
        c[small] = 0.0
    return (np.eye(3)[None] + s[:, None, None] * kk + c[:, None, None] * (kk @ kk)).reshape(rvecs.shape[:-1] + (3, 3))


def rotation_vectors(rotations: FloatArray) -> FloatArray:
    """(..., 3, 3) rotation matrices -> (..., 3) Rodrigues vectors (angle in [0, pi])."""
    from scipy.spatial.transform import Rotation  # imported here: `import pitchcal` stays light

    r = np.asarray(rotations, dtype=np.float64)
    return Rotation.from_matrix(r.reshape(-1, 3, 3)).as_rotvec().reshape(r.shape[:-2] + (3,))


def nearest_rotation(m: FloatArray) -> FloatArray:
    """(..., 3, 3) -> (..., 3, 3) the rotation nearest each matrix in the Frobenius norm (SVD, det fixed to +1).

    Used for a rotation estimated column by column (from a homography) and for the closed-form rotation between
    two sets of directions (Kabsch / Wahba: pass ``sum w_i image_i world_iᵀ``). A reflection is turned into the
    nearest proper rotation by flipping the singular direction of the smallest singular value.
    """
    u, _, vt = np.linalg.svd(np.asarray(m, dtype=np.float64))
    flip = np.linalg.det(u @ vt) < 0
    u[..., :, 2] *= np.where(flip, -1.0, 1.0)[..., None]
    return u @ vt


def opencv_rotation_matrix(rvec: npt.ArrayLike) -> FloatArray:
    """An OpenCV rotation vector ((3,) or (3, 1)) -> its (3, 3) matrix, by ``cv2.Rodrigues`` itself: for vectors
    that come from OpenCV (``calibrateCamera``, ``solvePnPRefineLM``, ``Camera.from_opencv``)."""
    import cv2  # imported here: `import pitchcal` stays light

    r, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    return np.asarray(r)


def opencv_rotation_vector(rotation: npt.ArrayLike) -> FloatArray:
    """A (3, 3) rotation -> its (3,) OpenCV rotation vector, by ``cv2.Rodrigues`` itself: for vectors handed to
    OpenCV (``solvePnPRefineLM``, ``Camera.to_opencv``).

    >>> v = opencv_rotation_vector(opencv_rotation_matrix([0.1, -0.2, 0.3]))
    >>> bool(np.allclose(v, [0.1, -0.2, 0.3], atol=1e-15))
    True
    """
    import cv2

    v, _ = cv2.Rodrigues(np.asarray(rotation, dtype=np.float64))
    return np.asarray(v).reshape(3)


def _scipy_rotation(quaternion: FloatArray) -> Any:
    """SciPy's rotation of a unit quaternion as SciPy gave it: not normalised again, which would move its last
    bits (``Rotation.from_quat`` divides by a norm that is 1 only up to rounding)."""
    from scipy.spatial.transform import Rotation

    return Rotation(np.asarray(quaternion, dtype=np.float64), normalize=False)


def mean_rotation(rotations: FloatArray, weights: npt.ArrayLike | None = None) -> FloatArray:
    """The weighted mean of (N, 3, 3) rotations (SciPy's chordal mean), as its unit quaternion ``(x, y, z, w)``.

    A shot's reference: its track is followed as rotation vectors about this mean
    (:func:`rotation_vectors_about`), small and far from the half turn where a vector wraps.

    >>> r = rotation_matrices(np.array([[0.0, 0.0, 0.1], [0.0, 0.0, 0.3]]))
    >>> bool(np.allclose(rotation_vectors_about(r, mean_rotation(r)), [[0, 0, -0.1], [0, 0, 0.1]]))
    True
    """
    from scipy.spatial.transform import Rotation

    r = Rotation.from_matrix(np.asarray(rotations, dtype=np.float64))
    return np.asarray(r.mean(weights=weights).as_quat())


def rotation_vectors_about(rotations: FloatArray, reference: FloatArray) -> FloatArray:
    """(N, 3, 3) rotations -> (N, 3) rotation vectors ``v_i`` with ``R_i = exp(v_i) R_ref``, ``reference`` a unit
    quaternion (:func:`mean_rotation`); the inverse of :func:`rotations_about`."""
    from scipy.spatial.transform import Rotation

    r = Rotation.from_matrix(np.asarray(rotations, dtype=np.float64))
    return np.asarray((r * _scipy_rotation(reference).inv()).as_rotvec())


def rotations_about(rvecs: FloatArray, reference: FloatArray | None = None) -> FloatArray:
    """(..., 3) rotation vectors -> (..., 3, 3) matrices ``exp(v) R_ref`` (``reference`` a unit quaternion, or
    none: ``exp(v)``), composed on SciPy's quaternions.

    The same rotations as :func:`rotation_matrices` up to rounding (a few 1e-16); the video code (the smoother's
    track, the bundle adjustment's and the ground fit's cameras) was measured on this arithmetic and keeps it.
    """
    from scipy.spatial.transform import Rotation

    r = Rotation.from_rotvec(np.asarray(rvecs, dtype=np.float64))
    if reference is not None:
        r = r * _scipy_rotation(reference)
    return np.asarray(r.as_matrix())


def rotation_angle(rotations: FloatArray) -> float | FloatArray:
    """The angle (radians, in [0, pi]) of a (3, 3) rotation, or (N,) of (N, 3, 3): SciPy's ``magnitude``.

    >>> round(rotation_angle(rotation_matrices(np.array([0.0, 0.3, 0.4]))), 12)
    0.5
    """
    from scipy.spatial.transform import Rotation

    r = np.asarray(rotations, dtype=np.float64)
    m = Rotation.from_matrix(r).magnitude()
    return float(m) if r.ndim == 2 else np.asarray(m)


def slerp(times: npt.ArrayLike, rotations: FloatArray, at: float | npt.ArrayLike) -> FloatArray:
    """The rotations at times ``at`` along the shortest arcs between those given at ``times`` (SciPy's
    ``Slerp``): constant angular speed between two samples, which is what a pan-tilt head does between two nearby
    frames; interpolating matrices or angles entry by entry would not stay a rotation, or would take the long way
    round near ±180° of pan. Constant beyond the first and last time, and everywhere for a single sample.

    Args:
        times: (N,) increasing times. rotations: (N, 3, 3) matrices or (N, 3) rotation vectors.
        at: a scalar or (T,) times.

    Returns:
        The form of ``rotations``: (3, 3) or (3,) for a scalar ``at``, else (T, 3, 3) or (T, 3).

    >>> slerp([0.0, 2.0], np.array([[0.0, 0.0, 0.2], [0.0, 0.0, 0.6]]), [-1.0, 1.0, 3.0]).round(12).tolist()
    [[0.0, 0.0, 0.2], [0.0, 0.0, 0.4], [0.0, 0.0, 0.6]]
    """
    from scipy.spatial.transform import Rotation, Slerp

    t = np.asarray(times, dtype=np.float64)
    r = np.asarray(rotations, dtype=np.float64)
    vectors = r.ndim == 2
    rot = Rotation.from_rotvec(r) if vectors else Rotation.from_matrix(r)
    tc = np.clip(at, t[0], t[-1])
    if len(t) == 1:
        q = np.repeat(rot.as_quat()[:1], np.size(tc), axis=0)
        out = Rotation.from_quat(q if np.ndim(tc) else q[0])
    else:
        out = Slerp(t, rot)(tc)
    return np.asarray(out.as_rotvec() if vectors else out.as_matrix())


def interpolate_rotation(r_a: FloatArray, r_b: FloatArray, u: float | FloatArray) -> FloatArray:
    """The rotation a fraction ``u`` (clamped to [0, 1]) of the way from ``r_a`` to ``r_b``: :func:`slerp`
    between two.

    Args:
        r_a, r_b: (3, 3) rotations. u: a scalar or (U,) fractions (0 gives ``r_a``, 1 ``r_b``).

    Returns:
        (3, 3) for a scalar ``u``, else (U, 3, 3).

    >>> r = interpolate_rotation(np.eye(3), rotation_matrices(np.array([0.0, 0.0, 1.0])), 0.5)
    >>> bool(np.allclose(rotation_vectors(r), [0.0, 0.0, 0.5]))
    True
    """
    a, b = np.asarray(r_a, dtype=np.float64), np.asarray(r_b, dtype=np.float64)
    if a.shape != (3, 3) or b.shape != (3, 3):
        raise ValueError(f"expected two (3, 3) rotations, got {a.shape} and {b.shape}")
    return slerp(np.array([0.0, 1.0]), np.stack([a, b]), u)
