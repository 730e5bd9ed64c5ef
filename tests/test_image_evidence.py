"""Marking pixels and refinement against them, on synthetic frames whose cameras and markings are known."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from pitchcal.camera import Camera
from pitchcal.evidence import (
    GROUND_MARKINGS,
    ImageRefineConfig,
    alignment,
    marking_evidence,
    projected_samples,
    refine_with_image,
)
from pitchcal.pitch import NUM_KEYPOINTS, SOCCERNET_PITCH
from pitchcal.synth import render_frame

SEED = 990001  # never used in training


def _marking_mask(camera: Camera, image_wh: tuple[int, int], thickness: int) -> np.ndarray:
    w, h = image_wh
    mask = np.zeros((h, w), np.uint8)
    for m, pts in SOCCERNET_PITCH.dense_polylines(0.1).items():
        if m not in GROUND_MARKINGS:
            continue
        uv = camera.pitch_to_image(pts)
        ok = np.isfinite(uv).all(axis=1) & (np.abs(uv) < 1e5).all(axis=1)
        for run in np.split(uv, np.flatnonzero(~ok)):
            run = run[np.isfinite(run).all(axis=1) & (np.abs(run) < 1e5).all(axis=1)]
            if len(run) > 1:
                cv2.polylines(mask, [np.round(run * 4).astype(np.int32).reshape(-1, 1, 2)], False, 255, thickness, shift=2)
    return mask > 0


def _pitch_area(camera: Camera, image_wh: tuple[int, int]) -> np.ndarray:
    c = np.array([[-52.5, -34, 0], [52.5, -34, 0], [52.5, 34, 0], [-52.5, 34, 0]], float)
    border = np.concatenate([np.linspace(c[i], c[(i + 1) % 4], 400) for i in range(4)])
    uv = camera.pitch_to_image(border)
    uv = uv[np.isfinite(uv).all(axis=1) & (np.abs(uv) < 1e5).all(axis=1)]
    area = np.zeros((image_wh[1], image_wh[0]), np.uint8)
    cv2.fillPoly(area, [np.round(uv).astype(np.int32)], 255)
    return area > 0


def test_marking_pixels_precision_and_recall_on_synthetic_frames() -> None:
    precision, recall = [], []
    for i in range(6):
        f = render_frame(SEED, i)
        wh = (f.image.shape[1], f.image.shape[0])
        ev = marking_evidence(f.image)
        occluded = f.occlusion if f.occlusion is not None else np.zeros(f.image.shape[:2], bool)
        core = _marking_mask(f.camera, wh, 1) & ~occluded
        near_truth = _marking_mask(f.camera, wh, 7)
        detected = ev.mask
        near_detected = cv2.dilate(detected.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        on_pitch = detected & _pitch_area(f.camera, wh)
        recall.append(near_detected[core].mean())
        precision.append(near_truth[on_pitch].mean())
    # measured: recall 0.998, precision 0.61 (players' limbs are thin white structures too)
    assert np.mean(recall) > 0.95
    assert np.mean(precision) > 0.5
    assert ev.direction().shape == ev.strength.shape


def _perturbed(camera: Camera, px: float) -> Camera:
    """The camera panned and tilted by about ``px`` pixels and zoomed by ``px`` pixels at the image border."""
    pan, tilt, roll = camera.pan_tilt_roll
    step = np.degrees(px / camera.fx)
    return Camera.from_pan_tilt_roll(
        pan + step, tilt + 0.5 * step, roll, camera.position, camera.fx * (1 + px / 480), camera.image_wh,
        distortion=camera.distortion,
    )  # fmt: skip


def _sample_error(a: Camera, b: Camera) -> float:
    """Median distance (px) between two cameras' in-image projected marking samples."""
    smp = projected_samples(a, a.image_wh, 6.0)
    return float(np.median(np.linalg.norm(b.pitch_to_image(smp.world) - smp.pixels, axis=1)))


def _frames_with_markings(n: int) -> list:
    out = []
    for i in range(40):
        f = render_frame(SEED, i)
        if f.view == "broadcast" and len(projected_samples(f.camera, (960, 540), 6.0)) > 150:
            out.append(f)
        if len(out) == n:
            break
    return out


NO_KEYPOINTS = np.full((NUM_KEYPOINTS, 3), np.nan)


