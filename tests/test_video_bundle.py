"""The video bundle adjustment projects with the one projection rule: a point behind a camera is no pixel."""

from __future__ import annotations

import numpy as np

from factories import broadcast_cameras
from pitchcal.pitch import SOCCERNET_PITCH
from pitchcal.video.bundle import bundle_adjust_shot


def _observations(cams, rng):  # type: ignore[no-untyped-def]
    obs = []
    for cam in cams:
        world = SOCCERNET_PITCH.keypoints
        uv, front = cam.project(world)
        ok = front & np.isfinite(uv).all(axis=1) & (uv[:, 0] > 0) & (uv[:, 0] < 959) & (uv[:, 1] > 0)
        ok &= uv[:, 1] < 539
        obs.append((world[ok], uv[ok] + rng.normal(0, 0.5, (ok.sum(), 2)), np.ones(ok.sum())))
    return obs


def test_behind_the_camera_observation_pulls_nothing() -> None:
    """An observation whose world point lies behind the camera costs a constant (no pixel exists), so the
    adjusted shot still fits the points in view as the shot without it does."""
    cam = broadcast_cameras(1)[0]
    cams = [cam, cam]
    rng = np.random.default_rng(0)
    obs = _observations(cams, rng)
    behind = cam.position + 30.0 * (cam.position - np.array([0.0, 0.0, 0.0])) / np.linalg.norm(cam.position)
    assert not cam.project(behind[None])[1][0]
    bad = [(np.vstack([w, behind]), np.vstack([p, [480.0, 270.0]]), np.append(c, 1.0)) for w, p, c in obs]
    c0, cams0, _ = bundle_adjust_shot(cams, obs, cam.position, cam.distortion)
    c1, cams1, res1 = bundle_adjust_shot(cams, bad, cam.position, cam.distortion)
    assert np.all(np.isfinite(res1))
    for a, b, (w, p, _) in zip(cams0, cams1, obs, strict=True):
        ua, _ = a.project(w)
        ub, _ = b.project(w)
        assert np.median(np.linalg.norm(ub - p, axis=1)) < 1.0  # the points in view still fit
        assert np.max(np.linalg.norm(ua - ub, axis=1)) < 2.0
