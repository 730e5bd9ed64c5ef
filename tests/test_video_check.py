"""The image check of stabilised video cameras, on synthetic frames whose cameras are known."""

from __future__ import annotations

import numpy as np

from pitchcal.camera import Camera
from pitchcal.evidence import projected_samples
from pitchcal.synth import render_frame
from pitchcal.video import FrameCalibration, StableFrame, check_with_images


def _frames(n: int) -> list:
    out = []
    for i in range(40):
        f = render_frame(990001, i)
        if f.view == "broadcast" and len(projected_samples(f.camera, (960, 540), 6.0)) > 150:
            out.append(f)
        if len(out) == n:
            break
    return out


def _turned(camera: Camera, pan_deg: float) -> Camera:
    pan, tilt, roll = camera.pan_tilt_roll
    return Camera.from_pan_tilt_roll(pan + pan_deg, tilt, roll, camera.position, camera.fx, camera.image_wh)


def test_filled_camera_off_the_markings_becomes_null_and_a_good_one_stays() -> None:
    good, bad = _frames(2)
    frames = [
        StableFrame(0, None, _turned(bad.camera, 12.0), 0.3, 0, "filled"),  # markings drawn beside the real ones
        StableFrame(1, None, good.camera, 0.4, 0, "filled"),
    ]
    results = [FrameCalibration(0, None, 0.0, None, "TOO_FEW_POINTS"), FrameCalibration(1, None, 0.0, None, "TOO_FEW_POINTS")]
    out, summary = check_with_images(frames, results, [(0, bad.image), (1, good.image)], (960, 540))
    assert out[0].camera is None and out[0].source == "none" and "off the markings" in str(out[0].reason)
    assert out[1].camera is good.camera and out[1].source == "filled"
    assert summary.to_dict() == {"checked": 2, "replaced": 0, "dropped": 1, "parameter_shots": []}


def test_a_stabilised_camera_worse_than_the_frames_own_gives_way() -> None:
    (f,) = _frames(1)
    pan = np.degrees(8.0 / f.camera.fx)  # ~8 px off
    smoothed = _turned(f.camera, pan)
    frames = [StableFrame(0, None, smoothed, 0.8, 0, "measured")]
    results = [FrameCalibration(0, f.camera, 0.9, None, None)]
    out, summary = check_with_images(frames, results, [(0, f.image)], (960, 540))
    assert out[0].camera is f.camera and "own camera fits better" in str(out[0].reason)
    assert summary.replaced == 1
    # the other way round (the stabilised camera is the right one) nothing changes
    frames = [StableFrame(0, None, f.camera, 0.8, 0, "measured")]
    results = [FrameCalibration(0, smoothed, 0.9, None, None)]
    out, summary = check_with_images(frames, results, [(0, f.image)], (960, 540))
    assert out[0].camera is f.camera and summary.replaced == 0


def test_frames_without_an_image_or_a_camera_are_kept() -> None:
    (f,) = _frames(1)
    frames = [StableFrame(0, None, None, 0.0, 0, "none", "no camera"), StableFrame(1, None, f.camera, 0.5, 0, "filled")]
    out, summary = check_with_images(frames, [], [(0, f.image)], (960, 540))
    assert out == frames and summary.checked == 0