def _moved_along(camera: Camera, dx_m: float) -> Camera:
    """The camera moved ``dx_m`` metres along the pitch's length, looking the same way."""
    return Camera(
        fx=camera.fx, fy=camera.fy, cx=camera.cx, cy=camera.cy, rotation=camera.rotation,
        position=camera.position + np.array([dx_m, 0.0, 0.0]), distortion=camera.distortion,
    )  # fmt: skip


def _keypoints_of(camera: Camera, confidence: float = 1.0) -> np.ndarray:
    """(57, 3) the camera's in-image keypoints (960 x 540) with one confidence, NaN elsewhere."""
    kp = np.full((NUM_KEYPOINTS, 3), np.nan)
    uv = camera.pitch_to_image(SOCCERNET_PITCH.keypoints)
    vis = np.isfinite(uv).all(1) & (uv[:, 0] >= 0) & (uv[:, 0] < 960) & (uv[:, 1] >= 0) & (uv[:, 1] < 540)
    kp[vis, :2], kp[vis, 2] = uv[vis], confidence
    return kp


def test_refinement_brings_a_perturbed_camera_back() -> None:
    for f in _frames_with_markings(3):
        start = _perturbed(f.camera, 4.0)
        assert _sample_error(f.camera, start) > 2.5
        out = refine_with_image(start, NO_KEYPOINTS, f.image)
        assert out.accepted, out.reason
        assert out.after.on_marking > out.before.on_marking
        assert _sample_error(f.camera, out.camera) < 1.0


def test_a_camera_snapped_to_the_neighbouring_line_is_not_accepted() -> None:
    """Start one goal-area depth (5.5 m) along the pitch: every line sits where its neighbour should be; the
    keypoints agree with that wrong camera (a detector that mislabelled them all)."""
    checked = 0
    for f in _frames_with_markings(3):
        wrong = _moved_along(f.camera, 5.5)
        out = refine_with_image(wrong, _keypoints_of(wrong), f.image)
        if out.accepted:  # whatever it kept must still be the wrong camera, not a jump to another line
            assert _sample_error(wrong, out.camera) < 3.0
        assert _sample_error(f.camera, out.camera) > 10.0
        checked += 1
    assert checked == 3


def test_the_image_judge_prefers_the_camera_the_markings_show() -> None:
    """Two candidates the keypoints cannot tell apart (each explains them equally: the keypoints are those of
    a camera half-way between them): the judge scores the true camera far above one shifted a goal-area depth
    along the pitch (measured 0.78 / 0.21 and 0.82 / 0.21), refines each candidate once, and the final
    refinement reuses its outcome."""
    from pitchcal.evidence import ImageJudge

    for f in _frames_with_markings(2):
        judge = ImageJudge(_keypoints_of(_moved_along(f.camera, 2.75), 0.8), f.image)
        right, wrong = judge(f.camera), judge(_moved_along(f.camera, 5.5))
        assert right > wrong + 0.3
        assert judge.calls == 2 and judge.seconds > 0
        first = judge.refine(f.camera)
        assert judge.refine(f.camera) is first and judge.seconds == pytest.approx(judge.seconds)
    with pytest.raises(ValueError, match="image_bgr or evidence"):
        ImageJudge(NO_KEYPOINTS)


@pytest.mark.parametrize("kind", ["grass", "crowd"])
def test_a_frame_without_markings_leaves_the_camera_unchanged(kind: str) -> None:
    rng = np.random.default_rng(0)
    if kind == "grass":
        img = np.zeros((540, 960, 3), np.uint8)
        img[:] = (40, 140, 50)
        img = np.clip(img + rng.normal(0, 6, img.shape), 0, 255).astype(np.uint8)
    else:
        img = rng.integers(0, 256, (540, 960, 3), dtype=np.uint8)
        img = cv2.GaussianBlur(img, (0, 0), 1.0)
    f = _frames_with_markings(1)[0]
    out = refine_with_image(f.camera, NO_KEYPOINTS, img)
    assert not out.accepted
    assert out.camera is f.camera
    assert alignment(f.camera, marking_evidence(img)).on_marking < 0.3


def test_evidence_rejects_wrong_shapes() -> None:
    with pytest.raises(ValueError, match="H, W, 3"):
        marking_evidence(np.zeros((10, 10), np.uint8))


