"""32-keypoint datasets: the layout, label parsing, the import (``pitchcal import-keypoints``) and the
labelled-point metric (``pitchcal evaluate-points``), on real labelled frames and on hand-made stretched ones."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from factories import TESTS_DATA, broadcast_cameras
from pitchcal.camera import Camera
from pitchcal.cli import app
from pitchcal.datasets import kp32
from pitchcal.evaluate.point_metric import evaluate_points, frame_distances

REAL = TESTS_DATA / "real_kp32"
runner = CliRunner()

# The dataset README's table (metres), written out independently of the pitch model.
README_METRES = [
    (-52.5, -34), (-52.5, -20.16), (-52.5, -9.16), (-52.5, 9.16), (-52.5, 20.16), (-52.5, 34),
    (-47, -9.16), (-47, 9.16), (-41.5, 0), (-36, -20.16), (-36, -7.31), (-36, 7.31), (-36, 20.16),
    (0, -34), (0, -9.15), (0, 9.15), (0, 34), (36, -20.16), (36, -7.31), (36, 7.31), (36, 20.16),
    (41.5, 0), (47, -9.16), (47, 9.16), (52.5, -34), (52.5, -20.16), (52.5, -9.16), (52.5, 9.16),
    (52.5, 20.16), (52.5, 34), (-9.15, 0), (9.15, 0),
]  # fmt: skip


def test_layout_matches_the_dataset_table() -> None:
    world = kp32.pitch_points()
    assert world.shape == (32, 3)
    np.testing.assert_allclose(world[:, :2], np.array(README_METRES), atol=0.01)
    assert np.all(world[:, 2] == 0)
    assert len(set(kp32.KP32_KEYPOINTS)) == 32


def test_clip_of_and_ids() -> None:
    assert kp32.clip_of("42ba34_1_4_png_jpg.rf.0123abcd.jpg") == "42ba34"
    assert kp32.clip_of("video_3_120_jpg.rf.ff00.jpg") == "video_3"
    assert kp32.frame_id_of("a.b_c.rf.00.jpg") == "a_b_c_rf_00"


def _label_line(xyv: np.ndarray) -> str:
    return "0 0.5 0.5 1 1 " + " ".join(f"{v:.6f}" for v in xyv.ravel())


def test_parse_yolo_pose_rejects_wrong_field_count_and_text() -> None:
    with pytest.raises(kp32.LabelError, match="fields"):
        kp32.parse_yolo_pose("0 0.5 0.5 1 1 0.1 0.2 2", source="x.txt")
    with pytest.raises(kp32.LabelError, match="number"):
        kp32.parse_yolo_pose("0 0.5 0.5 1 1 " + " ".join(["a"] * 96))
    with pytest.raises(kp32.LabelError, match="no object"):
        kp32.parse_yolo_pose("\n \n")
    raw = kp32.parse_yolo_pose(_label_line(np.tile([0.25, 0.5, 2.0], (32, 1))))
    assert raw.shape == (32, 3)


def test_label_points_convention_and_outside_points() -> None:
    raw = np.zeros((32, 3))
    raw[0] = (0.5, 0.25, 2)
    raw[1] = (1.2, 0.5, 2)  # outside: dropped, reported
    raw[2] = (1.0005, 0.0, 2)  # on the border within the tolerance: clipped
    raw[3] = (0.7, 0.7, 0)  # unlabelled placeholder
    pts, warnings = kp32.label_points(raw, (960, 540))
    assert pts == [(0, 0.5 * 959, 0.25 * 539), (2, 959.0, 0.0)]
    assert len(warnings) == 1 and "point 1 outside" in warnings[0]


def _visible_camera_labels(camera: Camera, min_points: int = 8) -> np.ndarray | None:
    """(32, 3) normalised labels of the points the camera sees inside the frame, or None if too few."""
    world = kp32.pitch_points()
    uv = camera.pitch_to_image(world)
    w, h = camera.image_wh
    inside = np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 5) & (uv[:, 0] <= w - 6) & (uv[:, 1] >= 5)
    inside &= uv[:, 1] <= h - 6
    if inside.sum() < min_points:
        return None
    lab = np.zeros((32, 3))
    lab[inside, 0] = uv[inside, 0] / (w - 1)
    lab[inside, 1] = uv[inside, 1] / (h - 1)
    lab[inside, 2] = 2
    lab[~inside, :2] = 0.3  # placeholders, as the exports write
    return lab


def _stretched_dataset(root: Path, cameras: list[Camera]) -> list[tuple[str, Camera]]:
    """A Roboflow-style export (train/images + train/labels, 640x640 stretched) of frames with known cameras."""
    (root / "train" / "images").mkdir(parents=True)
    (root / "train" / "labels").mkdir(parents=True)
    made = []
    for i, cam in enumerate(cameras):
        lab = _visible_camera_labels(cam)
        if lab is None:
            continue
        img = np.full((540, 960, 3), 60, np.uint8)
        name = f"abc{i:03d}_1_{i}_png_jpg.rf.{i:04d}"
        cv2.imwrite(str(root / "train" / "images" / f"{name}.jpg"), cv2.resize(img, (640, 640)))
        (root / "train" / "labels" / f"{name}.txt").write_text(_label_line(lab) + "\n")
        made.append((kp32.frame_id_of(name + ".jpg"), cam))
        if len(made) == 4:
            break
    return made


def test_import_restores_aspect_and_recovers_known_cameras(tmp_path: Path) -> None:
    made = _stretched_dataset(tmp_path / "ds", broadcast_cameras())
    assert len(made) == 4
    out = tmp_path / "out"
    res = runner.invoke(app, ["import-keypoints", str(tmp_path / "ds"), "--out", str(out), "--no-progress"])
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "summary.json").read_text())
    assert summary["written"] == 4 and summary["skipped"] == 0
    records = {r["id"]: r for r in kp32.read_labels(out / "labels.jsonl")}
    grid = np.stack(np.meshgrid(np.linspace(-52.5, 52.5, 15), np.linspace(-34, 34, 9)), -1).reshape(-1, 2)
    world = np.column_stack([grid, np.zeros(len(grid))])
    for fid, cam in made:
        img = cv2.imread(str(out / f"{fid}.jpg"))
        assert img.shape == (540, 960, 3)  # 16:9 restored from the 640x640 export
        fitted = Camera.from_json(out / "cameras" / f"camera_{fid}.json")
        assert records[fid]["clip"] == fid.split("_")[0]
        assert np.max(frame_distances(fitted, records[fid])) < 0.5
        # the fitted camera is the true one over the visible pitch, not only at the labels
        a, b = cam.pitch_to_image(world), fitted.pitch_to_image(world)
        vis = np.isfinite(a).all(1) & (a[:, 0] >= 0) & (a[:, 0] < 960) & (a[:, 1] >= 0) & (a[:, 1] < 540)
        assert np.median(np.linalg.norm(a[vis] - b[vis], axis=1)) < 1.0
        ann = json.loads((out / f"{fid}.json").read_text())
        assert "Side line top" in ann or "Middle line" in ann or len(ann) >= 2


def test_import_real_frames_reports_bad_files_and_goes_on(tmp_path: Path) -> None:
    ds = tmp_path / "ds"
    shutil.copytree(REAL, ds)
    labels = ds / "valid" / "labels"
    images = ds / "valid" / "images"
    first = sorted(labels.iterdir())[0]
    bad = labels / "bad_1_1_png_jpg.rf.00.txt"
    bad.write_text("0 0.5 0.5 1 1 0.1 0.2 2\n")
    shutil.copy(images / (first.stem + ".jpg"), images / "bad_1_1_png_jpg.rf.00.jpg")
    outside = first.read_text().split()
    idx = next(k for k in range(32) if float(outside[5 + 3 * k + 2]) > 0)
    outside[5 + 3 * idx] = "1.5"
    (labels / "out_1_1_png_jpg.rf.00.txt").write_text(" ".join(outside) + "\n")
    shutil.copy(images / (first.stem + ".jpg"), images / "out_1_1_png_jpg.rf.00.jpg")
    (images / "broken_1_1_png_jpg.rf.00.jpg").write_bytes(b"not a jpeg")
    (labels / "broken_1_1_png_jpg.rf.00.txt").write_text(first.read_text())
    out = tmp_path / "out"
    res = runner.invoke(
        app, ["import-keypoints", str(ds), "--out", str(out), "--no-progress", "--max-rmse", "4"]
    )
    assert res.exit_code == 0, res.output
    assert "outside the image" in res.output
    skipped = {r["id"]: r["reason"] for r in map(json.loads, (out / "skipped.jsonl").read_text().splitlines())}
    assert skipped["bad_1_1_png_jpg_rf_00"].startswith("BAD_LABEL") and "fields" in skipped["bad_1_1_png_jpg_rf_00"]
    assert skipped["broken_1_1_png_jpg_rf_00"].startswith("UNREADABLE_IMAGE")
    records = kp32.read_labels(out / "labels.jsonl")
    ids = {r["id"] for r in records}
    assert "out_1_1_png_jpg_rf_00" in ids  # one point dropped, the frame kept
    assert len(ids & {kp32.frame_id_of(p.name) for p in images.glob("*.jpg")}) >= 6
    for rec in records:
        cam = Camera.from_json(out / "cameras" / f"camera_{rec['id']}.json")
        d = frame_distances(cam, rec)
        assert math.sqrt(float(np.mean(d**2))) <= 4.0 + 1e-6
        assert rec["image_wh"] == [960, 540]
        assert all(0 <= x <= 959 and 0 <= y <= 539 for _, x, y in rec["points"])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["skipped_by_reason"]["BAD_LABEL"] == 1
    assert 0.3 < summary["fit_rmse_median_px"] < 3.0  # the labels' own consistency (~1.3 px)


def test_import_missing_or_empty_dataset_is_a_one_line_error(tmp_path: Path) -> None:
    res = runner.invoke(app, ["import-keypoints", str(tmp_path / "nope"), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "does not exist" in res.output
    (tmp_path / "empty").mkdir()
    res = runner.invoke(app, ["import-keypoints", str(tmp_path / "empty"), "--out", str(tmp_path / "o")])
    assert res.exit_code == 2 and "no images" in res.output


# ------------------------------------------------------------------------------------------------- the metric
def _metric_camera() -> Camera:
    """A camera on the halfway line looking at the right half: the left goal line is behind it."""
    from pitchcal.synth.cameras import camera_from_look_at

    return camera_from_look_at(np.array([0.0, 0.0, -12.0]), np.array([40.0, 0.0, 0.0]), 700.0)


def test_evaluate_points_against_hand_computed_distances(tmp_path: Path) -> None:
    cam = _metric_camera()
    world = kp32.pitch_points()
    uv = cam.pitch_to_image(world)
    k_right = [21, 22, 23]  # right penalty mark and goal-box front corners: in front of the camera
    assert np.isfinite(uv[k_right]).all()
    assert not np.isfinite(cam.pitch_to_image(world[[0]])).all()  # left far corner: behind the camera
    pts_a = [
        [21, uv[21, 0] + 3.0, uv[21, 1] + 4.0],  # 5 px
        [22, uv[22, 0], uv[22, 1] - 12.0],  # 12 px
        [23, uv[23, 0], uv[23, 1]],  # 0 px
        [0, 100.0, 100.0],  # behind the camera: a miss
    ]
    pts_b = [[21, uv[21, 0] + 1.0, uv[21, 1]], [22, uv[22, 0] + 2.0, uv[22, 1]]]  # 1 px, 2 px
    labels = [
        {"id": "a", "clip": "c1", "image_wh": [960, 540], "points": pts_a},
        {"id": "b", "clip": "c1", "image_wh": [960, 540], "points": pts_b},
        {"id": "c", "clip": "c2", "image_wh": [960, 540], "points": pts_b},  # no camera file
    ]
    pred = tmp_path / "pred"
    cam.to_json(pred / "camera_a.json")
    cam.to_json(pred / "camera_b.json")
    summary, rows = evaluate_points(labels, pred, (5, 10))
    assert summary["frames"] == 3 and summary["predicted"] == 2
    assert summary["completeness"] == pytest.approx(2 / 3)
    np.testing.assert_allclose(rows[0]["distances"][:3], [5.0, 12.0, 0.0], atol=1e-6)
    assert rows[0]["distances"][3] == math.inf
    assert summary["pck@5"] == pytest.approx(4 / 6)  # 5, 0, 1, 2 of the six points
    assert summary["pck@10"] == pytest.approx(4 / 6)
    assert summary["acc@5"] == pytest.approx(0.5)  # only frame b
    assert summary["all@5"] == pytest.approx(1 / 3)
    assert summary["median_px"] == pytest.approx(np.median([np.median([5, 12, 0, np.inf]), 1.5]))
    # the CLI: same numbers, JSON without infinities, per-clip table
    (tmp_path / "labels.jsonl").write_text("".join(json.dumps(r) + "\n" for r in labels))
    out_json, per_image = tmp_path / "m.json", tmp_path / "per.jsonl"
    res = runner.invoke(
        app,
        ["evaluate-points", "--labels", str(tmp_path / "labels.jsonl"), "--pred", str(pred), "-t", "5",
         "-t", "10", "--json", str(out_json), "--per-image", str(per_image)],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    data = json.loads(out_json.read_text())
    assert data["pck@5"] == pytest.approx(4 / 6, abs=1e-4) and data["per_clip"]["c2"]["predicted"] == 0
    first = json.loads(per_image.read_text().splitlines()[0])
    assert first["distances"][3] is None


def test_evaluate_points_rescales_cameras_of_another_size(tmp_path: Path) -> None:
    cam = _metric_camera()
    uv = cam.pitch_to_image(kp32.pitch_points()[[21]])[0]
    rec = {"id": "a", "image_wh": [1920, 1080], "points": [[21, 2 * uv[0], 2 * uv[1]]]}
    assert frame_distances(cam, rec)[0] == pytest.approx(0.0, abs=0.05)


def test_evaluate_points_errors(tmp_path: Path) -> None:
    res = runner.invoke(app, ["evaluate-points", "--labels", str(tmp_path / "x.jsonl"), "--pred", str(tmp_path)])
    assert res.exit_code == 2 and "does not exist" in res.output
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"id": "a", "points": []}\nnot json\n')
    res = runner.invoke(app, ["evaluate-points", "--labels", str(bad), "--pred", str(tmp_path)])
    assert res.exit_code == 2 and "bad.jsonl:2" in res.output
    good = tmp_path / "good.jsonl"
    good.write_text('{"id": "a", "points": [[21, 10, 10]]}\n')
    (tmp_path / "camera_a.json").write_text("{broken")
    res = runner.invoke(app, ["evaluate-points", "--labels", str(good), "--pred", str(tmp_path)])
    assert res.exit_code == 0 and "camera_a.json" in res.output


@pytest.mark.slow
def test_demo_real_frames_step(tmp_path: Path) -> None:
    """The demo's real-frame step: the shipped frames are imported, calibrated and scored against their labels."""
    import io

    from rich.console import Console

    from pitchcal import demo

    buf = io.StringIO()
    assert demo._real_step(Console(file=buf, width=200), tmp_path)
    text = buf.getvalue()
    assert "hand-labelled points" in text and "CC BY 4.0" in text
    assert len(list(tmp_path.glob("camera_*.json"))) >= 3
    assert len(list(tmp_path.glob("*_overlay.png"))) >= 3
