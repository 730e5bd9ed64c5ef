"""Inference: the Calibrator's pixel frames, bad input per item, the calibrate / submit commands."""

from __future__ import annotations

import functools
import json
import zipfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from factories import broadcast_cameras, detector_methods, every_detector

torch = pytest.importorskip("torch")

from pitchcal.cli import app  # noqa: E402
from pitchcal.pipeline import Calibrator, WeightsError, default_weights  # noqa: E402
from pitchcal.synth.annotator import true_keypoints  # noqa: E402

runner = CliRunner()


def _plain(text: str) -> str:
    return " ".join(text.replace("│", " ").replace("╭", " ").replace("╰", " ").replace("─", " ").split())


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory) -> tuple[Path, Path]:
    """A tiny randomly initialised keypoint model and line model (fp16 safetensors with pitchcal metadata)."""
    from pitchcal.models.checkpoint import save_weights
    from pitchcal.models.heads import ModelConfig, build_model
    from pitchcal.models.heatmaps import CodecConfig

    d = tmp_path_factory.mktemp("weights")
    torch.manual_seed(0)
    kp = build_model(ModelConfig(task="keypoints", backbone="w18_small", head_channels=8))
    ln = build_model(ModelConfig(task="lines", backbone="w18_small", head_channels=8, num_outputs=23))
    meta = {"model": kp.config.to_dict(), "codec": CodecConfig().to_dict(), "input_wh": [96, 54]}
    save_weights(d / "kp.safetensors", kp, meta, dtype=torch.float16)
    meta = {
        "model": ln.config.to_dict(),
        "codec": CodecConfig(stride=4, sigma=4.0).to_dict(),
        "input_wh": [96, 54],
    }
    save_weights(d / "ln.safetensors", ln, meta, dtype=torch.float16)
    return d / "kp.safetensors", d / "ln.safetensors"


@pytest.fixture(scope="module")
def bad_inputs(tmp_path_factory) -> dict[str, Path]:
    d = tmp_path_factory.mktemp("bad")
    grey = d / "grey.png"
    cv2.imwrite(str(grey), np.full((270, 480, 3), 128, np.uint8))
    tiny = d / "tiny.png"
    cv2.imwrite(str(tiny), np.zeros((1, 1, 3), np.uint8))
    ok, buf = cv2.imencode(".jpg", np.random.default_rng(0).integers(0, 255, (270, 480, 3), dtype=np.uint8))
    corrupt = d / "corrupt.jpg"
    corrupt.write_bytes(buf.tobytes()[:200])  # a JPEG cut after its header
    text = d / "notes.jpg"
    text.write_text("this is not an image\n")
    return {"grey": grey, "tiny": tiny, "corrupt": corrupt, "notes": text}


def test_missing_weights_file_is_a_clear_error(tmp_path):
    with pytest.raises(WeightsError, match="not found"):
        Calibrator(weights_keypoints=tmp_path / "nope.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x00" * 64)
    with pytest.raises(WeightsError, match="cannot load"):
        Calibrator(weights_keypoints=junk)


def test_wrong_task_weights(tiny_weights):
    kp, ln = tiny_weights
    with pytest.raises(WeightsError, match="lines model, expected keypoints"):
        Calibrator(weights_keypoints=ln)


def test_bad_inputs_are_reported_per_item(tiny_weights, bad_inputs):
    cal = Calibrator(*tiny_weights)
    items = [bad_inputs["grey"], bad_inputs["tiny"], bad_inputs["corrupt"], bad_inputs["notes"],
             np.zeros((540, 960), np.uint8), np.zeros((4, 5, 6)), "missing.png"]  # fmt: skip
    res = cal.calibrate_batch(items)
    assert len(res) == len(items)
    assert all(r.camera is None for r in res)
    reasons = [r.reason.split(":")[0] for r in res]
    assert reasons[0] in ("TOO_FEW_POINTS", "DEGENERATE_PLANE", "RMSE_TOO_HIGH", "FOCAL_OUT_OF_RANGE",
                          "OUT_OF_BOUNDS", "CAMERA_BELOW_PITCH", "REFLECTED")  # fmt: skip
    assert reasons[1] == "IMAGE_TOO_SMALL"
    assert reasons[2] == "UNREADABLE_IMAGE" and reasons[3] == "UNREADABLE_IMAGE"
    assert reasons[5] == "INVALID_INPUT" and reasons[6] == "UNREADABLE_IMAGE"
    assert [r.id for r in res][:4] == ["grey", "tiny", "corrupt", "notes"]
    assert res[0].keypoints.shape == (57, 3) and res[0].image_wh == (480, 270)


