"""The paper's planar strategies: ``opencv`` (ground plane) and ``multiplane`` (plus the goal planes), and the
homography camera used as the voter's fallback.

One function, :func:`fit_planar_views`, builds the calibrateCamera call for both: each plane with enough points
is passed exactly once as a planar view; the camera has one focal length (fx = fy), the principal point fixed at
``(W/2, H/2)`` (the same value in K, in every error and in the JSON) and no distortion.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from pitchcal.calibrate._points import WORLD, PointSet
from pitchcal.calibrate.config import SolverConfig
from pitchcal.calibrate.result import FailReason
from pitchcal.calibrate.sanity import camera_problem, ground_homography
from pitchcal.camera import Camera, focal_from_homography
from pitchcal.geometry.homography import dlt, dlt_points_lines, dlt_samples
from pitchcal.geometry.ransac import ransac, weighted_samples
from pitchcal.geometry.rotations import opencv_rotation_matrix, opencv_rotation_vector
from pitchcal.pitch import SOCCERNET_PITCH, Plane

BoolArray = np.ndarray
FloatArray = np.ndarray

_MIN_GAP = 1e-10
"""DLT gap below which 4+ points do not determine a homography (fewer than 4 in general position)."""

_CALIB_FLAGS = (
    cv2.CALIB_USE_INTRINSIC_GUESS
    | cv2.CALIB_FIX_PRINCIPAL_POINT
    | cv2.CALIB_FIX_ASPECT_RATIO
    | cv2.CALIB_ZERO_TANGENT_DIST
    | cv2.CALIB_FIX_K1
    | cv2.CALIB_FIX_K2
    | cv2.CALIB_FIX_K3
    | cv2.CALIB_FIX_K4
    | cv2.CALIB_FIX_K5
    | cv2.CALIB_FIX_K6
    | cv2.CALIB_FIX_S1_S2_S3_S4
    | cv2.CALIB_FIX_TAUX_TAUY
)
# world = _GOAL_AXES @ plane + (x0, 0, 0) for plane coordinates (y, z, 0) of a goal plane x = x0
_GOAL_AXES = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
_HALF_LENGTH = SOCCERNET_PITCH.length / 2


@dataclass(frozen=True)
class Fit:
    """A candidate camera and the points it was fitted to.

    Attributes:
        camera: the camera. name: the strategy/candidate name. error_px: mean reprojection error over ``used``.
        used: (57,) bool, the keypoints it was fitted to.
    """

    camera: Camera
    name: str
    error_px: float
    used: BoolArray


def reprojection_errors(camera: Camera, points: PointSet) -> FloatArray:
    """(N,) pixel errors of the in-use points (inf behind the camera)."""
    return camera.reprojection_errors(points.world, points.image)


def mean_error(camera: Camera, points: PointSet) -> float:
    """Mean Euclidean reprojection error (px) over the in-use points (the paper's ``projection_rmse``)."""
    if points.count == 0:
        return float("inf")
    return float(np.mean(reprojection_errors(camera, points)))


def _plane_object_points(plane: Plane, world: FloatArray) -> FloatArray:
    """(N, 3) world -> (N, 3) planar-view object points with z = 0."""
    if plane is Plane.GROUND:
        return np.column_stack([world[:, :2], np.zeros(len(world))])
    return np.column_stack([world[:, 1], world[:, 2], np.zeros(len(world))])


def _plane_to_world(plane: Plane) -> tuple[FloatArray, FloatArray]:
    """``(A, o)`` with world = A @ object + o for the plane's object coordinates."""
    if plane is Plane.GROUND:
        return np.eye(3), np.zeros(3)
    x0 = -_HALF_LENGTH if plane is Plane.GOAL_LEFT else _HALF_LENGTH
    return _GOAL_AXES, np.array([x0, 0.0, 0.0])


def _initial_focal(points: PointSet, views: list[tuple[Plane, PointSet]], image_wh: tuple[int, int]) -> float:
    """Focal length guess from the first view whose DLT homography gives one; else the image width."""
    pp = (image_wh[0] / 2, image_wh[1] / 2)
    for plane, view in views:
        obj = _plane_object_points(plane, view.world)[:, :2]
        d = dlt(obj, view.image, min_gap=_MIN_GAP, spread="rms")
        if d is None:
            continue
        f = focal_from_homography(d[0], pp)
        if f is not None and np.isfinite(f):
            return f
    return float(image_wh[0])


def fit_planar_views(
    points: PointSet,
    planes: tuple[Plane, ...],
    image_wh: tuple[int, int],
    config: SolverConfig,
    name: str,
) -> Fit | FailReason:
    """Calibrate from the points of ``planes``, each plane one planar view sharing the intrinsics.

    Views with fewer than ``config.min_points_per_plane`` points are left out. The pose comes from the first
    view (the ground when it is used); when more points than that view's are given (goal points), the pose is
    polished on all of them with the focal length fixed (``solvePnPRefineLM``).

    Returns:
        A :class:`Fit` or the :class:`FailReason` (DEGENERATE_PLANE: no usable view or OpenCV refused).
    """
    views: list[tuple[Plane, PointSet]] = []
    for plane in planes:
        view = points.on_plane(plane)
        if view.count >= max(config.min_points_per_plane, 4):
            views.append((plane, view))
    if not views:
        return FailReason.DEGENERATE_PLANE
    w, h = image_wh
    f0 = _initial_focal(points, views, image_wh)
    k0 = np.array([[f0, 0.0, w / 2], [0.0, f0, h / 2], [0.0, 0.0, 1.0]])
    obj = [_plane_object_points(p, v.world).astype(np.float32) for p, v in views]
    img = [v.image.astype(np.float32) for _, v in views]
    try:
        _, km, _, rvecs, tvecs = cv2.calibrateCamera(obj, img, (w, h), k0, np.zeros(5), flags=_CALIB_FLAGS)
    except cv2.error:
        return FailReason.DEGENERATE_PLANE
    km = np.asarray(km, dtype=np.float64)
    f = float(km[0, 0])
    if not np.isfinite(f):
        return FailReason.DEGENERATE_PLANE
    k = np.array([[f, 0.0, w / 2], [0.0, f, h / 2], [0.0, 0.0, 1.0]])
    plane0 = views[0][0]
    r_view = opencv_rotation_matrix(rvecs[0])
    a, o = _plane_to_world(plane0)
    r = r_view @ a.T
    t = np.asarray(tvecs[0], dtype=np.float64).reshape(3) - r @ o
    used = np.zeros_like(points.mask)
    for _, v in views:
        used |= v.mask
    if points.count > views[0][1].count:
        used = points.mask.copy()
        rvec, tvec = cv2.solvePnPRefineLM(
            points.world.astype(np.float64), points.image.astype(np.float64), k, None,
            opencv_rotation_vector(r).reshape(3, 1), t.reshape(3, 1),
        )  # fmt: skip
        r = opencv_rotation_matrix(rvec)
        t = tvec.reshape(3)
    cam = Camera(fx=f, fy=f, cx=w / 2, cy=h / 2, rotation=r, position=-r.T @ t)
    return Fit(cam, name, mean_error(cam, points.with_mask(used)), used)


def fit_opencv(points: PointSet, image_wh: tuple[int, int], config: SolverConfig) -> Fit | FailReason:
    """The paper's ``opencv`` strategy: calibrateCamera on the ground points as one planar view."""
    return fit_planar_views(points.on_plane(Plane.GROUND), (Plane.GROUND,), image_wh, config, "opencv")


def fit_multiplane(points: PointSet, image_wh: tuple[int, int], config: SolverConfig) -> Fit | FailReason:
    """The paper's ``multiplane`` strategy: ground plus the two goal planes, each passed once."""
    return fit_planar_views(points, tuple(Plane), image_wh, config, "multiplane")


def fit_homography_camera(
    points: PointSet, image_wh: tuple[int, int], config: SolverConfig
) -> Fit | FailReason:
    """Camera from a RANSAC ground homography (zero skew, square pixels, fixed principal point), its pose then
    polished on all points with ``solvePnPRefineLM`` (the paper's fallback, with a seeded RANSAC)."""
    g = points.on_plane(Plane.GROUND)
    if g.count < 4:
        return FailReason.TOO_FEW_POINTS
    fit = ground_homography(g.world[:, :2], g.image, 10.0, config)
    if fit is None:
        return FailReason.DEGENERATE_PLANE
    cam = Camera.from_homography(fit[0], image_wh)
    if cam is None:
        return FailReason.DEGENERATE_PLANE
    # polish the pose on the homography's inliers and the off-ground points the camera already explains
    used = np.zeros_like(points.mask)
    used[g.indices[fit[1]]] = True
    off = points.with_mask(~used)
    if off.count:
        used[off.indices[reprojection_errors(cam, off) < 10.0]] = True
    inl = points.with_mask(used)
    rvec, tvec, k, _ = cam.to_opencv()
    rvec, tvec = cv2.solvePnPRefineLM(
        inl.world.astype(np.float64),
        inl.image.astype(np.float64),
        k,
        None,
        rvec.reshape(3, 1),
        tvec.reshape(3, 1),
    )
    cam = Camera.from_opencv(rvec, tvec, k)
    return Fit(cam, "homography", mean_error(cam, inl), used)


def fit_camera_ransac(
    points: PointSet, image_wh: tuple[int, int], config: SolverConfig
) -> Fit | FailReason:
    """A camera from the largest subset of *all* points (ground and goal planes) that one plausible camera
    explains: seeded 4-point ground samples -> homography -> camera (sanity-checked), inliers within
    ``rescue_inlier_px`` by reprojection of every point. The fallback for detector output whose outliers or
    label swaps make every voter candidate implausible. Samples are drawn with probability ∝ confidence
    (:func:`pitchcal.geometry.ransac.weighted_samples`); the best is the most inliers, then the least mean
    inlier error, kept without a refit (:func:`pitchcal.geometry.ransac.ransac` with ``rounds=0``)."""
    g = points.on_plane(Plane.GROUND)
    if g.count < 4:
        return FailReason.TOO_FEW_POINTS
    gi = g.indices
    weights = np.maximum(points.confidence[gi], 1e-3)
    samples = weighted_samples(weights / weights.sum(), 4, config.rescue_ransac_iterations, config.seed)
    world, image = points.world, points.image

    def cameras(picks: np.ndarray) -> tuple[list[Camera | None], BoolArray]:
        hs, found = dlt_samples(WORLD[:, :2], points.pixels, gi[picks], min_gap=_MIN_GAP, spread="rms")
        out: list[Camera | None] = []
        for h, ok in zip(hs, found, strict=True):
            cam = Camera.from_homography(h, image_wh) if ok else None
            out.append(None if cam is None or camera_problem(cam, config) is not None else cam)
        return out, np.array([c is not None for c in out], dtype=bool)

    def errors(cams: list[Camera | None]) -> FloatArray:
        return np.array([_point_errors(c, world, image) for c in cams]).reshape(len(cams), len(world))

    best = ransac(samples, cameras, errors, config.rescue_inlier_px, _no_refit, _no_errors, rounds=0,
                  min_inliers=0, mean_error=True)  # fmt: skip
    if best is None:
        return FailReason.TOO_FEW_POINTS
    cam, inl = best
    if inl.sum() < config.min_points:
        return FailReason.RMSE_TOO_HIGH
    used = np.zeros_like(points.mask)
    used[points.indices[inl]] = True
    err = float(np.mean(_point_errors(cam, world, image)[inl])) if inl.any() else np.inf
    return Fit(cam, "ransac", err, used)


def _point_errors(cam: Camera | None, world: FloatArray, image: FloatArray) -> FloatArray:
    """(N,) reprojection distance of every point (inf behind the camera, or without a camera)."""
    if cam is None:
        return np.full(len(world), np.inf)
    uv, front = cam.project(world, distort=False)
    return np.where(front, np.linalg.norm(uv - image, axis=1), np.inf)


def _no_refit(mask: BoolArray) -> Camera | None:
    """The camera rescue keeps its best sample's camera (``ransac(rounds=0)`` never refits)."""
    return None


def _no_errors(cam: Camera) -> FloatArray:
    """Unused with ``rounds=0`` (no refitted model to score)."""
    return np.zeros(0)


def fit_points_lines_camera(
    points: PointSet,
    pitch_lines: FloatArray,
    image_lines: FloatArray,
    image_wh: tuple[int, int],
) -> Fit | FailReason:
    """Camera from a ground homography fitted to ground keypoints and ground line correspondences jointly
    (the rescue when the keypoints alone are too few or degenerate; the refinement then uses every point).

    Args:
        pitch_lines, image_lines: (L, 3) homogeneous lines (metres / pixels).
    """
    g = points.on_plane(Plane.GROUND)
    if g.count + len(pitch_lines) < 4:
        return FailReason.TOO_FEW_POINTS
    d = dlt_points_lines(
        g.world[:, :2], g.image, pitch_lines, image_lines, min_gap=1e-8, spread="rms", line_scale="normal"
    )
    if d is None:
        return FailReason.DEGENERATE_PLANE
    cam = Camera.from_homography(d[0], image_wh)
    if cam is None:
        return FailReason.DEGENERATE_PLANE
    err = mean_error(cam, points) if points.count else 0.0
    return Fit(cam, "points-lines", err, points.mask.copy())
