"""The SoccerNet camera: projections against OpenCV and by hand, the round trips, conventions and bad JSON."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from factories import broadcast_cameras, random_ground_points
from pitchcal.camera import Camera, CameraFormatError, rotation_from_pan_tilt_roll
from pitchcal.pitch import SOCCERNET_PITCH

CAMS = broadcast_cameras()


def _with_distortion(cam: Camera, rng: np.random.Generator) -> Camera:
    """Mild broadcast-like distortion: rational radial, tangential, thin prism."""
    k = [rng.normal(0, 0.05), rng.normal(0, 0.02), rng.normal(0, 0.005), rng.normal(0, 0.01), 0.0, 0.0]
    return cam.with_distortion([*k, rng.normal(0, 1e-3), rng.normal(0, 1e-3), *rng.normal(0, 1e-3, 4)])


def _visible(cam: Camera, pts: np.ndarray, margin: float = 0.0) -> np.ndarray:
    uv, front = cam.project(pts)
    inside = (np.abs(uv[:, 0] - cam.cx) < cam.cx + margin) & (np.abs(uv[:, 1] - cam.cy) < cam.cy + margin)
    return pts[front & inside]


def test_projection_matches_opencv_with_full_distortion() -> None:
    rng = np.random.default_rng(0)
    n = 0
    for cam in CAMS[:25]:
        cam = _with_distortion(cam, rng)
        pts = _visible(
            cam.with_distortion(np.zeros(12)),
            np.vstack([random_ground_points(rng, 400), SOCCERNET_PITCH.keypoints]),
        )
        rvec, tvec, km, dist = cam.to_opencv()
        ref, _ = cv2.projectPoints(pts, rvec, tvec, km, dist)
        uv, front = cam.project(pts)
        assert front.all()
        np.testing.assert_allclose(uv, ref.reshape(-1, 2), atol=1e-6)
        n += len(pts)
    assert n > 2000


def test_projection_by_hand() -> None:
    """u = fx·x/z + cx with (x, y, z) = R (X − C), R = (Rz(pan) Rx(tilt) Rz(roll))ᵀ, for the real cameras."""
    for cam in CAMS:
        pan, tilt, roll = (math.radians(a) for a in cam.pan_tilt_roll)
        rz = lambda a: np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])  # noqa: E731
        rx = np.array([[1, 0, 0], [0, math.cos(tilt), -math.sin(tilt)], [0, math.sin(tilt), math.cos(tilt)]])
        r = (rz(pan) @ rx @ rz(roll)).T
        np.testing.assert_allclose(cam.rotation, r, atol=1e-12)
        x = (SOCCERNET_PITCH.keypoints - cam.position) @ r.T
        front = x[:, 2] > 1e-3
        uv, ok = cam.project(SOCCERNET_PITCH.keypoints)
        assert (ok == front).all()
        np.testing.assert_allclose(uv[front, 0], cam.fx * x[front, 0] / x[front, 2] + cam.cx, rtol=1e-12)
        np.testing.assert_allclose(uv[front, 1], cam.fy * x[front, 1] / x[front, 2] + cam.cy, rtol=1e-12)
        assert np.isnan(uv[~front]).all()
        assert cam.position[2] < 0  # above the pitch: z points down


def test_conventions() -> None:
    down = Camera.from_pan_tilt_roll(0, 0, 0, [0, 0, -10], 1000)
    np.testing.assert_allclose(down.optical_axis, [0, 0, 1], atol=1e-12)  # z down: looks at the ground
    uv, _ = down.project([[0, 0, 0], [1, 0, 0]])
    np.testing.assert_allclose(uv, [[480, 270], [580, 270]])
    level = Camera.from_pan_tilt_roll(0, 90, 0, [0, 50, -10], 1000)
    np.testing.assert_allclose(level.optical_axis, [0, -1, 0], atol=1e-12)  # tilt 90: towards the top line
    turned = Camera.from_pan_tilt_roll(30, 80, 0, [0, 50, -10], 1000)
    assert turned.optical_axis[0] > 0  # pan > 0 looks towards the right goal
    np.testing.assert_allclose(
        turned.rotation[0], [math.cos(math.radians(30)), math.sin(math.radians(30)), 0], atol=1e-12
    )


angles = st.tuples(
    st.floats(-179.0, 179.0), st.floats(1.0, 179.0), st.floats(-45.0, 45.0)
)  # pan, tilt (not at the gimbal-lock poles), roll


@settings(max_examples=40, deadline=None)
@given(angles, st.floats(300.0, 8000.0), st.floats(0.8, 1.25), st.integers(0, 2**31))
def test_json_round_trip(ptr: tuple[float, float, float], f: float, aspect: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    cam = Camera.from_pan_tilt_roll(*ptr, rng.uniform(-60, 60, 3) - [0, 0, 60], f, fy=f * aspect,
                                    distortion=rng.normal(0, 1e-3, 12))  # fmt: skip
    back = Camera.from_json(cam.to_json(confidence=0.5, homography=np.eye(3).tolist()))  # extra keys ignored
    np.testing.assert_allclose(back.rotation, cam.rotation, atol=1e-12)
    for a in ("fx", "fy", "cx", "cy"):
        assert getattr(back, a) == getattr(cam, a)
    np.testing.assert_array_equal(back.position, cam.position)
    np.testing.assert_array_equal(back.distortion, cam.distortion)


@settings(max_examples=40, deadline=None)
@given(angles, st.floats(300.0, 8000.0), st.integers(0, 2**31))
def test_opencv_round_trip(ptr: tuple[float, float, float], f: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    cam = Camera.from_pan_tilt_roll(*ptr, rng.uniform(-60, 60, 3), f, distortion=rng.normal(0, 1e-3, 12))
    back = Camera.from_opencv(*cam.to_opencv())
    np.testing.assert_allclose(back.rotation, cam.rotation, atol=1e-9)
    np.testing.assert_allclose(back.position, cam.position, atol=1e-7)
    np.testing.assert_array_equal(back.distortion, cam.distortion)
    assert (back.fx, back.cx) == (cam.fx, cam.cx)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, len(CAMS) - 1), st.floats(0.5, 2.0), st.floats(-20, 20))
def test_homography_round_trip(i: int, zoom: float, dpan: float) -> None:
    """A pinhole camera with square pixels and a centred principal point is recovered from its ground homography."""
    c = CAMS[i]
    pan, tilt, roll = c.pan_tilt_roll
    cam = Camera.from_pan_tilt_roll(pan + dpan, tilt, roll, c.position, c.fx * zoom)
    h = cam.homography()
    pts = random_ground_points(np.random.default_rng(i), 50)
    ph = np.column_stack([pts[:, :2], np.ones(50)]) @ h.T
    uv, front = cam.project(pts)
    np.testing.assert_allclose((ph[:, :2] / ph[:, 2:])[front], uv[front], rtol=1e-9, atol=1e-6)
    back = Camera.from_homography(h, (960, 540))
    assert back is not None
    assert back.fx == pytest.approx(cam.fx, rel=1e-6)
    np.testing.assert_allclose(back.rotation, cam.rotation, atol=1e-6)
    np.testing.assert_allclose(back.position, cam.position, atol=1e-4)


def test_from_homography_degenerate() -> None:
    assert Camera.from_homography(np.full((3, 3), np.nan)) is None
    assert Camera.from_homography(np.eye(2)) is None


def test_image_to_pitch_inverts_pitch_to_image_with_distortion() -> None:
    rng = np.random.default_rng(1)
    worst = 0.0
    for cam in CAMS[:25]:
        cam = _with_distortion(cam, rng)
        # points truly in view (by the ideal pinhole): beyond the image a polynomial lens model can fold back
        pts = _visible(cam.with_distortion(np.zeros(12)), random_ground_points(rng, 300))
        back = cam.image_to_pitch(cam.pitch_to_image(pts))
        worst = max(worst, float(np.abs(back - pts).max()))
        head = _visible(cam.with_distortion(np.zeros(12)), pts + [0, 0, -1.8])  # 1.8 m up, back on that plane
        np.testing.assert_allclose(cam.image_to_pitch(cam.pitch_to_image(head), z=-1.8), head, atol=1e-3)
    assert worst < 1e-3  # 1 mm


def test_image_to_pitch_above_the_horizon_is_nan() -> None:
    cam = CAMS[0]
    up = cam.image_to_pitch(np.array([[480.0, -5000.0]]))
    assert np.isnan(up).all()


def test_rescaled() -> None:
    rng = np.random.default_rng(2)
    cam = CAMS[3]
    big = cam.rescaled((1920, 1080))
    pts = random_ground_points(rng, 100)
    np.testing.assert_allclose(big.project(pts)[0], 2 * cam.project(pts)[0], rtol=1e-12)
    assert big.image_wh == (1920, 1080) and cam.image_wh == (960, 540)
    back = big.rescaled((960, 540))
    assert back.fx == pytest.approx(cam.fx) and back.cx == cam.cx


def test_reprojection_errors() -> None:
    cam = CAMS[0]
    pts = SOCCERNET_PITCH.keypoints
    uv, front = cam.project(pts)
    err = cam.reprojection_errors(pts, np.nan_to_num(uv) + [3.0, 4.0])
    np.testing.assert_allclose(err[front], 5.0)
    assert np.isinf(err[~front]).all()


def test_rotation_decomposition_prefers_small_roll() -> None:
    r = rotation_from_pan_tilt_roll(40.0, 80.0, 5.0)
    cam = Camera(1000, 1000, 480, 270, r, [0, 50, -10])
    assert cam.pan_tilt_roll == pytest.approx((40.0, 80.0, 5.0))


def test_bad_json_raises_camera_format_error(tmp_path: Path) -> None:
    good = json.loads(CAMS[0].to_json())
    cases = {
        "misses key": {k: v for k, v in good.items() if k != "radial_distortion"},
        "has 5 values": {**good, "radial_distortion": [0.0] * 5},
        "not finite": {**good, "x_focal_length": float("nan")},
        "not numeric": {**good, "pan_degrees": "left"},
    }
    for msg, d in cases.items():
        with pytest.raises(CameraFormatError, match=msg):
            Camera.from_dict(d)
    with pytest.raises(CameraFormatError, match="object"):
        Camera.from_dict([1, 2])  # type: ignore[arg-type]
    p = tmp_path / "camera_x.json"
    p.write_text("{nope")
    with pytest.raises(CameraFormatError, match="not valid JSON"):
        Camera.from_json(p)
    p.write_text(json.dumps(good))
    assert Camera.from_json(p).fx == CAMS[0].fx
    with pytest.raises(CameraFormatError):
        Camera.from_json('{"pan_degrees": NaN}')


def test_atomic_json_write(tmp_path: Path) -> None:
    out = tmp_path / "sub" / "camera_1.json"
    CAMS[0].to_json(out, confidence=0.9)
    d = json.loads(out.read_text())
    assert d["confidence"] == 0.9 and not list(out.parent.glob(".*.tmp"))