def _true_keypoints_of(cams_by_size: dict[tuple[int, int], object]):  # type: ignore[no-untyped-def]
    """A Detector's ``detect`` that returns the true keypoints of the camera of each image's size."""

    def detect(_self, imgs):
        kps = []
        for im in imgs:
            cam = cams_by_size[(im.shape[1], im.shape[0])]
            kp = true_keypoints(cam, (im.shape[1], im.shape[0]))
            kps.append(np.column_stack([kp, np.where(np.isfinite(kp[:, 0]), 0.9, 0.0)]))
        return np.array(kps), None

    return detect


def _oracle(cal: Calibrator, cams_by_size: dict[tuple[int, int], object]) -> None:
    """Replace the models by the true keypoints of the image's camera (tests the pixel frames and the solver)."""
    det = getattr(cal, "detector", cal)
    for name, fn in detector_methods(_true_keypoints_of(cams_by_size)).items():
        setattr(det, name, functools.partial(fn, det))


@contextmanager
def _every_calibrator_sees(cam) -> Iterator[None]:
    """Every Calibrator built meanwhile (the CLI builds its own) detects the true keypoints of ``cam``."""
    with every_detector(_true_keypoints_of({(960, 540): cam, (480, 270): cam.rescaled((480, 270))})):
        yield


@pytest.mark.parametrize("wh", [(960, 540), (1280, 720), (640, 480)])
def test_result_is_in_the_input_pixels(tiny_weights, wh):
    cam = broadcast_cameras(5)[3].rescaled(wh, from_wh=(960, 540))
    cal = Calibrator(*tiny_weights)
    _oracle(cal, {wh: cam})
    r = cal.calibrate(np.zeros((wh[1], wh[0], 3), np.uint8))
    assert r.camera is not None, r.reason
    assert r.camera.image_wh == wh
    g = cam.image_to_pitch(np.array([[wh[0] * 0.5, wh[1] * 0.8], [wh[0] * 0.2, wh[1] * 0.6]]))
    err = np.linalg.norm(r.camera.pitch_to_image(g) - cam.pitch_to_image(g), axis=1)
    assert err.max() < 0.01 * wh[0]
    assert 0 < r.confidence <= 1 and r.inliers.sum() >= 5


def test_calibrate_cli_batch_goes_on_and_resumes(tmp_path, tiny_weights, bad_inputs):
    cam = broadcast_cameras(5)[3]
    d = tmp_path / "in"
    d.mkdir()
    good = d / "good.png"
    cv2.imwrite(str(good), np.zeros((540, 960, 3), np.uint8))
    for p in bad_inputs.values():
        (d / p.name).write_bytes(p.read_bytes())
    (d / "good.json").write_text("{}")  # annotations next to images are not inputs
    out = tmp_path / "out"
    with _every_calibrator_sees(cam):
        args = ["calibrate", str(d), "--out", str(out), "--weights-keypoints", str(tiny_weights[0]),
                "--batch", "2", "--overlay", "--size", "960x540", "--list"]  # fmt: skip
        r = runner.invoke(app, args)
        assert r.exit_code == 0, r.output
        assert "tiny: no camera (IMAGE_TOO_SMALL" in r.output and "good: camera, confidence" in r.output
        s = json.loads((out / "summary.json").read_text())
        assert s["inputs"] == 5 and s["found"] >= 1
        reasons = {x["id"]: x["reason"].split(":")[0] for x in s["not_found_items"]}
        assert reasons["tiny"] == "IMAGE_TOO_SMALL" and reasons["corrupt"] == "UNREADABLE_IMAGE"
        assert reasons["notes"] == "UNREADABLE_IMAGE"
        files = sorted(p.name for p in out.iterdir())
        assert "camera_good.json" in files and "good_overlay.png" in files and "good_minimap.png" in files
        assert not any(
            f.startswith(("camera_tiny", "camera_corrupt", "camera_notes", "tiny_", "notes_")) for f in files
        )
        assert not any(f.endswith(".tmp") for f in files)
        saved = json.loads((out / "camera_good.json").read_text())
        assert len(saved["homography"]) == 3 and 0 < saved["confidence"] <= 1
        assert saved["principal_point"] == [480.0, 270.0]
        r = runner.invoke(app, args)
        assert r.exit_code == 0, r.output
        # resumed: only the two unreadable files are tried again (they may have been mid-copy)
        assert json.loads((out / "summary.json").read_text())["processed_now"] == 2
        # a folder of an older version, whose records name the run key "signature", resumes the same way
        res = out / "results.jsonl"
        res.write_text(res.read_text().replace('"run_key":', '"signature":'))
        r = runner.invoke(app, args)
        assert r.exit_code == 0, r.output
        assert json.loads((out / "summary.json").read_text())["processed_now"] == 2
        # other settings into the same folder: nothing of the first run is reused
        r = runner.invoke(app, [*args, "--no-flip-test"])
        assert r.exit_code == 0, r.output
        assert "came from other weights or settings" in r.output
        s = json.loads((out / "summary.json").read_text())
        assert s["processed_now"] == 5 and s["resumed"] == 0


