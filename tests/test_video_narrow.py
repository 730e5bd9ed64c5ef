"""The ground smoother narrowed where the image check prefers the per-frame cameras (pitchcal.video.narrow)."""

from __future__ import annotations

import numpy as np
import pytest

from _video_helpers import WH, per_frame_results, render
from pitchcal.camera import Camera
from pitchcal.video import (
    VideoConfig,
    check_with_evidence,
    narrowed_frames,
    restabilise_ground,
    second_difference_px,
    stabilise,
    stabilise_checked,
    stabilise_shot,
)
from pitchcal.video import view_displacement_px as shift
from pitchcal.video.check import check_evidence
from pitchcal.video.ground import ground_window, smooth_points


def test_per_frame_windows_equal_to_one_window_give_the_same_track() -> None:
    rng = np.random.default_rng(0)
    uv = rng.normal(0, 5, (30, 4, 2)) + np.arange(30)[:, None, None]
    uv[7, 1] = np.nan
    w = rng.uniform(0.2, 1.0, 30)
    a, sa = smooth_points(uv, w, 8)
    b, sb = smooth_points(uv, w, np.full(30, 8.0))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(sa, sb)


def test_a_narrower_window_follows_a_sudden_turn() -> None:
    t = np.arange(40.0)
    track = np.where(t < 20, 0.0, 6.0 * (t - 20))  # still, then moving at 6 px a frame
    uv = np.stack([track, np.zeros(40)], -1)[:, None, :]
    wide, _ = smooth_points(uv, np.ones(40), 8)
    cfg = VideoConfig()
    win = ground_window(cfg, narrowed_frames(40, [20], cfg))
    assert isinstance(win, np.ndarray) and win[12] == win[28] == 4.0 and win[11] == win[29] == 8.0
    assert ground_window(cfg, np.zeros(40, bool)) == 8
    narrow, _ = smooth_points(uv, np.ones(40), win)
    err_wide, err_narrow = np.abs(wide[:, 0, 0] - track), np.abs(narrow[:, 0, 0] - track)
    assert err_narrow[16:25].max() < 0.6 * err_wide[16:25].max()
    np.testing.assert_allclose(narrow[:8, 0, 0], wide[:8, 0, 0])  # far from the turn: as before


def _whip_pan(n: int = 60) -> list[Camera]:
    """A main camera that pans slowly, then 10 degrees in about a second around frame 30."""
    t = np.arange(n)
    pan = 8 + 0.05 * t + 10.0 / (1 + np.exp(-(t - 30) / 2.0))
    return [Camera.from_pan_tilt_roll(p, 75.0, 0.0, [0.0, 50.0, -14.0], 1600.0) for p in pan]


def test_the_narrowed_ground_track_follows_a_whip_pan() -> None:
    cams = _whip_pan()
    res = per_frame_results(cams, seed=3, miss=0.0, noise_px=1.0)
    sid = [0] * len(cams)
    true_j = second_difference_px(cams, sid, WH)
    cfg = VideoConfig()
    out = {}
    for key, narrow in (("wide", None), ("narrow", narrowed_frames(len(cams), [30], cfg))):
        frames, shot = stabilise_shot(res, WH, cfg, narrow=narrow)
        assert shot.smoothing == "ground"
        excess = np.abs(second_difference_px([f.camera for f in frames], sid, WH) - true_j)  # beyond the pan's own
        err = [shift(cams[i], frames[i].camera, WH) for i in range(22, 39)]
        out[key] = (shot.outliers, float(np.nanpercentile(excess, 90)), max(err))
    assert out["wide"][0] >= 5 and out["wide"][2] > 20.0  # the wide smoother lags: the whip's frames are outliers
    assert out["narrow"][0] == 0 and out["narrow"][2] < 3.0
    assert out["narrow"][1] < 0.2 * out["wide"][1]


def test_the_ground_step_run_again_around_the_narrowed_frames_is_stabilising_the_shot_again() -> None:
    """restabilise_ground reruns the ground step on the parameter track, over the narrowed frames and their
    context only: it gives what stabilising the whole shot again gives, within a fifth of a pixel, and leaves
    the frames outside that context as they were."""
    cams = _whip_pan(150)  # a long shot: the context of the narrowed frames ends inside it
    res = per_frame_results(cams, seed=3, miss=0.1, noise_px=1.0)
    cfg = VideoConfig()
    narrow = narrowed_frames(len(cams), [30], cfg)
    frames, shot = stabilise_shot(res, WH, cfg)
    again, shot_again, taken = restabilise_ground(res, frames, shot, WH, cfg, narrow)
    full, shot_full = stabilise_shot(res, WH, cfg, narrow=narrow)
    assert taken is not None and taken[narrow].all() and not taken[60:].any()
    assert shot_full.outliers < shot.outliers  # narrowing changed the shot
    assert max(shift(a.camera, b.camera, WH) for a, b in zip(again, full, strict=True)) < 0.2
    assert all(again[k] is frames[k] for k in np.flatnonzero(~taken))
    far = [shift(a.camera, b.camera, WH) for a, b in zip(frames[70:], full[70:], strict=True)]
    assert max(far) < 0.01  # far from the whip, stabilising the whole shot again gives the first pass
    assert shot_again.outliers == sum(f.reason == "outlier" for f in again)


@pytest.fixture(scope="module")
def whip_pan() -> tuple[list[Camera], list, list]:
    """The whip pan's per-frame cameras from noisy keypoints, and the evidence of frames drawn with the truth."""
    cams = _whip_pan()
    res = per_frame_results(cams, seed=3, miss=0.0, noise_px=1.0)
    evidence = [(i, check_evidence(render(c, seed=i))) for i, c in enumerate(cams)]
    return cams, res, evidence


def test_a_shot_the_check_gives_the_parameter_track_is_not_narrowed(whip_pan) -> None:
    """There the tripod model's parameter track fits the markings best; it is not narrowed (on synthetic tripod
    sequences that cost accuracy), and the result is the plain stabilise-and-check one."""
    cams, res, evidence = whip_pan
    frames, shots, summary = stabilise_checked(res, None, WH, lambda wanted: iter(evidence))
    plain, plain_shots = stabilise(res, None, WH)
    plain, plain_summary = check_with_evidence(plain, res, evidence, WH)
    assert summary.parameter_shots == [0] and summary.replaced > 0 and shots[0].narrowed == 0
    assert summary.to_dict() == plain_summary.to_dict()
    assert max(shift(a.camera, b.camera, WH) for a, b in zip(frames, plain, strict=True)) < 1e-9
    assert shots[0].to_dict(list(range(60)))["narrowed"] == 0


def test_narrowing_off_is_the_plain_stabilise_and_check(whip_pan) -> None:
    cams, res, evidence = whip_pan
    frames, shots, summary = stabilise_checked(res, None, WH, lambda wanted: iter(evidence), VideoConfig(narrow_window=0))
    plain, _ = stabilise(res, None, WH)
    plain, plain_summary = check_with_evidence(plain, res, evidence, WH)
    assert summary.replaced_frames == plain_summary.replaced_frames
    assert max(shift(a.camera, b.camera, WH) for a, b in zip(frames, plain, strict=True)) < 1e-9