def test_confidence_is_high_for_the_true_camera_and_low_without_markings() -> None:
    from pitchcal.evidence import confidence_features, image_confidence

    f = _frames_with_markings(1)[0]
    kp = _keypoints_of(f.camera)
    good = refine_with_image(f.camera, kp, f.image)
    grass = np.full((540, 960, 3), (40, 140, 50), np.uint8)
    bad = refine_with_image(f.camera, kp, grass)  # keypoints that agree, but no marking in the image
    empty = refine_with_image(f.camera, NO_KEYPOINTS, grass)  # what a detector finds on grass: nothing
    p_good = image_confidence(confidence_features(good.features, 0.9))
    p_bad = image_confidence(confidence_features(bad.features, 0.9))
    p_empty = image_confidence(confidence_features(empty.features, 0.3))
    assert p_good > 0.8
    assert p_bad < p_good - 0.4
    assert p_empty < 0.05
    assert bad.camera is f.camera and empty.camera is f.camera


@pytest.mark.slow
def test_min_confidence_drops_cameras_with_the_reason(tmp_path) -> None:  # type: ignore[no-untyped-def]
    import json

    from typer.testing import CliRunner

    from pitchcal.cli import app
    from tests_paths import REAL_FRAMES

    runner = CliRunner()
    frames = tmp_path / "frames"
    assert runner.invoke(app, ["import-keypoints", str(REAL_FRAMES), "--out", str(frames), "--no-progress"]).exit_code == 0
    out = tmp_path / "cams"
    res = runner.invoke(app, ["calibrate", str(frames), "--out", str(out), "--min-confidence", "0.95"])
    assert res.exit_code == 0, res.output
    records = [json.loads(line) for line in (out / "results.jsonl").read_text().splitlines()]
    low = [r for r in records if str(r["reason"]).startswith("LOW_CONFIDENCE")]
    assert low, "the fixture has frames below 0.95"
    for r in records:
        has_file = (out / f"camera_{r['id']}.json").exists()
        assert has_file == r["found"]
        if r["found"]:
            assert r["confidence"] >= 0.95 and r["image_refinement"]["final"]["on_marking"] > 0
    for r in low:
        assert not r["found"] and r["confidence"] <= 0.95  # the record rounds to 4 digits


def test_k1_is_held_at_zero_unless_the_image_determines_it() -> None:
    # narrow views (f 2400-2700 px, true k1 = 0): the markings bend too little to tell k1 from the focal
    # length, so the refinement holds k1 at 0 (left free it moves to -0.014..0.009); a wide view's true
    # k1 = -0.141 (frame 8, f 1710 px) is determined and kept; the record says which
    for f in _frames_with_markings(3):
        start = _perturbed(f.camera, 2.0)
        assert not start.has_distortion
        out = refine_with_image(start, _keypoints_of(f.camera), f.image)
        assert out.accepted, out.reason
        assert out.distortion_estimated is False and not out.camera.has_distortion
        assert out.to_dict()["distortion_estimated"] is False
        assert _sample_error(f.camera, out.camera) < 0.5
        free = refine_with_image(
            start, _keypoints_of(f.camera), f.image, config=ImageRefineConfig(k1_evidence_z=0)
        )
        assert free.distortion_estimated is True and free.camera.has_distortion
    wide = render_frame(SEED, 8)
    assert wide.camera.distortion[0] == pytest.approx(-0.141, abs=1e-3)
    start = _perturbed(wide.camera.with_distortion(np.zeros(12)), 2.0)
    out = refine_with_image(start, _keypoints_of(wide.camera), wide.image)
    assert out.accepted and out.distortion_estimated is True
    assert float(out.camera.distortion[0]) == pytest.approx(-0.141, abs=0.02)


def test_hold_k1_keeps_the_start_lens_and_still_brings_the_pose_back() -> None:
    # the follower's setting: a keyframe's k1 (here 0.3, on narrow views whose true k1 is 0) stays as it is,
    # pose and focal move onto the markings; left free with no evidence test, k1 moves off the start's value
    for f in _frames_with_markings(3):
        start = _perturbed(f.camera, 2.0).with_distortion(np.r_[0.3, np.zeros(11)])
        held = refine_with_image(start, NO_KEYPOINTS, f.image, config=ImageRefineConfig(hold_k1=True, min_gain=0.0))
        assert held.accepted, held.reason
        assert float(held.camera.distortion[0]) == 0.3 and held.distortion_estimated is False
        assert _sample_error(f.camera, held.camera) < 0.5 * _sample_error(f.camera, start)
        free = refine_with_image(start, NO_KEYPOINTS, f.image, config=ImageRefineConfig(k1_evidence_z=0, min_gain=0.0))
        assert abs(float(free.camera.distortion[0]) - 0.3) > 1e-3