def test_calibrate_cli_rerun_removes_outdated_cameras(tmp_path, tiny_weights):
    """A rerun with other settings that finds no camera leaves no camera file of the earlier run behind."""
    cam = broadcast_cameras(5)[3]
    d = tmp_path / "in"
    d.mkdir()
    cv2.imwrite(str(d / "good.png"), np.zeros((540, 960, 3), np.uint8))
    out = tmp_path / "out"
    args = ["calibrate", str(d), "--out", str(out), "--weights-keypoints", str(tiny_weights[0])]
    with _every_calibrator_sees(cam):
        assert runner.invoke(app, args).exit_code == 0
        assert not (out / "good_overlay.png").exists()
        args.append("--overlay")  # asked for later: the resumed run draws the pictures of the cameras it has
        assert runner.invoke(app, args).exit_code == 0
        assert json.loads((out / "summary.json").read_text())["processed_now"] == 1
    assert (out / "camera_good.json").exists() and (out / "good_overlay.png").exists()
    r = runner.invoke(app, [*args, "--no-flip-test"])  # the untrained tiny model: no camera
    assert r.exit_code == 0, r.output
    assert json.loads((out / "summary.json").read_text())["found"] == 0
    assert not (out / "camera_good.json").exists() and not (out / "good_overlay.png").exists()


def test_calibrate_cli_missing_weights(tmp_path, bad_inputs):
    out = tmp_path / "out"
    r = runner.invoke(app, ["calibrate", str(bad_inputs["grey"]), "--out", str(out),
                            "--weights-keypoints", str(tmp_path / "none.safetensors")])  # fmt: skip
    assert r.exit_code == 1 and "not found" in _plain(r.output)
    assert not out.exists()


def test_calibrate_cli_id_clash(tmp_path, tiny_weights):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    for d in (a, b):
        cv2.imwrite(str(d / "x.png"), np.zeros((54, 96, 3), np.uint8))
    r = runner.invoke(app, ["calibrate", str(a), str(b), "--out", str(tmp_path / "o"),
                            "--weights-keypoints", str(tiny_weights[0])])  # fmt: skip
    assert r.exit_code != 0 and "two inputs have the id" in _plain(r.output)


def test_submit_zip_layout(tmp_path, tiny_weights):
    imgs = tmp_path / "challenge"
    imgs.mkdir()
    for i in range(3):
        cv2.imwrite(str(imgs / f"{i:05d}.jpg"), np.full((540, 960, 3), 90, np.uint8))
    out = tmp_path / "sub" / "submission.zip"
    r = runner.invoke(app, ["submit", "--images", str(imgs), "--out", str(out),
                            "--weights-keypoints", str(tiny_weights[0])])  # fmt: skip
    assert r.exit_code == 0, r.output
    with zipfile.ZipFile(out) as z:
        names = z.namelist()
    assert all("/" not in n and n.startswith("camera_") for n in names)  # flat; grey frames give none


