"""The model input keeps an image's shape: frames within 1.5x of the input's aspect ratio are stretched as before
(bit for bit), others letterboxed, and the decoded points come back to the image's own pixels."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from pitchcal.evidence import calibration_size
from pitchcal.pipeline.detector import ASPECT_TOLERANCE, Placement, model_input
from pitchcal.poses import NARROW_ASPECT, reference_scale

INPUT_WH = (960, 540)


def test_frames_near_the_inputs_shape_are_stretched_as_before() -> None:
    rng = np.random.default_rng(0)
    for wh in [(1280, 720), (848, 478), (1280, 714), (1920, 1080), (640, 480), (1280, 574)]:
        im = rng.integers(0, 255, (wh[1], wh[0], 3), dtype=np.uint8)
        assert Placement.of(wh, INPUT_WH) == Placement(INPUT_WH, (0, 0))
        stretched = cv2.cvtColor(cv2.resize(im, INPUT_WH, interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
        np.testing.assert_array_equal(model_input([im], INPUT_WH)[0], stretched.transpose(2, 0, 1) / np.float32(255))


@pytest.mark.parametrize(("wh", "size", "offset"), [((406, 720), (304, 540), (328, 0)),
                                                     ((720, 1280), (304, 540), (328, 0)),
                                                     ((1280, 400), (960, 300), (0, 120))])  # fmt: skip
def test_other_shapes_are_letterboxed_in_the_middle(wh, size, offset) -> None:  # type: ignore[no-untyped-def]
    assert abs(np.log(wh[0] / wh[1] / (16 / 9))) > ASPECT_TOLERANCE
    p = Placement.of(wh, INPUT_WH)
    assert p == Placement(size, offset)
    im = np.full((wh[1], wh[0], 3), 200, np.uint8)
    x = model_input([im], INPUT_WH)[0]
    (ox, oy), (w, h) = offset, size
    assert np.all(x[:, oy : oy + h, ox : ox + w] == np.float32(200 / 255))
    x[:, oy : oy + h, ox : ox + w] = 0
    assert not x.any()  # black margins, equal on both sides: the flip test's mirror keeps the image in place
    assert INPUT_WH[0] - w - ox == ox and INPUT_WH[1] - h - oy == oy


@settings(max_examples=60, deadline=None)
@given(st.integers(60, 3000), st.integers(60, 3000), st.floats(0, 1), st.floats(0, 1))
def test_points_come_back_to_the_images_pixels(w: int, h: int, u: float, v: float) -> None:
    """A feature at (u, v) of the image, found where the letterboxed input shows it, maps back to (u, v)."""
    p = Placement.of((w, h), INPUT_WH)
    img_pt = np.array([u * (w - 1), v * (h - 1)])
    sx, sy = p.size[0] / w, p.size[1] / h
    in_input = (img_pt + 0.5) * [sx, sy] - 0.5 + p.offset  # the cv2.resize half-pixel rule, then the margin
    np.testing.assert_allclose(p.to_image(in_input, (w, h)), img_pt, atol=1e-9)
    assert np.isnan(p.to_image(np.array([np.nan, 1.0]), (w, h))[0])


@settings(max_examples=80, deadline=None)
@given(st.integers(40, 4000), st.integers(40, 4000))
@example(639, 540)
@example(6399, 5400)  # narrow, but 640 x 540 when rounded
@example(6401, 5400)
def test_a_frame_the_model_letterboxes_narrow_is_calibrated_at_its_heights_scale(w: int, h: int) -> None:
    """Portrait and square-ish frames: a calibration frame 540 high, where a model pixel is two pixels as at
    960 x 540; every other shape 960 wide, as before. The aspect ratio is kept, and the pose table's focal lengths
    apply to every calibration frame unscaled."""
    assume(abs(np.log(w / h / NARROW_ASPECT)) > 1e-6)  # not on the boundary itself
    cw, ch = calibration_size((w, h))
    p = Placement.of((w, h), (480, 270))
    if p.size != (480, 270) and w / h < 16 / 9:
        assert ch == 540 and abs(ch - 2 * p.size[1]) <= 1
    else:
        assert cw == 960
    assert abs(cw / ch - w / h) <= (w / h) * 2.0 / min(cw, ch) + 1e-9
    assert reference_scale((cw, ch)) == pytest.approx(1.0, rel=2.0 / min(cw, ch))


@pytest.mark.slow
def test_a_portrait_crop_is_calibrated_letterboxed_and_not_stretched(monkeypatch: pytest.MonkeyPatch) -> None:
    """Portrait crops (304 x 540) of synthetic broadcast frames: the camera of the crop is the frame's camera
    with its principal point moved to the crop's centre. Letterboxed, the default model finds it on several crops
    to a few pixels; stretched 3x across (the model input before letterboxing), on fewer; and on fewer too when its
    calibration frame is 960 wide (upscaled 3.2x) instead of its own 540 high pixels (8, 5 and 4 of the 12)."""
    import pitchcal.pipeline.detector as detector
    import pitchcal.poses
    from pitchcal import Calibrator, Camera
    from pitchcal.synth import render_frame

    frames = [render_frame(424242, i) for i in range(12)]
    cal = Calibrator()

    def good_crops() -> int:
        n = 0
        for f in frames:
            x0, w = 328, 304
            d = f.camera.to_dict()
            d["principal_point"] = [f.camera.cx - x0, f.camera.cy]
            truth = Camera.from_dict(d)
            r = cal.calibrate(np.ascontiguousarray(f.image[:, x0 : x0 + w]))
            if r.camera is None:
                continue
            gx, gy = np.meshgrid(np.linspace(10, w - 10, 8), np.linspace(200, 530, 6))
            g = truth.image_to_pitch(np.column_stack([gx.ravel(), gy.ravel()]))
            g = g[np.all(np.isfinite(g), axis=1)]
            err = np.linalg.norm(r.camera.pitch_to_image(g) - truth.pitch_to_image(g), axis=1)
            n += int(len(err) > 0 and np.median(err) < 10.0)
        return n

    letterboxed = good_crops()
    with monkeypatch.context() as m:  # the calibration frame 960 wide (1705 high) as before: upscaled 3.2x
        m.setattr(pitchcal.poses, "NARROW_ASPECT", 0.0)
        width_sized = good_crops()
    monkeypatch.setattr(detector, "ASPECT_TOLERANCE", 10.0)  # every shape stretched
    stretched = good_crops()
    assert letterboxed >= 4 and letterboxed > stretched, (letterboxed, stretched)
    assert letterboxed > width_sized, (letterboxed, width_sized)
