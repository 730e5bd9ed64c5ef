"""The ONNX Runtime backend: the export and its outputs against torch's, on real and synthetic frames."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from pitchcal.cli import app
from pitchcal.inference import Calibrator, default_weights
from pitchcal.models.checkpoint import load_model
from tests_paths import REAL_FRAMES

onnx_backend = pytest.importorskip("pitchcal.models.onnx_backend")
if not onnx_backend.onnx_available():
    pytest.skip("the pitchcal[onnx] extra is not installed", allow_module_level=True)


def _frames() -> list[np.ndarray]:
    from pitchcal.synth import render_frame

    real = [cv2.resize(cv2.imread(str(p)), (960, 540)) for p in sorted((REAL_FRAMES / "valid" / "images").glob("*.jpg"))[:2]]
    return [*real, render_frame(990001, 3).image]


@pytest.fixture(scope="module")
def exported(tmp_path_factory: pytest.TempPathFactory) -> Path:
    weights = default_weights("keypoints")
    assert weights is not None
    out = tmp_path_factory.mktemp("onnx") / "kp.onnx"
    res = CliRunner().invoke(app, ["export-onnx", str(weights), "--out", str(out)])
    assert res.exit_code == 0, res.output
    return out


@pytest.mark.slow
def test_onnx_heatmaps_equal_torch(exported: Path) -> None:
    weights = default_weights("keypoints")
    model, _, meta = load_model(weights, "cpu")
    runner = onnx_backend.OnnxModel(exported, threads=1)
    assert runner.meta["input_wh"] == meta["input_wh"] and runner.meta["codec"] == meta["codec"]
    w, h = meta["input_wh"]
    x = torch.stack([
        torch.from_numpy(cv2.cvtColor(cv2.resize(f, (w, h), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB))
        .permute(2, 0, 1).float() / 255 for f in _frames()
    ])  # fmt: skip
    with torch.inference_mode():
        ref = model(x)
    got = runner(x)
    assert got.shape == ref.shape
    assert float((got - ref).abs().max()) < 1e-3
    one = runner(x[:1])  # the batch dimension is dynamic
    assert float((one - ref[:1]).abs().max()) < 1e-3


@pytest.mark.slow
def test_calibrator_backends_decode_the_same_keypoints(
    exported: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    frames = _frames()
    a = Calibrator(backend="torch", refine_image=False).calibrate_batch(frames)
    cal_onnx = Calibrator(backend="onnx", refine_image=False)
    assert cal_onnx.backend == "onnx"
    assert list((tmp_path / "pitchcal" / "onnx").glob("*.onnx"))  # exported once into the cache
    b = cal_onnx.calibrate_batch(frames)
    for ra, rb in zip(a, b, strict=True):
        ka, kb = ra.keypoints, rb.keypoints
        assert ka is not None and kb is not None
        both = np.isfinite(ka[:, 0]) & np.isfinite(kb[:, 0])
        assert np.array_equal(np.isfinite(ka[:, 0]), np.isfinite(kb[:, 0]))
        assert np.max(np.abs(ka[both, :2] - kb[both, :2])) < 0.05
        assert (ra.camera is None) == (rb.camera is None)


def test_backend_choice_and_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="backend"):
        Calibrator(backend="tensorrt")
    bad = tmp_path / "x.safetensors"
    bad.write_bytes(b"not weights")
    res = CliRunner().invoke(app, ["export-onnx", str(bad), "--out", str(tmp_path / "x.onnx")])
    assert res.exit_code == 2 and "not a safetensors" in res.output
    res = CliRunner().invoke(app, ["export-onnx", str(tmp_path / "missing"), "--out", str(tmp_path / "x.onnx")])
    assert res.exit_code == 2 and "does not exist" in res.output


def test_export_has_no_softmax_node_and_the_cache_follows_the_code(tmp_path: Path, monkeypatch) -> None:
    """ONNX Runtime's Softmax over the channel axis cost ~25x torch's here, so the export writes it out; and a
    cached export is remade when the model code changes (a stale, slower graph is never served)."""
    import onnx

    from pitchcal.heatmaps import CodecConfig
    from pitchcal.models.checkpoint import save_weights
    from pitchcal.models.heads import ModelConfig, build_model

    weights = tmp_path / "kp.safetensors"
    model = build_model(ModelConfig(head_channels=8))
    save_weights(weights, model, {"model": model.config.to_dict(), "codec": CodecConfig().to_dict(), "input_wh": [96, 54]})
    ops = {n.op_type for n in onnx.load(str(onnx_backend.export_onnx(weights, tmp_path / "t.onnx"))).graph.node}
    assert "Softmax" not in ops and {"Exp", "ReduceMax", "ReduceSum", "MatMul"} <= ops
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    first = onnx_backend.cached_onnx(weights)
    assert onnx_backend.cached_onnx(weights) == first
    monkeypatch.setattr(onnx_backend, "_graph_code_digest", lambda: "other code")
    assert onnx_backend.cached_onnx(weights) != first


def test_a_failed_export_falls_back_to_torch(monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture) -> None:
    """An export or runtime failure leaves the torch models in place (a run never stops for it), said once."""

    def broken(weights: object) -> Path:
        raise RuntimeError("no space left on device")

    monkeypatch.setattr(onnx_backend, "cached_onnx", broken)
    with caplog.at_level("WARNING", logger="pitchcal.inference"):
        cal = Calibrator(backend="onnx", refine_image=False)
    assert cal.backend == "torch"
    assert isinstance(cal.keypoint_model, torch.nn.Module)
    assert "ONNX backend unavailable (RuntimeError: no space left on device)" in caplog.text
    res = cal.calibrate(_frames()[0])
    assert res.keypoints is not None and np.isfinite(res.keypoints[:, 0]).sum() >= 4
