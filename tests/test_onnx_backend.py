"""The ONNX models: the shipped exports of the embedded default against torch, the cached export of other weights,
and the backend choice."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from pitchcal.cli import app
from pitchcal.models.heatmaps import CodecConfig, KeypointCodec
from pitchcal.pipeline import Calibrator, default_weights, model_input, shipped_onnx
from pitchcal.pipeline.networks import TALL_INPUT_WH, OnnxNetwork, shipped_tall_onnx
from tests_paths import REAL_FRAMES

torch = pytest.importorskip("torch")
onnx_backend = pytest.importorskip("pitchcal.models.onnx_backend")
if not onnx_backend.onnx_available():
    pytest.skip("the pitchcal[train] extra (onnx) is not installed", allow_module_level=True)

from pitchcal.models.checkpoint import load_model  # noqa: E402


def _frames() -> list[np.ndarray]:
    from pitchcal.synth import render_frame

    real = [cv2.resize(cv2.imread(str(p)), (960, 540)) for p in sorted((REAL_FRAMES / "valid" / "images").glob("*.jpg"))[:2]]
    return [*real, render_frame(990001, 3).image]


def test_the_shipped_export_is_the_embedded_weights() -> None:
    """``make models`` made the shipped file from the embedded safetensors (its recorded SHA-256), so a change of
    the weights without a new export fails here."""
    import hashlib

    weights, shipped = default_weights("keypoints"), shipped_onnx("keypoints")
    assert weights is not None and shipped is not None
    net = OnnxNetwork(shipped, 1)
    assert net.meta["weights_sha256"] == hashlib.sha256(weights.read_bytes()).hexdigest()
    int8 = shipped_onnx("keypoints", "int8")
    assert int8 is not None and OnnxNetwork(int8, 1).meta["weights_sha256"] == net.meta["weights_sha256"]
    tall = shipped_tall_onnx()
    assert tall is not None
    assert OnnxNetwork(tall, 1).meta["weights_sha256"] == net.meta["weights_sha256"]
    assert OnnxNetwork(tall, 1).meta["input_wh"] == list(TALL_INPUT_WH)


@pytest.mark.slow
def test_shipped_heatmaps_and_keypoints_equal_torch() -> None:
    """The shipped fp32 export: maps within 1e-3 of the torch model's, decoded keypoints within 0.05 px (through
    the Calibrator's own detector on both backends)."""
    weights = default_weights("keypoints")
    shipped = shipped_onnx("keypoints")
    assert weights is not None and shipped is not None
    model, _, meta = load_model(weights, "cpu")
    net = OnnxNetwork(shipped, 1)
    assert net.meta["input_wh"] == meta["input_wh"] and net.meta["codec"] == meta["codec"]
    x = model_input(_frames(), tuple(meta["input_wh"]))
    with torch.inference_mode():
        ref = model(torch.from_numpy(x)).numpy()
    got = net(x).keypoints
    assert got is not None and got.shape == ref.shape
    assert float(np.abs(got - ref).max()) < 1e-3
    one = net(x[:1]).keypoints  # the batch dimension is dynamic
    assert one is not None and float(np.abs(one - ref[:1]).max()) < 1e-3
    frames = _frames()
    a, _ = Calibrator(backend="torch").detector.detect(frames)
    b, _ = Calibrator(backend="onnx", precision="fp32").detector.detect(frames)
    assert np.array_equal(np.isfinite(a[..., 0]), np.isfinite(b[..., 0]))
    ok = np.isfinite(a[..., 0])
    assert ok.sum() > 20 and np.max(np.abs(a[ok, :2] - b[ok, :2])) < 0.05


@pytest.mark.slow
def test_the_tall_export_equals_torch_at_its_size() -> None:
    """The shipped export for tall frames (192 x 270): portrait crops' maps within 1e-3 of the torch model's at
    that size, decoded keypoints within 0.05 px."""
    weights, tall = default_weights("keypoints"), shipped_tall_onnx()
    assert weights is not None and tall is not None
    model, _, meta = load_model(weights, "cpu")
    crops = [np.ascontiguousarray(f[:, 328:632]) for f in _frames()]
    x = model_input(crops, TALL_INPUT_WH, stretch=False)
    with torch.inference_mode():
        ref = model(torch.from_numpy(x)).numpy()
    got = OnnxNetwork(tall, 1)(x).keypoints
    assert got is not None and got.shape == ref.shape == (len(crops), 58, 135, 96)
    assert float(np.abs(got - ref).max()) < 1e-3
    codec = KeypointCodec(CodecConfig(**meta["codec"]))
    (a, ca), (b, cb) = codec.decode(ref), codec.decode(got)
    ok = np.isfinite(a[..., 0]) & np.isfinite(b[..., 0])
    assert ok.sum() > 10 and np.array_equal(np.isfinite(a[..., 0]), np.isfinite(b[..., 0]))
    assert np.max(np.abs(a[ok] - b[ok])) < 0.05  # the input's pixels
    assert float(np.abs(ca - cb).max()) < 1e-3


