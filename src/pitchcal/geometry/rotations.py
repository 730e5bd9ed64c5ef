"""Rotations, batched: Rodrigues vector <-> matrix and the nearest rotation of a 3x3 matrix.

One implementation for the solver, the pose prior and the video code, so that a fix lands everywhere. The
vector -> matrix direction is the closed-form Rodrigues formula (the refinement calls it per residual
evaluation); the matrix -> vector direction goes through scipy's quaternion path, which stays exact near a
half turn where the closed-form inverse loses precision.

At the boundary with OpenCV the vectors stay OpenCV's own: ``calibrate.planar`` converts what
``cv2.calibrateCamera`` returns and what ``cv2.solvePnPRefineLM`` takes with ``cv2.Rodrigues``, and so do
``Camera.from_opencv`` / ``to_opencv``, whose vectors come from or go to OpenCV. The two conversions differ by
rounding (up to 9e-16 on a matrix), and that is measurable: the planar fits on this module moved the noisy
``--lines`` oracle row from 0.9023 to 0.9014 (the chaotic row: a last-bit change flips discrete choices there).
"""

from __future__ import annotations

import numpy as np

FloatArray = np.ndarray

__all__ = ["interpolate_rotation", "nearest_rotation", "rotation_matrices", "rotation_vectors"]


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


def interpolate_rotation(r_a: FloatArray, r_b: FloatArray, u: float | FloatArray) -> FloatArray:
    """The rotation a fraction ``u`` of the way from ``r_a`` to ``r_b`` along the shortest arc (slerp).

    Constant angular speed between the two, which is what a pan-tilt head does between two nearby frames;
    interpolating the matrices or the angles entry by entry would not stay a rotation, or would take the long way
    round near ±180° of pan.

    Args:
        r_a, r_b: (3, 3) rotations. u: a scalar or (U,) fractions (0 gives ``r_a``, 1 ``r_b``).

    Returns:
        (3, 3) for a scalar ``u``, else (U, 3, 3).

    >>> import numpy as np
    >>> r = interpolate_rotation(np.eye(3), rotation_matrices(np.array([0.0, 0.0, 1.0])), 0.5)
    >>> bool(np.allclose(rotation_vectors(r), [0.0, 0.0, 0.5]))
    True
    """
    a, b = np.asarray(r_a, dtype=np.float64), np.asarray(r_b, dtype=np.float64)
    if a.shape != (3, 3) or b.shape != (3, 3):
        raise ValueError(f"expected two (3, 3) rotations, got {a.shape} and {b.shape}")
    uu = np.asarray(u, dtype=np.float64)
    delta = rotation_vectors(a.T @ b)  # a's frame to b's, angle in [0, pi]: the short way
    return a @ rotation_matrices(uu[..., None] * delta)
