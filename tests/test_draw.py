"""Overlays and minimaps: the drawn pixels are where the geometry says."""

from __future__ import annotations

import numpy as np

from factories import broadcast_cameras
from pitchcal.draw import (
    Minimap,
    MinimapStyle,
    draw_keypoints,
    draw_pitch_overlay,
    projected_pitch,
    view_footprint,
)
from pitchcal.pitch import Marking
from pitchcal.polylines import project_polylines

WH = (960, 540)


def _blank() -> np.ndarray:
    return np.zeros((WH[1], WH[0], 3), np.uint8)


def test_overlay_draws_on_the_projected_markings():
    for cam in broadcast_cameras(10):
        img = draw_pitch_overlay(_blank(), cam, color=(0, 255, 0), thickness=1)
        drawn = img[:, :, 1] > 0
        assert drawn.any()
        # every metric polyline sample inside the image is within 2 px of a drawn pixel
        ys, xs = np.nonzero(drawn)
        pts = np.column_stack([xs, ys]).astype(float)
        for marking, poly in project_polylines(cam, WH).items():
            if marking.value.startswith("Goal"):
                continue
            for p in poly[:: max(1, len(poly) // 5)]:
                assert np.min(np.linalg.norm(pts - p, axis=1)) < 2.5, marking


def test_overlay_curves_with_distortion_and_keeps_input():
    cam = broadcast_cameras(3)[1]
    rc2 = (cam.cx / cam.fx) ** 2 + (cam.cy / cam.fy) ** 2
    dist = cam.with_distortion([-0.1 / rc2] + [0.0] * 11)  # the image corner moves in by 10 %
    a = projected_pitch(cam, WH)
    b = projected_pitch(dist, WH)
    assert a and b
    # a straight marking stays straight without distortion and bends with it
    m = next(k for k in a if k in b and not k.is_conic and len(a[k][0]) > 20)

    def bend(poly):
        d = poly - poly[0]
        u = (poly[-1] - poly[0]) / np.linalg.norm(poly[-1] - poly[0])
        return np.max(np.abs(d[:, 0] * u[1] - d[:, 1] * u[0]))

    assert bend(a[m][0]) < 0.5 and bend(b[m][0]) > 1.0
    src = _blank()
    draw_pitch_overlay(src, dist)
    assert not src.any()


def test_camera_facing_the_sky_draws_nothing():
    cam = broadcast_cameras(1)[0]
    from pitchcal.camera import Camera

    up = Camera.from_pan_tilt_roll(0.0, 170.0, 0.0, cam.position, cam.fx)  # looking up
    assert projected_pitch(up, WH) == {}
    assert not draw_pitch_overlay(_blank(), up).any()


def test_keypoints_drawn_at_their_pixels():
    kp = np.full((57, 3), np.nan)
    kp[3] = [100.0, 200.0, 0.9]
    img = draw_keypoints(_blank(), kp, color=(0, 0, 255), radius=3)
    assert img[200, 100, 2] == 255 and (img[:, :, 2] > 0).sum() < 60


def test_minimap_maps_metres_to_pixels():
    mm = Minimap(style=MinimapStyle(px_per_m=10.0, margin_m=5.0))
    assert mm.size_wh == (1150, 780)
    assert np.allclose(
        mm.to_px([[0.0, 0.0], [-52.5, -34.0], [52.5, 34.0]]), [[575, 390], [50, 50], [1100, 730]]
    )
    img = mm.draw(points_m=[[0.0, 10.0], [20.0, -10.0], [np.nan, 0.0]], groups=["a", "b", "a"])
    a, b = mm.to_px([[0.0, 10.0], [20.0, -10.0]]).round().astype(int)
    assert tuple(img[a[1], a[0]]) != tuple(img[b[1], b[0]])  # two teams, two colours
    assert tuple(img[a[1], a[0]]) != tuple(mm.blank()[a[1], a[0]])


def test_view_footprint_contains_the_image_centre_ground_point():
    import cv2

    for cam in broadcast_cameras(10):
        poly = view_footprint(cam, WH)
        assert poly is not None
        centre = cam.image_to_pitch([[480.0, 400.0]])[0, :2]
        inside = cv2.pointPolygonTest(poly.astype(np.float32), (float(centre[0]), float(centre[1])), False)
        assert inside >= 0
        # a pixel's ground point near the bottom border is on the polygon's boundary region
        assert np.min(np.linalg.norm(poly - cam.image_to_pitch([[480.0, 539.0]])[0, :2], axis=1)) < 5.0


def test_minimap_with_camera_shades_the_view():
    cam = broadcast_cameras(1)[0]
    mm = Minimap()
    img = mm.draw(cam)
    centre = cam.image_to_pitch([[480.0, 400.0]])[0, :2]
    q = mm.to_px([centre]).round().astype(int)[0]
    assert tuple(img[q[1], q[0]]) != tuple(mm.blank()[q[1], q[0]])
    _ = Marking  # the pitch model is the one drawn