@pytest.mark.slow
def test_int8_keypoints_stay_near_fp32() -> None:
    """The int8 model finds the same points as fp32 to within a few pixels on real and synthetic frames (the
    figures that decide its use are in the README's table)."""
    frames = _frames()
    a, _ = Calibrator(precision="fp32").detector.detect(frames)
    b, _ = Calibrator(precision="int8").detector.detect(frames)
    both = np.isfinite(a[..., 0]) & np.isfinite(b[..., 0])
    assert both.sum() >= 0.9 * np.isfinite(a[..., 0]).sum()
    assert np.median(np.linalg.norm(a[both, :2] - b[both, :2], axis=1)) < 2.0


def test_backend_choice_and_errors(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="backend"):
        Calibrator(backend="tensorrt")
    assert Calibrator().backend == "onnx"  # the CPU default needs no torch
    bad = tmp_path / "x.safetensors"
    bad.write_bytes(b"not weights")
    res = CliRunner().invoke(app, ["export-onnx", str(bad), "--out", str(tmp_path / "x.onnx")])
    assert res.exit_code == 2 and "not a safetensors" in res.output
    res = CliRunner().invoke(app, ["export-onnx", str(tmp_path / "missing"), "--out", str(tmp_path / "x.onnx")])
    assert res.exit_code == 2 and "does not exist" in res.output


def test_an_onnx_file_runs_as_it_is(tmp_path: Path) -> None:
    shipped = shipped_onnx("keypoints")
    assert shipped is not None
    cal = Calibrator(weights_keypoints=shipped, refine_image=False)
    assert cal.backend == "onnx" and cal.input_wh == (480, 270)
    r = cal.calibrate(_frames()[2])
    assert r.camera is not None
    from pitchcal.pipeline import WeightsError

    with pytest.raises(WeightsError, match="ONNX file"):
        Calibrator(weights_keypoints=shipped, backend="torch")


def test_export_has_no_softmax_node_and_the_cache_follows_the_code(tmp_path: Path, monkeypatch) -> None:
    """ONNX Runtime's Softmax over the channel axis cost ~25x torch's here, so the export writes it out; and a
    cached export is remade when the model code changes (a stale, slower graph is never served)."""
    import onnx

    from pitchcal.models.checkpoint import save_weights
    from pitchcal.models.heads import ModelConfig, build_model
    from pitchcal.models.heatmaps import CodecConfig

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


def test_a_failed_export_falls_back_to_torch(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """Other weights than the embedded ones are exported on first use; when that fails, ``auto`` runs them on
    torch (said once) and an explicit ``onnx`` is a clear error."""
    from pitchcal.pipeline import WeightsError
    from pitchcal.pipeline.networks import TorchNetwork

    weights = tmp_path / "kp.safetensors"
    weights.write_bytes(default_weights("keypoints").read_bytes())  # type: ignore[union-attr]

    def broken(weights: object) -> Path:
        raise RuntimeError("no space left on device")

    monkeypatch.setattr(onnx_backend, "cached_onnx", broken)
    with caplog.at_level("WARNING", logger="pitchcal.pipeline.detector"):
        cal = Calibrator(weights, refine_image=False)
    assert cal.backend == "torch" and isinstance(cal.detector.keypoint_net, TorchNetwork)
    assert "ONNX backend unavailable" in caplog.text and "no space left on device" in caplog.text
    res = cal.calibrate(_frames()[0])
    assert res.keypoints is not None and np.isfinite(res.keypoints[:, 0]).sum() >= 4
    with pytest.raises(WeightsError, match="no space left"):
        Calibrator(weights, backend="onnx")


def test_sessions_plan_no_memory_pattern_and_give_the_maps_of_one() -> None:
    """pitchcal's sessions run without ONNX Runtime's memory pattern (a pattern per batch size grew the arena) and
    with it the shipped model gives the same maps, bit for bit, whatever batch sizes came before."""
    import onnxruntime as ort

    from pitchcal.pipeline.networks import session_options

    opts = session_options(1)
    assert not opts.enable_mem_pattern and opts.intra_op_num_threads == 1
    x = model_input(_frames(), (480, 270))
    plain = OnnxNetwork(shipped_onnx("keypoints"), threads=1)
    with_pattern = session_options(1)
    with_pattern.enable_mem_pattern = True
    other = ort.InferenceSession(str(shipped_onnx("keypoints")), with_pattern, providers=["CPUExecutionProvider"])
    for batch in (x[:1], x, x[1:]):
        assert np.array_equal(plain(batch).keypoints, other.run(None, {"image": batch})[0])


def test_the_shipped_exports_crop_the_stem_once() -> None:
    """The stem's map (64 channels at half the input resolution) is cut to the kept rows by one ``Slice`` and no
    second one keeps its columns whole: in ONNX Runtime each slice is a copy of the map (3% of a pass)."""
    import onnx

    from pitchcal.models.heads import _cropped

    x = torch.zeros(1, 2, 5, 7)
    assert _cropped(x, 5, 7) is x and _cropped(x, 4, 7).shape == (1, 2, 4, 7) and _cropped(x, 4, 6).shape[-1] == 6
    for path in (shipped_onnx("keypoints"), shipped_tall_onnx()):
        assert path is not None
        nodes = onnx.load(str(path)).graph.node
        made_by = {out: n for n in nodes for out in n.output}
        stem = [n for n in nodes if n.op_type == "Slice" and getattr(made_by.get(n.input[0]), "name", "") == "/backbone/relu/Relu"]
        of_stem = [n for n in nodes if n.op_type == "Slice" and n.input[0] in {out for s in stem for out in s.output}]
        assert len(stem) == 1 and not of_stem, path.name
