"""The line ridge codec, the line head on the keypoint model's backbone, and lines in the Calibrator."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from pitchcal.models.heatmaps import CodecConfig, LineRidgeCodec, line_codec
from pitchcal.pitch import LINE_MODEL_CLASSES, NUM_LINES

WH = (480, 270)


def _segments(*segs: tuple[tuple[float, float], tuple[float, float]]) -> np.ndarray:
    ln = np.full((1, NUM_LINES, 2, 2), np.nan)
    for k, s in enumerate(segs):
        ln[0, k] = s
    return ln


@pytest.mark.parametrize(
    "seg",
    [
        ((10.3, 200.7), (470.2, 40.1)),  # a long oblique line
        ((100.0, 5.0), (103.5, 260.0)),  # near vertical
        ((240.25, 3.0), (240.25, 266.0)),  # exactly vertical, sub-pixel x
        ((20.0, 135.6), (460.0, 135.6)),  # horizontal, sub-pixel y
        ((300.0, 100.0), (360.0, 180.0)),  # short
    ],
)
def test_ridge_decode_recovers_the_true_line(seg: tuple) -> None:
    """encode -> decode: the true extremities lie on the decoded line to a tenth of a pixel (the support is
    fitted by weighted total least squares, sub-cell), and the decoded ends are near the true ones."""
    codec = LineRidgeCodec()
    ln = _segments(seg)
    dec = codec.decode(codec.encode(ln, WH)["heatmaps"])
    line = dec["lines"][0, 0]
    for p in ln[0, 0]:
        assert abs(line[0] * p[0] + line[1] * p[1] + line[2]) < 0.1
    ends = np.sort(dec["endpoints"][0, 0], axis=0)
    assert np.abs(ends - np.sort(ln[0, 0], axis=0)).max() < 2 * codec.stride
    assert dec["confidence"][0, 0] > 0.5
    # absent lines decode to nothing
    assert np.isnan(dec["lines"][0, 1:]).all() and (dec["confidence"][0, 1:] == 0).all()


def test_ridge_decode_with_presence_and_noise() -> None:
    """Noisy maps: the presence logit sets the confidence; a speck of a few cells is no line."""
    codec = LineRidgeCodec()
    ln = _segments(((30.0, 250.0), (450.0, 60.0)))
    heat = codec.encode(ln, WH)["heatmaps"]
    rng = np.random.default_rng(0)
    noisy = (heat + torch.from_numpy(rng.uniform(0, 0.3, heat.shape).astype(np.float32))).clamp(0, 1)
    noisy[0, 5, 10, 10:12] = 0.9  # two cells: below min_cells
    pres = torch.full((1, NUM_LINES), -5.0)
    pres[0, 0] = 4.0
    dec = codec.decode(noisy, pres)
    line = dec["lines"][0, 0]
    for p in ln[0, 0]:
        assert abs(line[0] * p[0] + line[1] * p[1] + line[2]) < 0.5
    assert float(dec["confidence"][0, 0]) == pytest.approx(float(torch.sigmoid(torch.tensor(4.0))))
    assert np.isnan(dec["lines"][0, 5]).all()


def test_line_codec_scheme() -> None:
    assert isinstance(line_codec(CodecConfig(stride=4, sigma=1.0, scheme="ridge")), LineRidgeCodec)
    with pytest.raises(ValueError, match="scheme"):
        CodecConfig(scheme="mask")


def _tiny_model(line_head_channels: int) -> torch.nn.Module:
    from pitchcal.models.heads import KeypointModel, ModelConfig

    torch.manual_seed(0)
    return KeypointModel(ModelConfig(head_channels=16, line_head_channels=line_head_channels)).eval()


def test_line_head_rides_on_the_keypoint_backbone() -> None:
    """One pass gives the same keypoint maps as the plain forward, and a keypoint model's weights load into the
    model with a head unchanged (the head is extra)."""
    plain, with_head = _tiny_model(0), _tiny_model(8)
    missing = with_head.load_state_dict(plain.state_dict(), strict=False).missing_keys
    assert missing and all(k.startswith("line_head.") for k in missing)
    x = torch.rand(2, 3, 90, 160)
    with torch.inference_mode():
        probs, lines = with_head.forward_with_lines(x)
        assert torch.equal(probs, plain(x)) and torch.equal(probs, with_head(x))
    assert lines.heatmaps.shape == (2, NUM_LINES, 23, 40) and lines.presence_logits.shape == (2, NUM_LINES)
    with pytest.raises(ValueError, match="no line head"):
        plain.forward_with_lines(x)


@pytest.fixture(scope="module")
def shared_weights(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The embedded keypoint model with a line head (random unless the embedded default ships one)."""
    from pitchcal.models.checkpoint import load_model, read_metadata, save_weights
    from pitchcal.models.heads import KeypointModel, ModelConfig
    from pitchcal.pipeline import default_weights

    src = default_weights("keypoints")
    assert src is not None
    base, _, _ = load_model(src)
    if getattr(base, "line_head", None) is not None:
        return src
    model = KeypointModel(ModelConfig(**{**base.config.to_dict(), "line_head_channels": 16}))
    model.load_state_dict(base.state_dict(), strict=False)
    meta = {**read_metadata(src), "model": model.config.to_dict(),
            "line_codec": CodecConfig(stride=4, sigma=1.0, scheme="ridge").to_dict()}  # fmt: skip
    dst = tmp_path_factory.mktemp("shared") / "shared.safetensors"
    save_weights(dst, model, meta)
    return dst


