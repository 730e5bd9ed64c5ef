"""Tall frames (portrait and phone crops) go through the default model's second export, whose input is as tall as
the trained one and 192 wide: at the trained scale, as letterboxed before, without the margins' cost."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from pitchcal import Calibrator
from pitchcal.models.heatmaps import KeypointCodec
from pitchcal.pipeline.detector import Placement, model_input
from pitchcal.pipeline.networks import TALL_INPUT_WH, OnnxNetwork, shipped_tall_onnx
from pitchcal.pipeline.runs import calibrator_settings, run_key

TRAINED_WH = (480, 270)


@pytest.fixture(scope="module")
def cal() -> Calibrator:
    return Calibrator()


@pytest.fixture(scope="module")
def frames() -> tuple[np.ndarray, np.ndarray]:
    """(a 304 x 540 portrait crop, the 960 x 540 frame it was cut from) of a synthetic broadcast frame."""
    from pitchcal.synth import render_frame

    image = render_frame(424242, 1).image
    return np.ascontiguousarray(image[:, 328:632]), image


@pytest.mark.parametrize(("wh", "tall"), [((406, 720), True), ((720, 1280), True), ((304, 540), True),
                                          ((380, 540), True), ((390, 540), False), ((540, 540), False),
                                          ((960, 540), False), ((640, 480), False), ((1280, 400), False)])  # fmt: skip
def test_which_frames_are_tall_and_where_they_lie(cal: Calibrator, wh: tuple[int, int], tall: bool) -> None:
    """Tall: letterboxed in the trained input and no wider than 192 at its scale (a 2:3 frame at most); such a
    frame lies in the tall input at the size it had in the trained one, in the middle."""
    det = cal.detector
    assert det.tall_input_wh == TALL_INPUT_WH
    assert det.is_tall(wh) is tall
    if tall:
        trained = Placement.of(wh, TRAINED_WH)
        p = Placement.of(wh, TALL_INPUT_WH, stretch=False)
        assert p.size == trained.size and p.offset == ((TALL_INPUT_WH[0] - p.size[0]) // 2, 0)
        assert TALL_INPUT_WH[0] - p.size[0] - p.offset[0] == p.offset[0]  # the flip test mirrors it in place


def test_a_tall_frame_is_decoded_from_the_tall_export(cal: Calibrator, frames: tuple[np.ndarray, np.ndarray]) -> None:
    """The detector's keypoints of a portrait crop are those of the tall export's maps, mapped back from the
    frame's place in that input; the direct pass (the flip test's) keeps the tall maps (96 cells wide)."""
    crop, _ = frames
    det = cal.detector
    path = shipped_tall_onnx()
    assert path is not None
    net = OnnxNetwork(path, 1)
    heat = net(model_input([crop], TALL_INPUT_WH, stretch=False)).keypoints
    assert heat is not None and heat.shape[-2:] == (135, 96)
    pts, conf = KeypointCodec(det.keypoint_codec.config).decode(heat)
    want = Placement.of((304, 540), TALL_INPUT_WH, stretch=False).to_image(pts[0], (304, 540))
    kps, _lines, direct = det.detect_direct([crop])
    assert direct.heat.shape[-2:] == (135, 96) and direct.x.shape[-2:] == (270, 192)
    ok = np.isfinite(want[:, 0])
    assert ok.sum() >= 6
    np.testing.assert_allclose(kps[0, ok, :2], want[ok], atol=1e-3)
    np.testing.assert_allclose(kps[0, :, 2], conf[0], atol=1e-5)


def test_a_batch_of_tall_and_wide_frames_gives_each_its_own_result(
    cal: Calibrator, frames: tuple[np.ndarray, np.ndarray]
) -> None:
    """A mixed batch is split by network and put back in order: each image's keypoints and camera are those it
    gets alone."""
    crop, wide = frames
    det = cal.detector
    assert det.groups([crop, wide, crop]) == [[1], [0, 2]]
    mixed, _ = det.detect([crop, wide, crop])
    for k, im in enumerate([crop, wide, crop]):
        alone, _ = det.detect([im])
        np.testing.assert_allclose(mixed[k], alone[0], atol=1e-3)
    results = cal.calibrate_batch([crop, wide], ids=["tall", "wide"])
    assert [r.id for r in results] == ["tall", "wide"]
    for r, im in zip(results, [crop, wide], strict=True):
        one = cal.calibrate(im)
        assert (r.camera is None) == (one.camera is None)
        if r.camera is not None and one.camera is not None:
            np.testing.assert_allclose(r.camera.homography(), one.camera.homography(), rtol=1e-4, atol=1e-6)


def test_only_the_default_fp32_onnx_model_has_a_tall_input() -> None:
    """The tall export is of the embedded default in fp32 on ONNX Runtime: int8 (no tall export) and torch keep
    every frame in the one input."""
    det = Calibrator(precision="int8").detector
    assert det.tall_input_wh is None
    assert det.is_tall((304, 540)) is False and det.groups([np.zeros((540, 304, 3), np.uint8)]) == [[0]]
    pytest.importorskip("torch")
    assert Calibrator(backend="torch").tall_input_wh is None


def test_the_run_key_knows_the_tall_input() -> None:
    """Runs whose tall frames went through the trained input (every earlier version) are not resumed as this
    one's: the tall input joins the settings, and the pre-digest form of the key is not accepted with it."""
    base = {"weights_keypoints": None, "weights_lines": None}
    with_tall = SimpleNamespace(**base, tall_input_wh=TALL_INPUT_WH)
    without = SimpleNamespace(**base, tall_input_wh=None)
    assert calibrator_settings(with_tall, None)["tall_input_wh"] == list(TALL_INPUT_WH)
    assert "tall_input_wh" not in calibrator_settings(without, None)
    assert run_key(with_tall, None).earlier == () and len(run_key(without, None).earlier) == 1
    assert run_key(with_tall, None).value != run_key(without, None).value
