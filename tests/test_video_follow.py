"""Keyframes: the model on some frames, the camera followed on the marking pixels in between."""

from __future__ import annotations

import numpy as np

from _video_helpers import WH, OracleDetector, gt_sequence, write_video
from pitchcal.video import FollowConfig, FrameCalibration, KeyframeDetector, iter_video, process_video
from pitchcal.video import view_displacement_px as shift


def test_followed_cameras_track_a_pan_between_keyframes(tmp_path):
    cams, _ = gt_sequence(24, shots=((0.0, 50.0, -14.0, 8.0),))
    path = write_video(tmp_path / "pan.mp4", cams)
    truth = [FrameCalibration(i, c, 0.9, None, None, on_marking=0.9) for i, c in enumerate(cams)]
    oracle = OracleDetector(truth)
    det = KeyframeDetector(oracle, FollowConfig(every=6))
    out = []
    for _, _, img in iter_video(path):
        out += det([img])
    assert det.keyframes + det.followed == 24 and det.keyframes <= 6  # the model on the keyframes only
    assert sorted(set(oracle.seen)) == oracle.seen and 0 in oracle.seen
    followed = [i for i in range(24) if i not in oracle.seen]
    assert all(out[i].camera is not None and out[i].keypoints is None for i in followed)
    # the pan moves the pitch several px a frame; following keeps up (holding the keyframe's camera would not)
    assert np.median([shift(cams[i], out[i].camera, WH) for i in followed]) < 1.5
    held = [shift(cams[i], cams[max(k for k in oracle.seen if k <= i)], WH) for i in followed]
    assert np.median(held) > 3.0


def test_a_frame_without_pitch_is_a_keyframe(tmp_path):
    cams, _ = gt_sequence(12, shots=((0.0, 50.0, -14.0, 8.0),))
    shown = [c if i < 6 else None for i, c in enumerate(cams)]  # grass only from frame 6
    path = write_video(tmp_path / "gone.mp4", shown)
    res = [FrameCalibration(i, c, 0.9, None, None if c else "TOO_FEW_POINTS", on_marking=0.9 if c else None)
           for i, c in enumerate(shown)]  # fmt: skip
    oracle = OracleDetector(res)
    summary = process_video(path, tmp_path / "out", oracle, keyframes=FollowConfig(every=4))
    assert 6 in oracle.seen  # following found no markings there: the model was asked
    assert summary.keyframes is not None and summary.keyframes["model"] == len(oracle.seen)
    assert summary.with_camera_per_frame == 6
