"""The ground stabiliser: pitch-image smoothing, the image's verdict between alternating modes, the timeline."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from _video_helpers import WH, gt_sequence, per_frame_results
from pitchcal.video import FrameCalibration, StableFrame, VideoConfig, second_difference_px, stabilise
from pitchcal.video import view_displacement_px as shift
from pitchcal.video.ground import alignment_weights, smooth_points


def test_smooth_points_keeps_a_quadratic_track():
    t = np.arange(30.0)
    uv = np.stack([np.stack([5 + 2 * t + 0.1 * t**2, 3 - t], -1)] * 4, 1)  # (T, 4, 2)
    sm, sup = smooth_points(uv, np.ones(30), 8)
    assert (sup > 0).all()
    assert np.allclose(sm[2:-2], uv[2:-2], atol=1e-6)  # two frames each side: the quadratic is exact
    assert np.abs(sm - uv).max() < 1.0  # the ends: a local line


def _smoothed_by_definition(uv, w, win, degree):
    """smooth_points point by point: the tricube-weighted polynomial fit over the frame's window, evaluated at it."""
    t_n, p_n = uv.shape[:2]
    out = np.full((t_n, p_n, 2), np.nan)
    for t in range(t_n):
        for p in range(p_n):
            os_, ws = [], []
            for o in range(-int(win[t]), int(win[t]) + 1):
                if 0 <= t + o < t_n and np.isfinite(uv[t + o, p]).all() and w[t + o] > 0:
                    os_.append(o)
                    ws.append((1 - abs(o / (win[t] + 1)) ** 3) ** 3 * w[t + o])
            if not os_:
                continue
            o, k = np.array(os_), np.array(ws)
            left, right = (o < 0).sum(), (o > 0).sum()
            deg = 2 if left >= 2 and right >= 2 and degree >= 2 else 1 if left + right >= 2 else 0
            u = o / (win[t] + 1)
            a = np.vander(u, deg + 1, increasing=True) * np.sqrt(k)[:, None]
            coef = np.linalg.lstsq(a, uv[t + o, p] * np.sqrt(k)[:, None], rcond=None)[0]
            out[t, p] = coef[0]
    return out


@pytest.mark.parametrize("degree", [1, 2])
def test_smooth_points_is_the_local_weighted_fit_point_by_point(degree):
    """The moments summed over sliding windows and the closed-form quadratic give each point's weighted fit over its
    frame's own window: quadratic, line or mean as its neighbours allow, NaN without any (gaps, zero weights)."""
    rng = np.random.default_rng(7)
    t_n, p_n = 25, 6
    uv = rng.normal(size=(t_n, p_n, 2)) * 40 + 200
    uv[rng.random((t_n, p_n)) < 0.35] = np.nan
    uv[5:12, 0] = np.nan  # a gap longer than a narrow window
    w = rng.uniform(0.2, 1.0, t_n)
    w[[3, 17]] = 0.0
    win = np.where(rng.random(t_n) < 0.4, 2.0, 5.0)
    sm, sup = smooth_points(uv, w, win, degree)
    ref = _smoothed_by_definition(uv, w, win, degree)
    assert np.array_equal(np.isnan(sm), np.isnan(ref)) and np.isnan(ref).any() and np.isfinite(ref).any()
    assert np.nanmax(np.abs(sm - ref)) < 1e-8
    assert np.array_equal(sup > 0, np.isfinite(ref).all(-1))


def test_fit_camera_is_the_fit_with_scipys_own_differences():
    """The batched Jacobian takes SciPy's '2-point' steps: the same camera as SciPy's differences, and the truth
    back from a distorted, shifted start."""
    from scipy.optimize import least_squares

    from pitchcal.video.ground import _PRIOR, _camera_at, fit_camera, ground_grid

    cams, _ = gt_sequence(2, shots=((0.0, 50.0, -14.0, 8.0),))
    truth = replace(cams[1], distortion=np.r_[0.05, 0.01, np.zeros(10)])
    start = replace(cams[0], distortion=np.r_[0.02, 0.01, np.zeros(10)])
    world = ground_grid(8.0)
    target = truth.pitch_to_image(world)
    keep = np.isfinite(target).all(1) & (target[:, 0] > 0) & (target[:, 0] < WH[0]) & (target[:, 1] > 0) & (target[:, 1] < WH[1])
    world, target = world[keep], target[keep]
    cam, err = fit_camera(start, world, target)

    def res(x):
        r = np.nan_to_num(_camera_at(start, x).pitch_to_image(world) - target, nan=1e3).ravel()
        return np.concatenate([r, _PRIOR * x])

    ref = _camera_at(start, least_squares(res, np.zeros(8), method="lm", max_nfev=200, x_scale=1.0 / _PRIOR).x)
    assert np.abs(cam.pitch_to_image(world) - ref.pitch_to_image(world)).max() < 1e-6
    assert err < 0.5 and cam.distortion[0] == pytest.approx(0.05, abs=0.02)


