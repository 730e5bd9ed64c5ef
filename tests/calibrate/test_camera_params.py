"""The solver's parameter vector: camera round trip and the batched projection it shares with the pose prior."""

from __future__ import annotations

import numpy as np

from pitchcal.calibrate.camera_params import (
    camera_from_params,
    params_from_camera,
    project_params,
    roll_sines,
)
from pitchcal.camera import Camera


def _camera() -> Camera:
    d = np.zeros(12)
    d[:2] = [-0.08, 0.01]
    return Camera.from_pan_tilt_roll(-12.0, 64.0, 0.4, np.array([3.0, 52.0, -13.0]), 1250.0, distortion=d)


def test_round_trip_and_projection_match_the_camera() -> None:
    cam = _camera()
    pp = np.array([cam.cx, cam.cy])
    x = params_from_camera(cam, 2)
    assert x.shape == (9,)
    back = camera_from_params(x, 2, pp)
    np.testing.assert_allclose(back.rotation, cam.rotation, atol=1e-14)
    np.testing.assert_allclose(back.position, cam.position, atol=1e-12)
    np.testing.assert_allclose(back.distortion, cam.distortion, atol=0)
    pts = np.random.default_rng(0).normal(0, 25, (30, 3)) * [1.0, 0.6, 0.0]
    uv = project_params(np.stack([x, x]), 2, pp, pts)
    assert uv.shape == (2, 30, 2)
    np.testing.assert_allclose(uv[0], cam.project(pts)[0], atol=1e-9)
    behind = cam.position - 5.0 * cam.optical_axis
    assert np.all(np.isnan(project_params(x[None], 2, pp, behind[None])))


def test_roll_sine_is_zero_for_a_levelled_camera() -> None:
    level = params_from_camera(Camera.from_pan_tilt_roll(20.0, 60.0, 0.0, np.array([0.0, 50.0, -12.0]), 900.0), 0)
    rolled = params_from_camera(Camera.from_pan_tilt_roll(20.0, 60.0, 3.0, np.array([0.0, 50.0, -12.0]), 900.0), 0)
    assert abs(roll_sines(level[None])[0, 0]) < 1e-12
    assert abs(roll_sines(rolled[None])[0, 0]) > 0.04