@pytest.mark.slow
def test_default_model_end_to_end():
    if default_weights("keypoints") is None:
        pytest.skip("the embedded default model is not shipped yet")
    from pitchcal.evaluate import evaluate_camera
    from pitchcal.synth import render_frame

    cal = Calibrator()
    frames = [render_frame(424242, i) for i in range(8)]
    res = cal.calibrate_batch([f.image for f in frames])
    found = [(f, r) for f, r in zip(frames, res, strict=True) if r.camera is not None]
    assert len(found) >= 5
    acc = [float(evaluate_camera(r.camera, f.annotation, (960, 540), (10.0,)).accuracy[0]) for f, r in found]
    assert np.median(acc) > 0.5


@pytest.mark.slow
def test_soccernet_folder_to_evaluation(tmp_path, tiny_weights):
    """The real-data path on a SoccerNet-format split written by the synthetic writer: calibrate -> evaluate."""
    from pitchcal.camera import Camera
    from pitchcal.synth.writer import write_split

    split = tmp_path / "data" / "valid"
    write_split(split, 3, seed=777)
    truth = {
        p.stem.removeprefix("camera_"): Camera.from_json(p) for p in (split / "cameras").glob("camera_*.json")
    }
    def oracle(self, imgs):  # the true keypoints of each frame, found by its pixels' identity
        out = []
        for im in imgs:
            fid = next(k for k, v in frames.items() if v.shape == im.shape and np.array_equal(v, im))
            kp = true_keypoints(truth[fid], (960, 540))
            out.append(np.column_stack([kp, np.where(np.isfinite(kp[:, 0]), 0.9, 0.0)]))
        return np.array(out), None

    frames = {p.stem: cv2.imread(str(p)) for p in split.glob("*.jpg")}
    with every_detector(oracle):
        pred = tmp_path / "pred"
        r = runner.invoke(app, ["calibrate", str(tmp_path / "data"), "--out", str(pred), "--size", "960x540",
                                "--weights-keypoints", str(tiny_weights[0])])  # fmt: skip
        assert r.exit_code == 0, r.output
    assert len(list(pred.glob("camera_*.json"))) == 3
    js = tmp_path / "eval.json"
    r = runner.invoke(app, ["evaluate", "--gt", str(split), "--pred", str(pred), "--json", str(js), "--no-progress",
                            "--workers", "1"])  # fmt: skip
    assert r.exit_code == 0, r.output
    ev = json.loads(js.read_text())
    assert ev["completeness"] == 1.0 and ev["score"] > 0.9


@pytest.mark.parametrize("task", ["keypoints", "lines"])
def test_flip_test_is_exactly_mirror_equivariant(tiny_weights, task):
    """With flip_test, the output for the mirrored image is the mirrored, left/right-relabelled output.

    Fails if the flip axis, the keypoint/line permutation or the averaging were wrong (a plain model is not
    equivariant at all)."""
    from pitchcal.pitch import SOCCERNET_PITCH

    det = Calibrator(*tiny_weights, flip_test=True, backend="torch").detector
    x = np.random.default_rng(1).random((1, 3, 54, 96), dtype=np.float32)
    both = np.concatenate([x, x[..., ::-1]])
    if task == "keypoints":
        out = det._forward(both, None)[0]
        perm = SOCCERNET_PITCH.keypoint_permutation(-1.0, 1.0)
        mirrored = out[1:, :, :, ::-1].copy()
        mirrored[:, :57] = out[1:, :, :, ::-1][:, perm]
        plain = det.keypoint_net(both).keypoints
    else:
        out = det._forward(both, both)[1]
        perm = SOCCERNET_PITCH.line_permutation(-1.0, 1.0)
        mirrored = out[1:, :, :, ::-1][:, perm]
        plain = det.line_net(both).line_maps
    np.testing.assert_allclose(mirrored, out[:1], rtol=1e-4, atol=1e-5)
    assert not np.allclose(plain[:1], plain[1:, :, :, ::-1], atol=1e-5)  # the plain model is not symmetric


def test_the_mirrored_pass_gives_the_flip_tests_maps_with_a_line_model(tiny_weights):
    """The adaptive flip test's second pass (the mirrors of some images of a direct pass) gives the maps of the
    flip test in one pass, for the keypoint and the line network."""
    det = Calibrator(*tiny_weights, flip_test=True, backend="torch").detector
    imgs = [np.random.default_rng(k).integers(0, 255, (54, 96, 3), dtype=np.uint8) for k in range(3)]
    x, lx = det._inputs(imgs)
    want = det._forward(x[[0, 2]], None if lx is None else lx[[0, 2]])
    _, _, direct = det.detect_direct(imgs)
    got = det.mirrored_maps(direct, [0, 2])
    assert want[1] is not None and got[1] is not None and got[2] is not None and want[2] is not None
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-4, atol=1e-5)


