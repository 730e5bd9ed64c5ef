"""The Python API of the README: ``pitchcal.Calibrator`` without torch at ``import pitchcal``, one call for one
frame and for many; ``pitchcal calibrate --keypoints-out`` feeds ``pitchcal evaluate-keypoints`` (issue 18)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

FRAMES = sorted((Path(__file__).resolve().parent / "data" / "real_kp32" / "valid" / "images").glob("*.jpg"))


def test_import_pitchcal_does_not_import_torch_and_calibrator_is_lazy() -> None:
    code = (
        "import sys, pitchcal\n"
        "assert 'torch' not in sys.modules, 'import pitchcal imported torch'\n"
        "assert 'Calibrator' in dir(pitchcal)\n"
        "from pitchcal.pipeline import Calibrator\n"
        "assert pitchcal.Calibrator is Calibrator\n"
        "try:\n    pitchcal.NoSuchThing\nexcept AttributeError:\n    pass\nelse:\n    raise SystemExit(1)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


def test_scipy_optimize_comes_with_the_calibrator_not_with_the_imports() -> None:
    """No module imports SciPy's optimiser at its top (its 0.4 s import would delay every command's start); a
    Calibrator prefetches it in a thread, and a missing module does not raise there."""
    code = (
        "import sys\n"
        "import pitchcal, pitchcal.cli.app, pitchcal.pipeline.folder, pitchcal.video.pipeline, pitchcal.calibrate.core\n"
        "assert 'scipy.optimize' not in sys.modules, 'an import pulled scipy.optimize'\n"
        "from pitchcal._lazy import prefetch\n"
        "prefetch('no_such_module_pitchcal', 'json').join(10)\n"
        "prefetch('scipy.optimize').join(60)\n"
        "assert 'scipy.optimize' in sys.modules\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr


@pytest.fixture(scope="module")
def cal():  # type: ignore[no-untyped-def]
    pytest.importorskip("torch")
    import pitchcal

    return pitchcal.Calibrator(flip_test=False)


@pytest.mark.slow
def test_one_image_gives_one_result_and_a_list_gives_a_list(cal) -> None:  # type: ignore[no-untyped-def]
    from pitchcal.pipeline import ImageResult, load_image

    assert len(FRAMES) >= 2
    one = cal(FRAMES[0])
    assert isinstance(one, ImageResult) and one.id == FRAMES[0].stem and one.keypoints is not None
    many = cal([FRAMES[0], str(FRAMES[1])])
    assert isinstance(many, list) and [r.id for r in many] == [FRAMES[0].stem, FRAMES[1].stem]
    assert all(r.reason is None or not r.reason.startswith("INVALID_INPUT") for r in many)
    np.testing.assert_allclose(many[0].keypoints, one.keypoints, atol=1e-3)  # type: ignore[arg-type]
    img = load_image(FRAMES[0])
    assert isinstance(cal(img), ImageResult)  # an array is one image
    batch = cal(np.stack([img, img]))  # an (N, H, W, 3) stack is a batch
    assert isinstance(batch, list) and len(batch) == 2
    assert cal(()) == []


@pytest.mark.slow
def test_keypoints_from_elsewhere_give_the_same_camera(cal) -> None:  # type: ignore[no-untyped-def]
    """``calibrate_keypoints`` (keypoints of another detector, or a cached model pass) runs the same engine,
    image refinement and confidence as ``calibrate``; a wrong shape is a clear error, a bad image a reason."""
    r = cal(FRAMES[0])
    assert r.camera is not None and r.keypoints is not None
    again = cal.calibrate_keypoints(FRAMES[0], r.keypoints, id="x")
    assert again.id == "x" and again.camera is not None
    np.testing.assert_allclose(again.camera.homography(), r.camera.homography(), rtol=1e-9)
    assert again.confidence == pytest.approx(r.confidence)
    assert again.image_refinement is not None and again.image_refinement["judged_candidates"] >= 0
    with pytest.raises(ValueError, match="57, 3"):
        cal.calibrate_keypoints(FRAMES[0], r.keypoints[:10])
    bad = cal.calibrate_keypoints(FRAMES[0].with_suffix(".missing"), r.keypoints)
    assert bad.camera is None and bad.reason is not None and bad.reason.startswith("UNREADABLE_IMAGE")


@pytest.mark.slow
def test_calibrate_keypoints_out_feeds_evaluate_keypoints(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    from pitchcal.cli import app

    runner = CliRunner()
    frames = tmp_path / "frames"
    res = runner.invoke(app, ["synth", "--n", "2", "--out", str(frames), "--width", "480", "--height", "270"])
    assert res.exit_code == 0, res.output
    truth = tmp_path / "truth.jsonl"
    res = runner.invoke(
        app, ["keypoints", "--annotations", str(frames), "--out", str(truth), "--workers", "1"]
    )
    assert res.exit_code == 0, res.output
    out, kp = tmp_path / "cams", tmp_path / "kp.jsonl"
    common = ["calibrate", str(frames), "--out", str(out), "--size", "960x540", "--no-flip-test"]
    res = runner.invoke(app, common)  # a first run without the keypoints
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, [*common, "--keypoints-out", str(kp)])  # computes them again
    assert res.exit_code == 0, res.output
    recs = [json.loads(x) for x in kp.read_text().splitlines()]
    assert [r["id"] for r in recs] == ["00000", "00001"]
    assert all(len(r["keypoints"]) == 57 and len(r["confidence"]) == 57 for r in recs)
    res = runner.invoke(app, [*common, "--keypoints-out", str(kp)])  # resumed: the file is still whole
    assert res.exit_code == 0 and "2 from an earlier run" in res.output, res.output
    assert [json.loads(x) for x in kp.read_text().splitlines()] == recs
    metrics = tmp_path / "m.json"
    res = runner.invoke(
        app, ["evaluate-keypoints", "--truth", str(truth), "--pred", str(kp), "--json", str(metrics)]
    )
    assert res.exit_code == 0, res.output
    m = json.loads(metrics.read_text())
    assert m["images"] == 2 and m["missing_predictions"] == 0 and not m["errors"]
    assert m["matched"] >= 4 and m["median_l2_px"] < 15.0, m
