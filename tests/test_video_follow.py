"""Keyframes: the model on some frames, the camera followed on the marking pixels in between."""

from __future__ import annotations

import json

import numpy as np

from _video_helpers import WH, OracleDetector, gt_sequence, write_video
from pitchcal.pipeline import Calibrator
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


def test_followed_frames_keep_the_keyframes_lens(tmp_path):
    """A narrow view cannot tell k1 from the focal length: a followed frame keeps its keyframe's k1 (on a real
    zoomed-in view a free k1 drifted from 0 to 2.5 within seven followed frames)."""
    cams, _ = gt_sequence(12, shots=((0.0, 50.0, -14.0, 8.0),))
    path = write_video(tmp_path / "lens.mp4", cams)
    lens = np.r_[0.2, np.zeros(11)]  # the model's k1, a little off the true 0
    res = [FrameCalibration(i, c.with_distortion(lens), 0.9, None, None, on_marking=0.9) for i, c in enumerate(cams)]
    k1 = {}
    for hold in (True, False):
        oracle = OracleDetector(res)
        det = KeyframeDetector(oracle, FollowConfig(every=6, hold_lens=hold))
        out = []
        for _, _, img in iter_video(path):
            out += det([img])
        followed = [r for i, r in enumerate(out) if i not in oracle.seen]
        assert followed and all(r.camera is not None for r in followed)
        k1[hold] = np.array([float(r.camera.distortion[0]) for r in followed])
        if hold:
            assert np.median([shift(cams[i], out[i].camera, WH) for i in range(12) if i not in oracle.seen]) < 2.0
    assert np.all(k1[True] == 0.2)
    assert np.any(k1[False] != 0.2)


def test_a_stretch_without_a_pitch_is_sampled_until_the_model_finds_one(tmp_path):
    """After a batch of model frames without a plausible camera the model runs on every 4th frame; the first
    batch where one of those finds a camera goes to the model whole, so no camera is lost where the pitch comes
    back; the skipped frames say why they have none."""
    cams, _ = gt_sequence(40, shots=((0.0, 50.0, -14.0, 8.0),))
    path = write_video(tmp_path / "closeup.mp4", cams)
    res = [FrameCalibration(i, c if i >= 29 else None, 0.9 if i >= 29 else 0.0, None,
                            None if i >= 29 else "TOO_FEW_POINTS", on_marking=0.9 if i >= 29 else None)
           for i, c in enumerate(cams)]  # fmt: skip  # the model finds the pitch from frame 29 on
    oracle = OracleDetector(res)
    summary = process_video(path, tmp_path / "out", oracle, keyframes=FollowConfig(every=8))
    assert sorted(oracle.seen) == [*range(8), 11, 15, 19, 23, *range(24, 32), 39]
    assert summary.keyframes == {"model": 21, "followed": 7, "skipped": 12, "mirror_first": 0}
    assert summary.with_camera_per_frame == 11 and summary.reasons["SKIPPED_NO_PITCH"] == 12
    raw = [json.loads(line) for line in (tmp_path / "out" / "raw.jsonl").read_text().splitlines()][1:]
    assert [r["index"] for r in raw if r["camera"] is not None] == list(range(29, 40))
    assert [r["index"] for r in raw if (r["reason"] or "").startswith("SKIPPED_NO_PITCH")] == [
        8, 9, 10, 12, 13, 14, 16, 17, 18, 20, 21, 22]
    # no_pitch_every=1: the model on every frame of the stretch, as before
    every = OracleDetector(res)
    process_video(path, tmp_path / "out1", every, keyframes=FollowConfig(every=8, no_pitch_every=1))
    assert set(range(32)) <= set(every.seen)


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


def test_a_keyframe_the_model_doubts_is_not_followed(tmp_path):
    """Below ``min_confidence`` the model's cameras are mostly wrong: the next frames go to the model too."""
    cams, _ = gt_sequence(12, shots=((0.0, 50.0, -14.0, 8.0),))
    path = write_video(tmp_path / "doubt.mp4", cams)
    for confidence, model_frames in ((0.05, 12), (0.9, 3)):
        res = [FrameCalibration(i, c, confidence, None, None, on_marking=0.9) for i, c in enumerate(cams)]
        oracle = OracleDetector(res)
        det = KeyframeDetector(oracle, FollowConfig(every=4, min_confidence=0.1))
        for _, _, img in iter_video(path):
            det([img])
        assert det.keyframes == len(oracle.seen) == model_frames