@pytest.fixture(scope="module")
def real_frame() -> np.ndarray:
    import cv2

    from tests_paths import TESTS_DATA

    path = sorted((TESTS_DATA / "real_kp32" / "valid" / "images").glob("*.jpg"))[0]
    img = cv2.imread(str(path))
    assert img is not None
    return img


def test_no_lines_is_the_keypoint_only_path(shared_weights: Path, real_frame: np.ndarray) -> None:
    """``use_lines=False`` on a model with a line head gives the keypoint-only model's result exactly; with
    lines, the same keypoints come out of the one shared pass."""
    from pitchcal.pipeline import Calibrator, default_weights

    kp_only = Calibrator(default_weights("keypoints"), backend="torch", use_lines=False)
    kp_weights = Calibrator(shared_weights, backend="torch", use_lines=False)
    a, b = kp_only.calibrate(real_frame), kp_weights.calibrate(real_frame)
    assert a.camera is not None and b.camera is not None
    assert np.array_equal(a.keypoints, b.keypoints, equal_nan=True)
    assert np.array_equal(a.camera.rotation, b.camera.rotation) and a.camera.fx == b.camera.fx
    assert not kp_weights.shared_lines and not b.lines
    shared = Calibrator(shared_weights, backend="torch")
    assert shared.shared_lines and shared.detector.line_net is None
    c = shared.calibrate(real_frame)
    assert np.array_equal(a.keypoints, c.keypoints, equal_nan=True)


def test_lines_alone_calibrate_a_frame() -> None:
    """The fusion: a synthetic frame given no keypoint at all (as if every intersection were outside the
    image) but its visible straight markings is calibrated from the lines' intersections, near the truth."""
    from pitchcal.pipeline import Calibrator
    from pitchcal.synth import render_frame

    frame = next(f for f in (render_frame(5, i) for i in range(20)) if np.isfinite(f.lines[:, 0, 0]).sum() >= 6)
    lines = np.full((len(LINE_MODEL_CLASSES), 2, 3), np.nan)
    lines[:, :, :2] = frame.lines
    lines[:, :, 2] = 1.0
    cal = Calibrator(backend="torch")
    r = cal.calibrate_keypoints(frame.image, np.full((57, 3), np.nan), lines=lines)
    assert r.camera is not None, r.reason
    assert len(r.lines) >= 6
    # the pitch points in view (the keypoints it was not given) land where the true camera puts them
    from pitchcal.pitch import SOCCERNET_PITCH

    seen = np.isfinite(frame.keypoints[:, 0])
    assert seen.sum() >= 4
    uv, _ = r.camera.project(SOCCERNET_PITCH.keypoints[seen])
    assert np.median(np.linalg.norm(uv - frame.keypoints[seen], axis=1)) < 3.0
    with pytest.raises(ValueError, match="lines must have shape"):
        cal.calibrate_keypoints(frame.image, np.full((57, 3), np.nan), lines=np.zeros((23, 2, 2)))


