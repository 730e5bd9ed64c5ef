"""The metric polylines: the vectorised walk against a plain per-sample walk written from the spec (§d.1)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from factories import broadcast_cameras
from pitchcal.camera import Camera
from pitchcal.pitch import SOCCERNET_PITCH, Marking
from pitchcal.polylines import metric_pixels, project_polylines, project_polylines_packed, sampled_pitch

W, H = 960, 540


def _walk(camera: Camera, w: int = W, h: int = H) -> dict[Marking, np.ndarray]:
    """The metric's walk, one sample at a time, exactly as ``soccernet-metric.md`` §d.1 states it."""
    out: dict[Marking, np.ndarray] = {}
    for marking, pts in SOCCERNET_PITCH.sample_polylines(0.9, 0.2).items():
        uv, front = metric_pixels(camera, pts)
        poly: list[tuple[float, float]] = []
        in_img, prev = False, None
        for i in range(len(pts)):
            if not front[i]:
                continue  # behind the camera: neither prev nor in_img change
            u, v = float(uv[i, 0]), float(uv[i, 1])
            inside = 0 <= u < w and 0 <= v < h
            if (inside and not in_img and i > 0) or (not inside and in_img):
                if prev is not None:
                    bp = _border(u, v, *prev, w, h)
                    if bp is not None:
                        poly.append(bp)
            if inside:
                poly.append((u, v))
            in_img = inside
            prev = (u, v)
        if any(0 <= p[0] < w and 0 <= p[1] < h for p in poly):
            out[marking] = np.array(poly)
    return out


def _border(u: float, v: float, pu: float, pv: float, w: int, h: int) -> tuple[float, float] | None:
    """Intersection of the infinite line through (u, v), (pu, pv) with x = 0, W−1, y = 0, H−1 closest to (u, v)."""
    l0, l1, l2 = v - pv, pu - u, u * pv - v * pu  # (u, v, 1) x (pu, pv, 1)
    best, best_d = None, math.inf
    for a, b, c in ((1, 0, 0), (1, 0, 1 - w), (0, 1, 0), (0, 1, 1 - h)):
        z = l0 * b - l1 * a
        if z == 0:
            continue
        x, y = (l1 * c - l2 * b) / z, (l2 * a - l0 * c) / z
        if 0 <= x < w and 0 <= y < h:
            d = math.hypot(x - u, y - v)
            if d < best_d:
                best, best_d = (x, y), d
    return best


def _cameras() -> list[Camera]:
    """Real broadcast cameras, plus zoomed / turned variants, with and without distortion, that cross the border
    often (the undistorted ones exercise the skipping of markings that cannot be in view)."""
    rng = np.random.default_rng(7)
    cams = broadcast_cameras(20)
    more = []
    for i, c in enumerate(cams * 2):
        pan, tilt, roll = c.pan_tilt_roll
        f = c.fx * rng.uniform(0.3, 3.0)
        dist = [rng.normal(0, 0.1), rng.normal(0, 0.03), 0, 0, 0, 0, rng.normal(0, 0.005), 0, 0, 0, 0, 0]
        more.append(
            Camera.from_pan_tilt_roll(
                pan + rng.uniform(-40, 40), tilt + rng.uniform(-15, 10), roll, c.position, f,
                distortion=dist if i % 2 else None,
            )
        )  # fmt: skip
    return cams + more


def test_vectorised_walk_equals_the_per_sample_walk() -> None:
    n_classes = 0
    for cam in _cameras():
        mine = project_polylines(cam, (W, H))
        ref = _walk(cam)
        assert list(mine) == list(ref)
        for m in ref:
            assert mine[m].shape == ref[m].shape, m
            np.testing.assert_allclose(mine[m], ref[m], rtol=0, atol=1e-9)
        n_classes += len(ref)
    assert n_classes > 200  # the cases do see many classes


def test_polyline_points_lie_in_the_image() -> None:
    for cam in _cameras():
        for m, pl in project_polylines(cam).items():
            assert (pl[:, 0] >= 0).all() and (pl[:, 0] < W).all(), m
            assert (pl[:, 1] >= 0).all() and (pl[:, 1] < H).all(), m


def test_pixels_are_the_official_float32_arithmetic() -> None:
    cam = broadcast_cameras(1)[0]
    pts = sampled_pitch().points
    uv, front = metric_pixels(cam, pts)
    pc = cam.world_to_camera(pts[front])
    xy = (pc[:, :2] / pc[:, 2:3]).astype(np.float32)
    u = xy[:, 0] * np.float32(cam.fx) + np.float32(cam.cx)
    assert u.dtype == np.float32
    np.testing.assert_array_equal(uv[front, 0], u.astype(np.float64))
    assert np.isnan(uv[~front]).all()
    # and, in the image, within float32 rounding of the float64 projection
    ref, _ = cam.project(pts[front])
    seen = (np.abs(ref[:, 0] - 480) < 480) & (np.abs(ref[:, 1] - 270) < 270)
    assert seen.sum() > 100 and np.abs(uv[front][seen] - ref[seen]).max() < 1e-3


def test_visible_classes_of_a_real_broadcast_view() -> None:
    """A main-camera view of the right penalty area: pinned classes and polyline sizes."""
    cam = broadcast_cameras(1)[0]
    polys = project_polylines(cam)
    sizes = {m.value: len(v) for m, v in polys.items()}
    assert sizes == {
        "Big rect. right main": 45, "Big rect. right top": 19, "Circle right": 86, "Goal right crossbar": 9,
        "Goal right post left": 3, "Side line right": 43, "Side line top": 21, "Small rect. right main": 21,
        "Small rect. right top": 7,
    }  # fmt: skip
    packed = project_polylines_packed(cam)
    assert packed.markings == tuple(polys)
    assert int(packed.offsets[-1]) == sum(len(p) for p in polys.values())
    for k, m in enumerate(packed.markings):
        np.testing.assert_array_equal(packed.points[packed.offsets[k] : packed.offsets[k + 1]], polys[m])


def test_camera_looking_away_sees_nothing() -> None:
    cam = broadcast_cameras(1)[0]
    pan, tilt, roll = cam.pan_tilt_roll
    away = Camera.from_pan_tilt_roll(pan, 180 - tilt, roll, cam.position, cam.fx)  # looking at the sky
    assert project_polylines(away) == {}


def test_a_marking_between_two_samples_is_not_predicted() -> None:
    """A close-up of the middle of a goal post (between the samples at 0.9 m and 2.44 m): not predicted."""
    top = np.array([-52.5, 3.66, -1.7])  # a point on the left goal's left post between two samples
    cam = Camera.from_pan_tilt_roll(90.0, 90.0, 0.0, top + np.array([-3.0, 0.0, 0.0]), 8000.0)
    uv, _ = cam.project(top[None])
    assert 0 <= uv[0, 0] < W and 0 <= uv[0, 1] < H  # the post crosses the image...
    assert Marking.GOAL_LEFT_POST_LEFT not in project_polylines(cam)  # ...but no sample lands in it


@pytest.mark.parametrize("wh", [(960, 540), (1280, 720)])
def test_other_resolutions(wh: tuple[int, int]) -> None:
    cam = broadcast_cameras(1)[0].rescaled(wh)
    mine, ref = project_polylines(cam, wh), _walk(cam, *wh)
    assert list(mine) == list(ref)
    for m in ref:
        np.testing.assert_allclose(mine[m], ref[m], atol=1e-9)