class _TakesEvidence(OracleDetector):
    """The oracle as a detector that is given the pipeline's marking evidence of each frame."""

    takes_evidence = True

    def __init__(self, results: list[FrameCalibration]) -> None:
        super().__init__(results)
        self.evidence: dict[int, object] = {}

    def __call__(self, frames, evidence=None):  # type: ignore[override]
        out = super().__call__(frames)
        assert evidence is not None and len(evidence) == len(frames)
        self.evidence.update({r.index: ev for r, ev in zip(out, evidence, strict=True)})
        return out


def test_each_frames_marking_evidence_is_made_once_and_given_to_the_model(tmp_path, monkeypatch):
    import pitchcal.evidence.markings as markings
    from pitchcal.evidence import to_calibration_frame

    made: list[tuple[int, int]] = []
    real = markings.marking_evidence

    def counted(image, *a, **k):
        made.append(image.shape[:2])
        return real(image, *a, **k)

    # the follower makes its own through check_evidence, which is frame_evidence
    monkeypatch.setattr(markings, "marking_evidence", counted)
    cams, _ = gt_sequence(12, shots=((0.0, 50.0, -14.0, 8.0),))
    path = write_video(tmp_path / "pan.mp4", cams)
    oracle = _TakesEvidence([FrameCalibration(i, c, 0.9, None, None, on_marking=0.9) for i, c in enumerate(cams)])
    summary = process_video(path, tmp_path / "out", oracle, keyframes=FollowConfig(every=4), batch=4)
    assert summary.keyframes == {"model": 3, "followed": 9, "skipped": 0, "mirror_first": 0}
    assert len(made) == 12  # following, the image check and the model's frames share one evidence each
    frames = [img for _, _, img in iter_video(path)]
    for i, ev in oracle.evidence.items():
        expect = real(to_calibration_frame(frames[i]))
        assert ev.threshold == expect.threshold and np.array_equal(ev.strength, expect.strength)


def test_keyframes_are_the_default_of_the_cli_and_the_python_api():
    import inspect

    from pitchcal.cli.video_cmd import video_cmd
    from pitchcal.players import calibrate_video

    assert inspect.signature(video_cmd).parameters["keyframes"].default.default == FollowConfig.every == 8
    assert inspect.signature(calibrate_video).parameters["keyframes"].default == FollowConfig.every


class _Concurrent(OracleDetector):
    """The oracle as a detector that may be called from two threads at once (as the Calibrator's is)."""

    concurrent = True

    def __init__(self, results: list[FrameCalibration]) -> None:
        super().__init__(results)
        self.calls: list[tuple[str, list[int]]] = []

    def __call__(self, frames):  # type: ignore[override]
        import threading

        out = super().__call__(frames)
        self.calls.append((threading.current_thread().name, [r.index for r in out]))
        return out


def test_a_stretch_without_a_camera_goes_to_the_model_as_one_batch_in_two_threads(tmp_path):
    """After a frame with no camera to follow, the whole next batch is keyframes; its model call is split in two
    halves, one in a second thread (one half's model pass overlaps the other's calibration), the results in
    order."""
    cams, _ = gt_sequence(16, shots=((0.0, 50.0, -14.0, 8.0),))
    path = write_video(tmp_path / "lost.mp4", cams)
    res = [FrameCalibration(i, c if i >= 8 else None, 0.9 if i >= 8 else 0.0, None, None if i >= 8 else "TOO_FEW_POINTS",
                            on_marking=0.9 if i >= 8 else None) for i, c in enumerate(cams)]  # fmt: skip
    oracle = _Concurrent(res)
    det = KeyframeDetector(oracle, FollowConfig(every=8, no_pitch_every=1))  # not sampled (the test above)
    frames = [img for _, _, img in iter_video(path)]
    first = det(frames[:8])
    assert [r.index for r in first] == list(range(8))
    assert oracle.calls[0][1] == [0] and sorted(ix for _, ix in oracle.calls[1:]) == [[1, 2, 3, 4], [5, 6, 7]]
    oracle.calls.clear()
    second = det(frames[8:])  # frame 7 had no camera: all eight are keyframes, in one split call
    assert [r.index for r in second] == list(range(8, 16)) and det.followed == 0
    assert sorted(ix for _, ix in oracle.calls) == [[8, 9, 10, 11], [12, 13, 14, 15]]
    assert len({name for name, _ in oracle.calls}) == 2