def test_flip_merge_picks_the_relabelling_that_agrees():
    """The merge is the direct definition (both relabellings built, the one agreeing more with the direct maps
    kept, then averaged): image 0's mirror follows the left <-> right relabelling, image 1's the 180° remap on top
    (a view along the long axis); a wrong permutation or choice moves maps to other labels."""
    from pitchcal.pitch import SOCCERNET_PITCH

    k = 57
    flip = torch.from_numpy(SOCCERNET_PITCH.keypoint_permutation(-1.0, 1.0))
    rotate = torch.from_numpy(SOCCERNET_PITCH.keypoint_permutation(-1.0, -1.0))
    torch.manual_seed(3)
    direct = torch.softmax(4 * torch.randn(2, k + 1, 9, 16), dim=1)

    def mirror_of(maps: torch.Tensor, perm: torch.Tensor) -> torch.Tensor:
        out = maps.clone()
        out[:k] = maps[:k][torch.argsort(perm)]
        return (out + 0.05 * torch.rand_like(out)).flip(-1)

    both = torch.stack([direct[0], direct[1], mirror_of(direct[0], flip), mirror_of(direct[1], flip[rotate])])
    back = both[2:].flip(-1)
    flipped = back.clone()
    flipped[:, :k] = back[:, flip]
    rotated = flipped.clone()
    rotated[:, :k] = flipped[:, rotate]
    agree_f = (direct[:, :k] * flipped[:, :k]).sum(dim=(1, 2, 3))
    agree_r = (direct[:, :k] * rotated[:, :k]).sum(dim=(1, 2, 3))
    assert (agree_r > agree_f).tolist() == [False, True]
    expected = 0.5 * (direct + torch.stack([flipped[0], rotated[1]]))
    from pitchcal.pipeline.tta import merge_keypoint_flip

    torch.testing.assert_close(torch.from_numpy(merge_keypoint_flip(both.numpy(), 2)), expected)


def test_flip_merge_in_place_keeps_the_bits_of_the_whole_map_merge():
    """The merge flips the mirrored maps back channel by channel and can write over the direct maps (no copy of
    the whole maps): the result is the same to the last bit as the merge of whole flipped copies it replaced
    (the same inner products, the same sums), and the mirrored maps are left as they were."""
    from pitchcal.pipeline.tta import (
        _FLIP_ALL,
        _FLIP_ROTATE_ALL,
        FLIP_ROTATE_KEYPOINTS,
        merge_flipped,
        merge_keypoint_flip,
    )
    from pitchcal.pitch import FLIP_KEYPOINTS

    rng = np.random.default_rng(5)
    logits = 4 * rng.standard_normal((6, 58, 9, 16)).astype(np.float32)
    both = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
    both[5] = both[2, _FLIP_ROTATE_ALL, :, ::-1]  # image 2's mirror along the long axis: the 180° remap is chosen
    n = 3

    direct, back = both[:n], np.ascontiguousarray(both[n:, :, :, ::-1])
    flat_d, flat_b = direct.reshape(n, 58, -1), back.reshape(n, 58, -1)
    want = np.empty_like(direct)
    chosen = []
    for b in range(n):
        agree_f = sum(float(np.dot(flat_d[b, i], flat_b[b, j])) for i, j in enumerate(FLIP_KEYPOINTS))
        agree_r = sum(float(np.dot(flat_d[b, i], flat_b[b, j])) for i, j in enumerate(FLIP_ROTATE_KEYPOINTS))
        chosen.append(agree_r > agree_f)
        np.add(direct[b], back[b, _FLIP_ROTATE_ALL if agree_r > agree_f else _FLIP_ALL], out=want[b])
    want *= np.float32(0.5)
    assert chosen[2] and not all(chosen)

    mirrored_before = both[n:].copy()
    np.testing.assert_array_equal(merge_flipped(both[:n].copy(), both[n:]), want)
    work = both.copy()
    got = merge_keypoint_flip(work, n, in_place=True)
    assert np.shares_memory(got, work[:n])
    np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(work[n:], mirrored_before)
