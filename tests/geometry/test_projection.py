"""The one batched projection and its behind-the-camera rule."""

from __future__ import annotations

import numpy as np

from pitchcal.camera import Camera, distort_normalised
from pitchcal.geometry.projection import BEHIND_EPS, distort, project_points
from pitchcal.geometry.rotations import rotation_matrices


def _camera(distortion: np.ndarray | None = None) -> Camera:
    return Camera.from_pan_tilt_roll(5.0, 62.0, 0.5, np.array([0.0, 55.0, -14.0]), 1100.0, distortion=distortion)


def test_point_behind_the_camera_has_no_pixel() -> None:
    cam = _camera()
    ahead = np.array([0.0, 0.0, 0.0])  # the pitch centre, in view
    behind = cam.position - 10.0 * cam.optical_axis  # 10 m behind the lens, on the axis
    on_plane = cam.position + 20.0 * cam.rotation[0]  # beside the lens: depth 0
    just_in_front = cam.position + 0.5 * BEHIND_EPS * cam.optical_axis + 3.0 * cam.rotation[1]
    pts = np.stack([ahead, behind, on_plane, just_in_front])
    uv, front = project_points(pts, cam.rotation[None], cam.position[None], np.array([cam.fx]), [480.0, 270.0])
    assert front.tolist() == [[True, False, False, False]]
    assert np.all(np.isfinite(uv[0, 0])) and np.all(np.isnan(uv[0, 1:]))  # a clamped depth would give pixels
    uv1, front1 = cam.project(pts)
    np.testing.assert_array_equal(uv1, uv[0])
    assert front1.tolist() == front[0].tolist()


def test_batched_over_cameras_equals_one_by_one() -> None:
    rng = np.random.default_rng(0)
    d = np.zeros(12)
    d[:2] = [-0.12, 0.03]
    cams = [_camera(), _camera(d), _camera(np.r_[rng.normal(0, 0.01, 12)])]
    pts = rng.normal(0, 30, (40, 3)) * [1.0, 0.6, 0.0]
    uv, _ = project_points(
        pts,
        np.stack([c.rotation for c in cams]),
        np.stack([c.position for c in cams]),
        np.array([[c.fx, c.fy] for c in cams]),
        np.array([480.0, 270.0]),
        np.stack([c.distortion for c in cams]),
    )
    for b, c in enumerate(cams):
        np.testing.assert_allclose(uv[b], c.project(pts)[0], rtol=0, atol=1e-9)


def test_radial_only_distortion_is_the_full_model_with_zeros() -> None:
    rng = np.random.default_rng(1)
    xy = rng.normal(0, 0.4, (30, 2))
    k = np.array([-0.2, 0.05])
    full = np.zeros(12)
    full[:2] = k
    np.testing.assert_array_equal(distort(xy[None], k[None])[0], distort_normalised(xy, full))
    np.testing.assert_array_equal(distort(xy, np.zeros(0)), xy)


def test_per_camera_point_sets_and_rotation_vectors() -> None:
    rng = np.random.default_rng(2)
    rv = rng.normal(0, 0.3, (5, 3)) + [1.9, 0.0, 0.0]
    centres = rng.normal(0, 1, (5, 3)) + [0.0, 50.0, -12.0]
    pts = rng.normal(0, 20, (5, 7, 3))
    uv, front = project_points(pts, rotation_matrices(rv), centres, np.full(5, 900.0), [480.0, 270.0])
    assert uv.shape == (5, 7, 2) and front.shape == (5, 7)
    for b in range(5):
        cam = Camera(900.0, 900.0, 480.0, 270.0, rotation_matrices(rv[b]), centres[b])
        np.testing.assert_allclose(uv[b], cam.project(pts[b])[0], rtol=0, atol=1e-9, equal_nan=True)


def test_one_point_per_camera_as_the_video_projects() -> None:
    rng = np.random.default_rng(3)
    rv = rng.normal(0, 0.05, (40, 3)) + [1.9, 0.0, 0.0]
    centre = np.array([0.0, 50.0, -12.0])
    pts = rng.normal(0, 20, (40, 1, 3)) * [1.0, 0.6, 0.0]
    d = np.zeros(12)
    d[0] = -0.1
    uv, _ = project_points(pts, rotation_matrices(rv), np.broadcast_to(centre, (40, 3)), np.full(40, 900.0),
                           [480.0, 270.0], d[None])  # fmt: skip
    for b in range(40):
        cam = Camera(900.0, 900.0, 480.0, 270.0, rotation_matrices(rv[b]), centre, d)
        np.testing.assert_allclose(uv[b], cam.project(pts[b])[0], rtol=0, atol=1e-9, equal_nan=True)