def test_the_follower_takes_the_pipelines_signatures(tmp_path, monkeypatch):
    """Given the frames' cut signatures (the video pipeline makes them for raw.jsonl), the follower does not make
    them again, and schedules the same keyframes with the same results; a cut in the signatures makes a keyframe."""
    import pitchcal.video.follow as follow
    from pitchcal.video.cuts import frame_signature

    cams, _ = gt_sequence(12, shots=((0.0, 50.0, -14.0, 8.0),))
    path = write_video(tmp_path / "sig.mp4", cams)
    imgs = [img for _, _, img in iter_video(path)]
    truth = [FrameCalibration(i, c, 0.9, None, None, on_marking=0.9) for i, c in enumerate(cams)]
    own = KeyframeDetector(OracleDetector(truth), FollowConfig(every=6))
    want = own(imgs[:6]) + own(imgs[6:])
    sigs = [frame_signature(im) for im in imgs]

    def no_signature(_img):
        raise AssertionError("signature made again")

    monkeypatch.setattr(follow, "frame_signature", no_signature)
    oracle = OracleDetector(truth)
    given = KeyframeDetector(oracle, FollowConfig(every=6))
    got = given(imgs[:6], None, sigs[:6]) + given(imgs[6:], None, sigs[6:])
    assert [r.to_record() for r in got] == [r.to_record() for r in want]
    assert (given.keyframes, given.followed) == (own.keyframes, own.followed)
    cut = KeyframeDetector(OracleDetector(truth), FollowConfig(every=6))
    jumped = [*sigs[:3], *(s + 10.0 for s in sigs[3:6])]
    cut(imgs[:6], None, jumped)
    assert cut.keyframes == 2  # the first frame and the cut at frame 3


class _DoubtingOracle(OracleDetector):
    """An oracle that judges its results as a Calibrator with ``flip_below`` 0.9 does (``in_doubt``) and records
    which calls were told to expect doubt (``mirror_first``)."""

    in_doubt = Calibrator(flip_below=0.9).in_doubt

    def __init__(self, results: list[FrameCalibration]) -> None:
        super().__init__(results)
        self.told: list[tuple[list[int], bool]] = []

    def __call__(self, frames: list[np.ndarray], mirror_first: bool = False) -> list[FrameCalibration]:  # type: ignore[override]
        out = super().__call__(frames)
        self.told.append((self.seen[-len(frames):], mirror_first))
        return out


def test_after_eight_doubted_model_frames_the_detector_is_told_to_expect_doubt(tmp_path):
    """Frames 0-15: cameras below flip_below (doubted); 16-19: too few keypoints (not judged, no reset); 20-23: no
    camera for another reason (doubted); from 24 on: confident cameras, which end it. Every frame is a keyframe here
    (a camera below min_confidence is not followed), one at a time."""
    cams, _ = gt_sequence(32, shots=((0.0, 50.0, -14.0, 8.0),))
    path = write_video(tmp_path / "hard.mp4", cams)

    def result(i: int) -> FrameCalibration:
        if i < 16:
            return FrameCalibration(i, cams[i], 0.05, None, None, on_marking=0.5)
        if i < 20:
            return FrameCalibration(i, None, 0.0, None, "TOO_FEW_POINTS")
        if i < 24:
            return FrameCalibration(i, None, 0.0, None, "RMSE_TOO_HIGH")
        return FrameCalibration(i, cams[i], 0.95, None, None, on_marking=0.9)

    oracle = _DoubtingOracle([result(i) for i in range(32)])
    det = KeyframeDetector(oracle, FollowConfig(every=4, no_pitch_after=100))
    for _, _, img in iter_video(path):
        det([img])
    told = {i: first for which, first in oracle.told for i in which}
    assert sorted(told) == [*range(25), 28]  # the model on every frame up to the first confident one, then followed
    assert [i for i in sorted(told) if told[i]] == list(range(8, 25))  # from the 9th doubted frame to the sure one
    assert det.mirror_first == 17
    plain = OracleDetector([result(i) for i in range(32)])  # no in_doubt: never told (and never given the word)
    det = KeyframeDetector(plain, FollowConfig(every=4, no_pitch_after=100))
    for _, _, img in iter_video(path):
        det([img])
    assert det.mirror_first == 0
    never = _DoubtingOracle([result(i) for i in range(32)])
    det = KeyframeDetector(never, FollowConfig(every=4, no_pitch_after=100, mirror_first_after=0))
    for _, _, img in iter_video(path):
        det([img])
    assert not any(first for _, first in never.told)
