"""Video stabiliser: smoothing against a known sequence, cut detection, gap filling, the mp4 pipeline."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from _video_helpers import WH, OracleDetector, gt_sequence, per_frame_results, render, write_video
from pitchcal.video import (
    FrameCalibration,
    VideoConfig,
    cut_precision_recall,
    detect_cuts,
    frame_signature,
    process_video,
    projected_jitter_px,
    stabilise,
    view_displacement_px,
)


@pytest.fixture(scope="module")
def sequence():
    cams, sid = gt_sequence(50)
    return cams, sid, per_frame_results(cams, seed=1, miss=0.1)


def _err(est, truth):
    return [view_displacement_px(t, e, WH) for t, e in zip(truth, est, strict=True) if e is not None]


def test_smoothing_reduces_jitter_and_error(sequence):
    cams, sid, res = sequence
    frames, shots = stabilise(res, None, WH)
    raw = [r.camera for r in res]
    smooth = [f.camera for f in frames]
    j_raw, j_smooth = projected_jitter_px(raw, cams, WH, sid), projected_jitter_px(smooth, cams, WH, sid)
    assert j_raw > 1.0  # the per-frame fits really jitter
    assert j_smooth < 0.5 * j_raw  # the bar: at least 50 % less
    assert np.median(_err(smooth, cams)) < np.median(_err(raw, cams))
    # one fixed centre per shot, close to the tripod
    assert [s.fixed_centre for s in shots] == [True, True]
    for s, truth in zip(shots, (cams[0].position, cams[-1].position), strict=True):
        assert np.linalg.norm(s.centre - truth) < 1.0


def test_gap_filling_completes_shots(sequence):
    cams, sid, res = sequence
    frames, shots = stabilise(res, None, WH)
    assert len(frames) == len(res)
    assert all(f.camera is not None for f in frames)  # completeness 1.0 inside shots
    filled = [f for f in frames if f.source == "filled"]
    assert len(filled) == sum(r.camera is None for r in res) > 0
    assert all(f.reason == "TOO_FEW_POINTS" for f in filled)
    # the filled cameras are close to the truth (interpolated inside a smooth pan)
    errs = [view_displacement_px(cams[f.index], f.camera, WH) for f in filled]
    assert np.median(errs) < 3.0
    assert [f.shot for f in frames] == sid


def test_long_gap_and_shot_edges_are_filled():
    cams, _ = gt_sequence(40, shots=((0.0, 50.0, -14.0, 8.0),))
    res = per_frame_results(cams, seed=3, miss=0.0)
    for i in list(range(0, 4)) + list(range(15, 30)):  # the shot's start and a 15-frame hole
        res[i] = FrameCalibration(i, None, 0.0, None, "RMSE_TOO_HIGH")
    frames, _ = stabilise(res, None, WH)
    assert all(f.camera is not None for f in frames)
    errs = [view_displacement_px(cams[i], frames[i].camera, WH) for i in range(15, 30)]
    assert np.median(errs) < 15.0  # a slerp over 0.6 s of a smooth pan


def test_shot_end_follows_the_motion():
    """The last 15 frames of a pan-and-zoom shot are missed: the track goes on with its end velocity (damped)."""
    cams, _ = gt_sequence(60, shots=((0.0, 50.0, -14.0, 8.0),))
    res = per_frame_results(cams, seed=7, miss=0.0)
    for i in range(45, 60):
        res[i] = FrameCalibration(i, None, 0.0, None, "TOO_FEW_POINTS")
    frames, _ = stabilise(res, None, WH)
    held, _ = stabilise(res, None, WH, VideoConfig(extrapolate_frames=0.0))
    moving = [view_displacement_px(cams[i], frames[i].camera, WH) for i in range(45, 60)]
    constant = [view_displacement_px(cams[i], held[i].camera, WH) for i in range(45, 60)]
    assert np.median(constant) > 10.0  # holding the last camera lags the pan
    assert np.median(moving) < 0.7 * np.median(constant)
    assert moving[-1] < 0.9 * constant[-1]  # the very last frame too (it was left at the held value)
    assert all(f.source == "filled" and f.camera is not None for f in frames[45:])


def test_outlier_frames_are_replaced():
    cams, _ = gt_sequence(60, shots=((0.0, 50.0, -14.0, 8.0),))
    res = per_frame_results(cams, seed=4, miss=0.0, wrong=0.1)
    frames, shots = stabilise(res, None, WH)
    wrong = [
        i
        for i, r in enumerate(res)
        if r.camera is not None and view_displacement_px(cams[i], r.camera, WH) > 30
    ]
    assert wrong  # the fixture did produce wrong cameras
    for i in wrong:
        assert frames[i].source == "filled" and frames[i].reason == "outlier"
        assert view_displacement_px(cams[i], frames[i].camera, WH) < 5.0
    assert shots[0].outliers >= len(wrong)


def test_no_smooth_keeps_per_frame_cameras(sequence):
    cams, sid, res = sequence
    frames, _ = stabilise(res, None, WH, VideoConfig(smooth=False))
    for f, r in zip(frames, res, strict=True):
        assert (f.camera is None) == (r.camera is None)
        if r.camera is not None:
            assert np.allclose(f.camera.rotation, r.camera.rotation)


def test_moving_camera_falls_back_to_free_poses():
    # a camera on a rail: the centre moves 20 m during the shot
    cams, _ = gt_sequence(50, shots=((0.0, 50.0, -14.0, 8.0),))
    from pitchcal.camera import Camera

    moving = [
        Camera(c.fx, c.fy, c.cx, c.cy, c.rotation, c.position + [0.4 * i, 0, 0]) for i, c in enumerate(cams)
    ]
    res = per_frame_results(moving, seed=5, miss=0.0)
    frames, shots = stabilise(res, None, WH)
    assert not shots[0].fixed_centre
    raw = np.median(_err([r.camera for r in res], moving))
    assert np.median(_err([f.camera for f in frames], moving)) <= raw * 1.1


def test_cut_detection_from_cameras(sequence):
    cams, sid, res = sequence
    cuts = detect_cuts(None, [r.camera for r in res], WH)
    assert cut_precision_recall(cuts, [50], tolerance=0) == (1.0, 1.0)


def test_cut_detection_from_signatures_alone():
    # three shots of the same tripod with different grass (a cut to another stadium feed) and a pan inside each
    cams, _ = gt_sequence(
        16, shots=((0.0, 50.0, -14.0, 8.0), (0.0, 50.0, -14.0, 20.0), (0.0, 50.0, -14.0, -5.0))
    )
    grass = [(40, 120, 40)] * 16 + [(60, 140, 70)] * 16 + [(30, 95, 35)] * 16
    sig = np.array(
        [frame_signature(render(c, g, seed=i)) for i, (c, g) in enumerate(zip(cams, grass, strict=True))]
    )
    cuts = detect_cuts(sig, [None] * len(cams), WH)
    assert cuts == [16, 32]


def test_pan_is_not_a_cut():
    cams, _ = gt_sequence(75, shots=((0.0, 50.0, -14.0, 8.0),))
    cams = cams[::3]  # a fast pan: every third frame of a 3 s shot
    sig = np.array([frame_signature(render(c, seed=i)) for i, c in enumerate(cams)])
    res = per_frame_results(cams, seed=2, miss=0.2, wrong=0.05)
    assert detect_cuts(sig, [r.camera for r in res], WH) == []


def test_cut_precision_recall():
    assert cut_precision_recall([10, 31, 70], [10, 30, 50]) == (2 / 3, 2 / 3)
    assert cut_precision_recall([], []) == (1.0, 1.0)
    assert cut_precision_recall([5], []) == (0.0, 1.0)


# ---------------------------------------------------------------------------------------------- the mp4 pipeline
@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    cams, sid = gt_sequence(24)
    res = per_frame_results(cams, seed=1, miss=0.1)
    path = write_video(tmp_path_factory.mktemp("clip") / "clip.mp4", cams)
    return path, cams, sid, res


def test_process_video_end_to_end(tmp_path, clip):
    path, cams, sid, res = clip
    det = OracleDetector(res)
    summary = process_video(path, tmp_path, det, batch=7, overlay=True)
    assert summary.frames_decoded == len(cams) and not summary.truncated and summary.error is None
    assert sorted(det.seen) == list(range(len(cams)))
    lines = [json.loads(x) for x in (tmp_path / "cameras.jsonl").read_text().splitlines()]
    assert [r["index"] for r in lines] == list(range(len(cams)))
    assert [r["shot"] for r in lines] == sid
    assert all(r["camera"] is not None for r in lines)
    assert abs(lines[10]["timestamp"] - 10 / 25) < 1e-6
    s = json.loads((tmp_path / "summary.json").read_text())
    assert len(s["shots"]) == 2 and s["reasons"] == {"TOO_FEW_POINTS": sum(r.camera is None for r in res)}
    import cv2

    cap = cv2.VideoCapture(str(tmp_path / "overlay.mp4"))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == len(cams)
    cap.release()
    from _video_helpers import is_faststart
    from pitchcal.video import VideoReader

    assert is_faststart(tmp_path / "overlay.mp4")
    over = list(VideoReader(tmp_path / "overlay.mp4").frames())
    assert len(over) == len(cams) and abs(over[10][1] - 10 / 25) < 1e-6  # the source's timestamps
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())  # no temp files left


def test_process_video_every_n(tmp_path, clip):
    path, cams, sid, res = clip
    det = OracleDetector(res)
    summary = process_video(path, tmp_path, det, every=3)
    assert sorted(det.seen) == list(range(0, len(cams), 3))
    lines = [json.loads(x) for x in (tmp_path / "cameras.jsonl").read_text().splitlines()]
    assert [r["index"] for r in lines] == list(range(0, len(cams), 3))
    assert summary.frames_processed == len(lines) and not summary.truncated


def test_process_video_resumes(tmp_path, clip):
    path, cams, sid, res = clip
    with pytest.raises(KeyboardInterrupt):
        process_video(path, tmp_path, OracleDetector(res, fail_after=40), batch=8)
    assert not (tmp_path / "cameras.jsonl").exists()
    det = OracleDetector(res)
    summary = process_video(path, tmp_path, det, batch=8)
    assert summary.frames_resumed == 40
    assert sorted(det.seen) == list(range(40, len(cams)))
    lines = (tmp_path / "cameras.jsonl").read_text().splitlines()
    assert len(lines) == len(cams)


def test_process_video_does_not_resume_another_detectors_results(tmp_path, clip):
    """A rerun with other weights or settings (another run key) recomputes every frame."""
    path, cams, sid, res = clip
    process_video(path, tmp_path, OracleDetector(res), batch=8, run_key="weights-a")
    det = OracleDetector(res)
    summary = process_video(path, tmp_path, det, batch=8, run_key="weights-b")
    assert summary.frames_resumed == 0 and sorted(det.seen) == list(range(len(cams)))
    det = OracleDetector(res)
    summary = process_video(path, tmp_path, det, batch=8, run_key="weights-b")
    assert summary.frames_resumed == len(cams) and det.seen == []



def test_raw_jsonl_as_written_before_the_one_digest_resumes(tmp_path, clip):
    """raw.jsonl's meta line as the code before the one digest wrote it (the Calibrator's earlier key as
    "detector"): a run whose key accepts that earlier key resumes every frame; one that does not recomputes."""
    import os

    from pitchcal.pipeline.runs import RunKey

    path, cams, sid, res = clip
    process_video(path, tmp_path, OracleDetector(res), batch=8, run_key="old-key")
    head = json.loads((tmp_path / "raw.jsonl").read_text().splitlines()[0])
    assert head == {"meta": {"input": os.path.abspath(path), "size": os.stat(path).st_size, "every": 1,
                             "detector": "old-key"}}  # fmt: skip
    det = OracleDetector(res)
    summary = process_video(path, tmp_path, det, batch=8, run_key=RunKey("new-key", ("old-key",)))
    assert summary.frames_resumed == len(cams) and det.seen == []
    det = OracleDetector(res)
    summary = process_video(path, tmp_path, det, batch=8, run_key=RunKey("new-key"))
    assert summary.frames_resumed == 0 and sorted(det.seen) == list(range(len(cams)))

def test_truncated_faststart_mp4_keeps_what_was_decoded(tmp_path, clip):
    from _video_helpers import read_stamp
    from pitchcal.video import VideoReader

    path, cams, sid, res = clip
    fs = write_video(tmp_path / "fs.mp4", cams, faststart=True)
    data = fs.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    reader = VideoReader(cut)
    # the damaged frame the cut goes through is not decoded: every frame yielded is intact
    stamps = [read_stamp(img) for _, _, img in reader.frames()]
    n_complete = reader.decoded
    assert 5 < n_complete < len(cams) and stamps == list(range(n_complete)) and reader.truncated
    out = tmp_path / "out"
    summary = process_video(cut, out, OracleDetector(res))
    assert summary.truncated and "truncated" in summary.error
    assert summary.frames_decoded == summary.frames_processed == n_complete
    lines = [json.loads(x) for x in (out / "cameras.jsonl").read_text().splitlines()]
    assert [r["index"] for r in lines] == list(range(n_complete))
    # stabilised and filled like a whole clip up to the last decoded frame with a camera: past it nothing is
    # extrapolated (where the cut falls moves with the encoder's bytes, which differ between runs)
    last = max(i for i in range(n_complete) if res[i].camera is not None)
    assert all(r["camera"] is not None for r in lines[: last + 1])
    assert all(r["camera"] is None for r in lines[last + 1 :])
    s = json.loads((out / "summary.json").read_text())
    assert s["truncated"] is True and s["frames_decoded"] == n_complete and s["error"] == summary.error


def test_truncated_plain_mp4_is_a_clear_error(tmp_path, clip):
    # an mp4 as OpenCV writes it (index at the end) cut short: nothing can be located, it cannot be opened
    from pitchcal.video import VideoError

    path, cams, sid, res = clip
    data = path.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    out = tmp_path / "out"
    with pytest.raises(VideoError, match="no index"):
        process_video(cut, out, OracleDetector(res))
    s = json.loads((out / "summary.json").read_text())
    assert "no index" in s["error"] and s["frames_decoded"] == 0
    assert not (out / "cameras.jsonl").exists()


def test_truncated_video_with_index_at_front(tmp_path, clip):
    # a stream whose header promises more frames than it holds
    import cv2

    path, cams, sid, res = clip
    src = tmp_path / "short.avi"
    w = cv2.VideoWriter(str(src), cv2.VideoWriter.fourcc(*"MJPG"), 25, WH)
    for i in range(30):
        from _video_helpers import stamp

        w.write(stamp(render(cams[i], seed=i), i))
    w.release()
    data = src.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: int(len(data) * 0.5)])
    summary = process_video(cut, tmp_path / "out", OracleDetector(res))
    assert summary.truncated and "truncated" in summary.error
    assert 0 < summary.frames_decoded < 30
    lines = (tmp_path / "out" / "cameras.jsonl").read_text().splitlines()
    assert len(lines) == summary.frames_decoded


def test_video_without_pitch(tmp_path):
    path = write_video(tmp_path / "crowd.mp4", [None] * 20)
    res = [FrameCalibration(i, None, 0.0, None, "TOO_FEW_POINTS") for i in range(20)]
    summary = process_video(path, tmp_path / "out", OracleDetector(res))
    lines = [json.loads(x) for x in (tmp_path / "out" / "cameras.jsonl").read_text().splitlines()]
    assert len(lines) == 20
    assert all(r["camera"] is None and r["reason"] == "TOO_FEW_POINTS" for r in lines)
    assert summary.with_camera == 0 and summary.reasons == {"TOO_FEW_POINTS": 20}


def test_not_a_video(tmp_path):
    from pitchcal.video import VideoError

    bad = tmp_path / "bad.mp4"
    bad.write_bytes(b"this is not a video" * 100)
    with pytest.raises(VideoError):
        process_video(bad, tmp_path / "out", OracleDetector([]))
    assert "error" in json.loads((tmp_path / "out" / "summary.json").read_text())


def test_detector_failure_is_recorded(tmp_path, clip):
    path, cams, sid, res = clip

    def broken(frames):
        raise RuntimeError("model exploded")

    summary = process_video(path, tmp_path, broken, batch=16)
    assert summary.with_camera_per_frame == 0
    assert list(summary.reasons) == ["UNEXPECTED"]


def _wild(c, rng):
    """A badly wrong camera near ``c`` (another centre, pan, tilt and zoom): a detector failing on a view."""
    from pitchcal.camera import Camera

    pan, tilt, roll = c.pan_tilt_roll
    return Camera.from_pan_tilt_roll(pan + rng.normal(0, 20), tilt + rng.normal(0, 5), roll,
                                     c.position + rng.normal(0, 15, 3), c.fx * np.exp(rng.normal(0, 0.5)))  # fmt: skip


def _disagreeing_shot(confidence: float) -> list[FrameCalibration]:
    """One 30-frame tripod shot: every third frame without a camera, the others wildly wrong at ``confidence``."""
    cams, _ = gt_sequence(30, shots=((0.0, 50.0, -14.0, 8.0),))
    rng = np.random.default_rng(9)
    return [
        FrameCalibration(i, None, 0.0, None, "TOO_FEW_POINTS") if i % 3 == 0 else FrameCalibration(i, _wild(c, rng), confidence)
        for i, c in enumerate(cams)
    ]


def test_shot_of_disagreeing_cameras_is_filled_with_low_confidence():
    """No consensus: the per-frame cameras are kept as they are, the others filled from them, confidence low."""
    res = _disagreeing_shot(0.5)
    frames, shots = stabilise(res, None, WH)
    assert not shots[0].reliable and shots[0].consensus is not None and shots[0].consensus < 6
    assert all(f.camera is not None for f in frames)  # completeness 1.0 inside the shot
    for f, r in zip(frames, res, strict=True):
        if r.camera is not None:  # nothing to smooth towards: the measured cameras stay
            assert f.source == "measured" and np.allclose(f.camera.rotation, r.camera.rotation)
            assert f.confidence < 0.5 * r.confidence  # scaled by the consensus share
        else:  # the nearer neighbour's camera (they disagree, so no interpolation)
            assert f.source == "filled" and f.reason == "TOO_FEW_POINTS"
            src = res[f.index + 1] if f.index == 0 else res[f.index - 1]
            assert np.allclose(f.camera.rotation, src.camera.rotation)
            assert 0 < f.confidence < frames[src.index].confidence


def test_shot_without_a_plausible_camera_is_neither_smoothed_nor_filled():
    """Cameras that the calibrator itself doubts (confidence < 0.1: a close-up, a view without markings) make no
    track: whether they disagree or agree with each other, they are kept as they are and no other frame gets a
    camera from them (real slow-motion close-ups had got wrong fills); a confident camera among them is the only
    source of the fills."""
    res = _disagreeing_shot(0.05)
    cams, _ = gt_sequence(30, shots=((0.0, 50.0, -14.0, 8.0),))
    agreeing = [replace(r, confidence=0.05) for r in per_frame_results(cams, seed=4, miss=0.3)]
    assert sum(r.camera is None for r in agreeing) >= 5
    for shot_results in (res, agreeing):
        frames, shots = stabilise(shot_results, None, WH)
        assert not shots[0].reliable and shots[0].filled == 0
        assert shots[0].smoothing.startswith("none: no camera of confidence 0.1")
        for f, r in zip(frames, shot_results, strict=True):
            assert f.camera is r.camera and f.source == ("measured" if r.camera is not None else "none")
            assert f.confidence == (r.confidence if r.camera is not None else 0.0)
    assert stabilise(agreeing, None, WH, VideoConfig(plausible_confidence=0.05))[1][0].filled >= 5  # else smoothed
    # one confident camera among them: it is the only source of the fills
    res[4] = replace(res[4], confidence=0.6)
    frames, _ = stabilise(res, None, WH)
    filled = [f for f, r in zip(frames, res, strict=True) if r.camera is None]
    assert all(np.allclose(f.camera.rotation, res[4].camera.rotation) for f in filled)


def test_gaps_between_doubted_cameras_are_not_filled():
    """Inside a shot with confident cameras, a gap whose measured neighbours are both doubted (confidence below
    0.1: the stretch where the view turns to the stands) stays without a camera; gaps next to confident cameras are
    filled as before, and no frame with a camera of its own loses it."""
    cams, _ = gt_sequence(40, shots=((0.0, 50.0, -14.0, 8.0),))
    res = per_frame_results(cams, seed=5, miss=0.0)
    gap_doubted, gap_confident = [24, 25, 26], [8, 9]
    for i in range(22, 30):
        res[i] = replace(res[i], confidence=0.04)
    for i in gap_doubted + gap_confident:
        res[i] = FrameCalibration(i, None, 0.0, None, "TOO_FEW_POINTS")
    frames, shots = stabilise(res, None, WH)
    assert shots[0].reliable
    for i in gap_doubted:
        assert frames[i].camera is None and frames[i].source == "none" and frames[i].reason == "TOO_FEW_POINTS"
    for i in gap_confident:
        assert frames[i].source == "filled" and frames[i].camera is not None
        assert _err([frames[i].camera], [cams[i]])[0] < 5.0
    assert all(f.camera is not None for f, r in zip(frames, res, strict=True) if r.camera is not None)
    assert all(f.camera is not None for f in frames[:22])
    # with gap filling off, the ground step fills nothing either
    frames, _ = stabilise(res, None, WH, VideoConfig(fill_gaps=False))
    assert [f.camera is None for f in frames] == [r.camera is None for r in res]


def test_consensus_recovers_the_right_minority():
    """40 % right (noisy) cameras, 60 % wrong ones all over the place: the tripod consensus finds the right ones."""
    cams, _ = gt_sequence(50, shots=((0.0, 50.0, -14.0, 8.0),))
    good = per_frame_results(cams, seed=6, miss=0.0)
    rng = np.random.default_rng(3)
    right = set(rng.choice(50, 20, replace=False).tolist())
    res = [good[i] if i in right else FrameCalibration(i, _wild(cams[i], rng), 0.8) for i in range(50)]
    assert np.median(_err([r.camera for r in res], cams)) > 50  # most per-frame cameras are badly wrong
    frames, shots = stabilise(res, None, WH)
    assert all(f.camera is not None for f in frames)
    assert not shots[0].reliable and 18 <= shots[0].consensus <= 24
    # every confidence of the shot is scaled by the consensus share, the parameter track's too (the image check
    # may write it instead of the ground step's)
    share = shots[0].consensus / 50
    alternatives = [f.alternative for f in frames if f.alternative is not None]
    assert shots[0].smoothing == "ground" and len(alternatives) > 40
    assert all(f.confidence <= share + 1e-9 for f in [*frames, *alternatives])
    errs = np.array(_err([f.camera for f in frames], cams))
    assert np.median(errs) < 5.0 and np.mean(errs < 15.0) > 0.9  # the right track, through the wrong frames
    assert all(frames[i].source == "filled" and frames[i].reason == "outlier" for i in set(range(50)) - right
               if view_displacement_px(cams[i], res[i].camera, WH) > 50)  # fmt: skip
    assert np.linalg.norm(shots[0].centre - cams[0].position) < 1.5


def test_one_camera_fills_its_shot():
    cams, _ = gt_sequence(20, shots=((0.0, 50.0, -14.0, 8.0),))
    res = [FrameCalibration(i, None, 0.0, None, "TOO_FEW_POINTS") for i in range(20)]
    res[7] = per_frame_results(cams[7:8], seed=2, miss=0.0)[0]
    res[7].index = 7
    frames, shots = stabilise(res, None, WH)
    assert all(f.camera is not None for f in frames)
    assert [f.source for f in frames].count("measured") == 1 and frames[7].source == "measured"
    assert all(f.confidence < frames[7].confidence for f in frames if f.source == "filled")
    assert view_displacement_px(cams[8], frames[8].camera, WH) < 25  # the next frame: nearly the same view
    # with gap filling off, nothing is invented
    frames, _ = stabilise(res, None, WH, VideoConfig(fill_gaps=False))
    assert [f.camera is not None for f in frames].count(True) == 1


def test_consistent_wrong_cameras_without_image_change_are_not_a_cut():
    cams, _ = gt_sequence(40, shots=((0.0, 50.0, -14.0, 8.0),))
    sig = np.array([frame_signature(render(c, seed=i)) for i, c in enumerate(cams)])
    res = per_frame_results(cams, seed=3, miss=0.0)
    from pitchcal.camera import Camera

    c = cams[25]
    wrong = Camera.from_pan_tilt_roll(
        c.pan_tilt_roll[0] + 25, c.pan_tilt_roll[1], 0.0, c.position, c.fx * 1.5
    )
    for i in range(20, 30):  # the detector locks onto a wrong solution for 10 frames
        res[i] = FrameCalibration(i, wrong, 0.5)
    cams_only = detect_cuts(None, [r.camera for r in res], WH)
    assert cams_only  # from the cameras alone this looks like two cuts...
    assert detect_cuts(sig, [r.camera for r in res], WH) == []  # ...but the images did not change
