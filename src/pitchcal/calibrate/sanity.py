"""Plausibility of a camera and of a point set: the paper's limits (configurable) and the orientation test."""

from __future__ import annotations

import numpy as np

from pitchcal.calibrate._points import PointSet
from pitchcal.calibrate.config import SolverConfig
from pitchcal.calibrate.result import FailReason
from pitchcal.camera import Camera
from pitchcal.geometry.homography import orientation_sign, ransac_homography
from pitchcal.pitch import Plane

FloatArray = np.ndarray
BoolArray = np.ndarray

REALISABLE_ORIENTATION = 1.0
"""Orientation sign of ``img_H_pitch`` for every camera above the pitch (x right, y down in the image)."""


def camera_problem(camera: Camera, config: SolverConfig) -> FailReason | None:
    """The first sanity limit the camera violates, or None when plausible.

    Limits: ``min_focal_px <= f <= max_focal_px``; height over the ground (``-z``) in
    ``(min_height_m, max_height_m)``; ``|x|, |y| < max_abs_xy_m``; finite parameters.
    """
    values = np.concatenate([[camera.fx, camera.fy], camera.position, camera.rotation.ravel()])
    if not np.all(np.isfinite(values)) or not np.all(np.isfinite(camera.distortion)):
        return FailReason.INVALID_INPUT
    f = camera.fx
    if not (config.min_focal_px <= f <= config.max_focal_px):
        return FailReason.FOCAL_OUT_OF_RANGE
    x, y, z = camera.position
    height = -z
    if height <= config.min_height_m:
        return FailReason.CAMERA_BELOW_PITCH
    if height >= config.max_height_m or abs(x) >= config.max_abs_xy_m or abs(y) >= config.max_abs_xy_m:
        return FailReason.OUT_OF_BOUNDS
    return None


def points_in_front(camera: Camera, points: PointSet) -> bool:
    """True when every in-use keypoint is in front of the camera."""
    _, front = camera.project(points.world, distort=False)
    return bool(np.all(front))


def ground_homography(
    world: FloatArray, image: FloatArray, threshold_px: float, config: SolverConfig
) -> tuple[FloatArray, BoolArray] | None:
    """The solver's seeded RANSAC ground homography of (N, 2) pitch points and (N, 2) pixels
    (:func:`pitchcal.geometry.homography.ransac_homography` with ``solver=True``): ``(H, inliers (N,))`` or None."""
    return ransac_homography(world, image, threshold_px, config.ransac_iterations, config.seed, solver=True)


def is_reflected(points: PointSet, config: SolverConfig) -> bool:
    """True when the ground points' robust homography has the mirror orientation (no camera can see that).

    Needs at least 4 ground points in general position; otherwise (undecidable) False.
    """
    g = points.on_plane(Plane.GROUND)
    if g.count < 4:
        return False
    fit = ground_homography(g.world[:, :2], g.image, max(config.ransac_threshold_px, 10.0), config)
    if fit is None:
        return False
    h, inliers = fit
    if inliers.sum() < 4:
        return False
    return orientation_sign(h, g.world[inliers, :2]) == -REALISABLE_ORIENTATION
