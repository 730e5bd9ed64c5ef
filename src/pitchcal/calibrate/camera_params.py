"""The solver's camera parameter vector ``[f, rvec (3), C (3), k1 (, k2)]`` and its batched projection.

Shared by the joint refinement (:mod:`pitchcal.calibrate.refine`) and the pose-prior rescue
(:mod:`pitchcal.calibrate.pose_prior`): one focal length (fx = fy), the principal point fixed at the image
centre, the world -> camera rotation as a Rodrigues vector, the camera centre, and 0-2 radial terms.
"""

from __future__ import annotations

import numpy as np

from pitchcal.camera import Camera
from pitchcal.geometry.projection import project_points
from pitchcal.geometry.rotations import rotation_matrices, rotation_vectors

FloatArray = np.ndarray

__all__ = [
    "camera_from_params",
    "param_rotations",
    "param_scale",
    "params_from_camera",
    "project_params",
    "roll_sines",
]


def params_from_camera(camera: Camera, n_dist: int) -> FloatArray:
    """(7 + n_dist,) parameters of ``camera`` (its fx as the focal length, its first n_dist radial terms)."""
    k = [camera.distortion[0], camera.distortion[1]][:n_dist]
    return np.concatenate([[camera.fx], rotation_vectors(camera.rotation), camera.position, k])


def camera_from_params(x: FloatArray, n_dist: int, pp: FloatArray) -> Camera:
    """The :class:`Camera` of a (7 + n_dist,) parameter vector, principal point ``pp`` (2,)."""
    dist = np.zeros(12)
    dist[:n_dist] = x[7 : 7 + n_dist]
    r = rotation_matrices(np.asarray(x[1:4], dtype=np.float64))
    return Camera(fx=x[0], fy=x[0], cx=pp[0], cy=pp[1], rotation=r, position=x[4:7], distortion=dist)


def project_params(
    x: FloatArray, n_dist: int, pp: FloatArray, pts: FloatArray, rotations: FloatArray | None = None
) -> FloatArray:
    """Batched projection of (P, 3) world points by (B, 7 + n_dist) parameter vectors.

    ``rotations``: the (B, 3, 3) matrices of ``x``'s Rodrigues vectors when the caller has them already
    (:func:`param_rotations`; the residuals use them for the roll prior too).

    Returns:
        (B, P, 2) pixels; NaN behind the camera (:func:`pitchcal.geometry.projection.project_points`).
    """
    rot = param_rotations(x) if rotations is None else rotations
    uv, _ = project_points(pts, rot, x[:, 4:7], x[:, 0], pp, x[:, 7 : 7 + n_dist] if n_dist else None)
    return uv


def param_rotations(x: FloatArray) -> FloatArray:
    """(B, 3, 3) world -> camera rotations of (B, 7 + n_dist) parameter vectors."""
    return rotation_matrices(x[:, 1:4])


def roll_sines(x: FloatArray, rotations: FloatArray | None = None) -> FloatArray:
    """(B, 1) z component of the image x axis in the world: sin(roll)·sin(tilt), ~0 for levelled cameras.

    The residual of the roll priors (broadcast cameras are levelled)."""
    return (param_rotations(x) if rotations is None else rotations)[:, 0, 2:3]


def param_scale(x0: FloatArray, n_dist: int) -> FloatArray:
    """Typical parameter changes: 1% of f, ~0.6 deg, 0.5 m, 0.01 of k (instead of the costlier 'jac')."""
    return np.concatenate([[0.01 * max(x0[0], 1.0)], [0.01] * 3, [0.5] * 3, [0.01] * n_dist])