def test_onnx_export_of_the_shared_model(shared_weights: Path, tmp_path: Path) -> None:
    """A keypoint model with a line head exports as one graph of three outputs, equal to torch's."""
    pytest.importorskip("onnxruntime")
    from pitchcal.models.checkpoint import load_model
    from pitchcal.models.onnx_backend import export_onnx
    from pitchcal.pipeline.networks import OnnxNetwork

    onnx_path = export_onnx(shared_weights, tmp_path / "m.onnx")
    model, _, _ = load_model(shared_weights)
    x = torch.rand(1, 3, 270, 480)
    with torch.inference_mode():
        probs, lines = model.forward_with_lines(x)
    out = OnnxNetwork(onnx_path, 1)(x.numpy())
    assert out.keypoints is not None and out.line_maps is not None and out.presence is not None
    np.testing.assert_allclose(out.keypoints, probs.numpy(), atol=1e-4)
    np.testing.assert_allclose(out.line_maps, lines.heatmaps.numpy(), atol=1e-4)
    np.testing.assert_allclose(out.presence, lines.presence_logits.numpy(), atol=1e-4)


def test_embedded_weights_size() -> None:
    """The embedded weights stay small (fp16; the issue's budget: 15 MB for keypoints and lines together)."""
    from pitchcal.pipeline import default_weights

    files = [p for p in (default_weights("keypoints"), default_weights("lines")) if p is not None]
    assert files and sum(p.stat().st_size for p in files) <= 15 * 2**20


def test_lines_are_a_second_opinion_only() -> None:
    """Lines a marking's width off never replace a keypoint camera the image confirms: with the true
    keypoints of a synthetic frame and every line shifted by 25 px, the camera is the keypoint-only one."""
    from pitchcal.pipeline import Calibrator
    from pitchcal.synth import render_frame

    frame = next(f for f in (render_frame(5, i) for i in range(20)) if np.isfinite(f.lines[:, 0, 0]).sum() >= 4)
    kp = np.column_stack([frame.keypoints, np.where(np.isfinite(frame.keypoints[:, 0]), 1.0, np.nan)])
    lines = np.full((len(LINE_MODEL_CLASSES), 2, 3), np.nan)
    lines[:, :, :2] = frame.lines + 25.0
    lines[:, :, 2] = 1.0
    cal = Calibrator(backend="torch")
    plain = cal.calibrate_keypoints(frame.image, kp)
    judged = cal.calibrate_keypoints(frame.image, kp, lines=lines)
    assert plain.camera is not None and judged.camera is not None
    assert np.array_equal(plain.camera.rotation, judged.camera.rotation) and plain.camera.fx == judged.camera.fx
    assert judged.image_refinement is not None and judged.image_refinement["lines_used"] is False
    assert judged.lines == {}


@pytest.mark.slow
def test_calibrate_cli_no_lines(shared_weights: Path, tmp_path: Path) -> None:
    """``pitchcal calibrate --no-lines`` with a model that has a line head writes the keypoint-only cameras."""
    import json

    from typer.testing import CliRunner

    from pitchcal.cli import app
    from tests_paths import TESTS_DATA

    img = sorted((TESTS_DATA / "real_kp32" / "valid" / "images").glob("*.jpg"))[0]
    runs = {}
    for name, extra in (("plain", ["--weights-keypoints", str(shared_weights), "--no-lines"]),
                        ("default", ["--no-lines"])):  # fmt: skip
        out = tmp_path / name
        r = CliRunner().invoke(app, ["calibrate", str(img), "--out", str(out), "--backend", "torch", *extra])
        assert r.exit_code == 0, r.output
        runs[name] = json.loads((out / f"camera_{img.stem}.json").read_text())
    assert runs["plain"] == runs["default"]
