"""The annotator simulation: classes as the metric sees them, clicked points exactly on the projected markings."""

from __future__ import annotations

import numpy as np
import pytest

from factories import broadcast_cameras
from pitchcal.pitch import LINE_MODEL_CLASSES, SOCCERNET_PITCH, Marking
from pitchcal.polylines import project_polylines
from pitchcal.synth.annotator import simulate_annotation, true_keypoints, true_lines

W, H = 960, 540
CAMS = broadcast_cameras(20)


def _pixels(ann: dict, name: str) -> np.ndarray:
    return np.array([[p["x"] * (W - 1), p["y"] * (H - 1)] for p in ann[name]])


def _ray_line_distance(cam, uv: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (m) between each pixel's viewing ray and the infinite 3D line through a, b."""
    rays = cam.pixel_rays(uv)
    d2 = (b - a) / np.linalg.norm(b - a)
    n = np.cross(rays, d2)
    return np.abs((a - cam.position) @ n.T) / np.linalg.norm(n, axis=1)


@pytest.mark.parametrize("ci", range(len(CAMS)))
def test_classes_match_metric_and_points_lie_on_markings(ci: int) -> None:
    cam = CAMS[ci]
    ann = simulate_annotation(cam, (W, H), np.random.default_rng(ci))
    polys = project_polylines(cam, (W, H))
    assert set(ann) == {m.value for m in polys}
    assert ann, "every fixture camera sees some markings"
    for name in ann:
        m = Marking(name)
        uv = _pixels(ann, name)
        assert np.all(np.isfinite(uv))
        if m.is_conic:
            c = SOCCERNET_PITCH.circles[m]
            assert 1 <= len(uv) <= 20
            assert len(uv) >= min(5, len(polys[m]))
            world = cam.image_to_pitch(uv)
            r = np.hypot(world[:, 0] - c.centre[0], world[:, 1] - c.centre[1])
            np.testing.assert_allclose(r, c.radius, atol=0.02)
        else:
            a, b = SOCCERNET_PITCH.segments[m]
            dist = _ray_line_distance(cam, uv, a, b)
            depth = np.linalg.norm(cam.image_to_pitch(uv)[:, :2] - cam.position[:2], axis=1)
            depth = np.where(np.isfinite(depth), depth, 100.0)
            assert np.all(dist < 1e-4 * np.maximum(depth, 10)), (name, dist.max())
            # the two extremities are the ends of the visible polyline
            tl = true_lines(cam, (W, H))[list(LINE_MODEL_CLASSES).index(m)]
            if len(uv) >= 2 and np.all(np.isfinite(tl)):
                ends = {tuple(np.round(uv[0], 3)), tuple(np.round(uv[-1], 3))}
                assert ends == {tuple(np.round(tl[0], 3)), tuple(np.round(tl[1], 3))}


def test_reproducible_and_noise_level() -> None:
    cam = CAMS[0]
    a1 = simulate_annotation(cam, rng=np.random.default_rng(5))
    a2 = simulate_annotation(cam, rng=np.random.default_rng(5))
    assert a1 == a2
    clean = simulate_annotation(cam, rng=np.random.default_rng(5))
    noisy = simulate_annotation(cam, rng=np.random.default_rng(5), noise_px=2.0)
    diffs = np.concatenate(
        [(_pixels(noisy, k) - _pixels(clean, k)).ravel() for k in clean if not Marking(k).is_conic]
    )
    assert 1.0 < float(np.std(diffs)) < 3.0


def test_occlusion_never_removes_a_class() -> None:
    for ci, cam in enumerate(CAMS[:8]):
        full = simulate_annotation(cam, rng=np.random.default_rng(ci))
        occ = simulate_annotation(
            cam, rng=np.random.default_rng(ci), occluded=lambda uv: np.ones(len(uv), dtype=bool)
        )
        assert set(full) == set(occ)
        for k in occ:
            if Marking(k).is_conic:
                assert len(occ[k]) == min(2, len(full[k]))
            else:
                assert len(occ[k]) == min(2, len(full[k]))
                assert occ[k][0] == full[k][0] and occ[k][-1] == full[k][-1]


def test_true_keypoints_and_lines() -> None:
    cam = CAMS[1]
    kp = true_keypoints(cam, (W, H))
    uv, front = cam.project(SOCCERNET_PITCH.keypoints)
    ok = np.isfinite(kp[:, 0])
    assert ok.sum() >= 4
    np.testing.assert_allclose(kp[ok], uv[ok])
    assert np.all((kp[ok] >= -3) & (kp[ok] <= np.array([W + 2, H + 2])))
    outside = ~ok & front
    assert np.all(
        (uv[outside, 0] < -3) | (uv[outside, 0] > W + 2) | (uv[outside, 1] < -3) | (uv[outside, 1] > H + 2)
    )
    lines = true_lines(cam, (W, H))
    assert lines.shape == (23, 2, 2)
    polys = project_polylines(cam, (W, H))
    for i, m in enumerate(LINE_MODEL_CLASSES):
        assert np.isfinite(lines[i]).all() == (m in polys and len(polys[m]) >= 2)