def test_alignment_weights_favour_the_better_fitting_frames():
    res = [FrameCalibration(i, None, 0.5) for i in range(4)]
    assert (alignment_weights(res, 8, 0.04) == 1).all()  # no camera, no share: confidences only
    cams, _ = gt_sequence(4, shots=((0.0, 50.0, -14.0, 8.0),))
    res = [FrameCalibration(i, c, 0.5, on_marking=a) for i, (c, a) in enumerate(zip(cams, (0.9, 0.86, 0.9, None), strict=True))]
    w = alignment_weights(res, 8, 0.04)
    assert w[0] == w[2] == w[3] == 1.0 and w[1] == pytest.approx(np.exp(-1.0))


def test_alternating_modes_follow_the_one_on_the_markings():
    """Per-frame cameras alternating between the truth and a 1.5 % zoomed-in mode (as the lens / zoom trade-off
    of real footage does): the stabilised track follows the frames whose markings fit better, smoothly."""
    cams, sid = gt_sequence(40, shots=((0.0, 50.0, -14.0, 8.0),))
    res = []
    for i, c in enumerate(cams):
        mode = c if i % 2 == 0 else replace(c, fx=c.fx * 1.015, fy=c.fy * 1.015)
        res.append(FrameCalibration(i, mode, 0.8, None, on_marking=0.9 if i % 2 == 0 else 0.8))
    assert np.median([shift(cams[i], res[i].camera, WH) for i in range(1, 40, 2)]) > 3.0
    frames, shots = stabilise(res, None, WH)
    mixed, _ = stabilise(res, None, WH, VideoConfig(ground_alignment_scale=0.0))
    err = [shift(cams[i], f.camera, WH) for i, f in enumerate(frames)]
    err_mixed = [shift(cams[i], f.camera, WH) for i, f in enumerate(mixed)]
    assert shots[0].smoothing == "ground"
    assert np.median(err) < 0.3 < np.median(err_mixed)  # averaging the modes draws a pitch between them
    j = second_difference_px([f.camera for f in frames], sid, WH)
    j_raw = second_difference_px([r.camera for r in res], sid, WH)
    assert np.nanpercentile(j, 90) < 0.1 * np.nanpercentile(j_raw, 90)
    assert all(isinstance(f.alternative, StableFrame) for f in frames)  # the check may still pick that track


def test_ground_track_is_smoother_than_the_per_frame_cameras():
    cams, sid = gt_sequence(50, shots=((0.0, 50.0, -14.0, 8.0),))
    res = per_frame_results(cams, seed=2, miss=0.0)
    frames, _ = stabilise(res, None, WH)
    j = second_difference_px([f.camera for f in frames], sid, WH)
    j_raw = second_difference_px([r.camera for r in res], sid, WH)
    assert np.nanpercentile(j, 90) < 0.5 * np.nanpercentile(j_raw, 90)
    assert np.median([shift(cams[i], f.camera, WH) for i, f in enumerate(frames)]) < np.median(
        [shift(cams[i], r.camera, WH) for i, r in enumerate(res)]
    )


def test_timeline_png(tmp_path):
    pytest.importorskip("matplotlib")
    from pitchcal.video.timeline import write_timeline

    cams, sid = gt_sequence(20, shots=((0.0, 50.0, -14.0, 8.0),))
    res = per_frame_results(cams, seed=4, miss=0.2)
    frames, shots = stabilise(res, None, WH)
    assert write_timeline(tmp_path / "timeline.png", frames, res, shots, WH, 25.0)
    assert (tmp_path / "timeline.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
