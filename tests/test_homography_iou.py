"""IoU_part / IoU_whole (pitchcal.evaluate.homography_iou) against an independent re-implementation of the
published rasterising code, known geometry, the file conventions and the CLI."""

from __future__ import annotations

import dataclasses
import json

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from factories import broadcast_cameras
from pitchcal.camera import Camera
from pitchcal.cli import app
from pitchcal.evaluate.homography_iou import (
    TEMPLATE_YD,
    HomographyFileError,
    evaluate_homography_folders,
    homography_ious,
    iou_whole_image,
    read_homography,
    template_H_image_from_camera,
    template_H_pitch,
)

W, H = 1280, 720
L_YD, W_YD = TEMPLATE_YD


# ------------------------------------------------------------------ reference: the published procedure, by raster
def ref_iou_part(pred: np.ndarray, gt: np.ndarray) -> float:
    """KpSFR's ``calc_iou_part`` (ericsujw/KpSFR metrics.py), re-written: an all-white 1280x720 frame warped by
    each homography into the 115 x 74 template raster with OpenCV (bilinear, zero border); every non-zero cell
    counts."""
    frame = np.full((H, W), 255, np.uint8)
    masks = [
        cv2.warpPerspective(frame, h, (115, 74), flags=cv2.INTER_LINEAR, borderValue=0) > 0
        for h in (gt, pred)
    ]
    inter = np.count_nonzero(masks[0] & masks[1])
    union = np.count_nonzero(masks[0] | masks[1])
    return inter / union if union else 0.0


def ref_iou_whole(pred: np.ndarray, gt: np.ndarray) -> float:
    """Jiang et al.'s ``get_model_whole_iou_rasterization`` as TVCalib ports it, re-written with OpenCV: the
    template (a 74 x 115 raster of ones) and the canvas (4 x zoomed out, 296 x 460) in normalised coordinates
    [-0.5, 0.5]; the canvas samples the template through ``G P^-1`` (normalised), bilinear, kept where >= 0.5."""
    n = np.array([[1 / L_YD, 0, -0.5], [0, 1 / W_YD, -0.5], [0, 0, 1]])  # yards -> normalised template
    mapping = n @ gt @ np.linalg.inv(pred) @ np.linalg.inv(n) @ np.diag([4.0, 4.0, 1.0])
    u, v = np.meshgrid(np.linspace(-0.5, 0.5, 460), np.linspace(-0.5, 0.5, 296))
    pts = np.stack([u, v, np.ones_like(u)], axis=-1) @ mapping.T
    with np.errstate(divide="ignore", invalid="ignore"):
        un, vn = pts[..., 0] / pts[..., 2], pts[..., 1] / pts[..., 2]
    un, vn = (
        np.nan_to_num(un, nan=9.0, posinf=9.0, neginf=9.0),
        np.nan_to_num(vn, nan=9.0, posinf=9.0, neginf=9.0),
    )
    ones = np.ones((74, 115), np.float32)

    def sample(x: np.ndarray, y: np.ndarray) -> np.ndarray:  # grid_sample, align_corners=False, zero padding
        mx, my = ((x + 0.5) * 115 - 0.5).astype(np.float32), ((y + 0.5) * 74 - 0.5).astype(np.float32)
        return cv2.remap(ones, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0) >= 0.5

    out, target = sample(np.clip(un, -9, 9), np.clip(vn, -9, 9)), sample(4 * u, 4 * v)
    return np.count_nonzero(out & target) / np.count_nonzero(out | target)


def _pairs() -> list[tuple[np.ndarray, np.ndarray]]:
    """(pred, gt) template_H_image pairs from real broadcast poses (1280x720) and perturbed copies of them."""
    out = []
    for k, cam in enumerate(broadcast_cameras(8)):
        cam = cam.rescaled((W, H))
        pan, tilt, roll = cam.pan_tilt_roll
        off = [(1.5, 0.0, 1.04), (-0.8, 0.6, 0.97), (0.3, -0.4, 1.0), (0.0, 0.0, 1.1)][k % 4]
        wrong = dataclasses.replace(
            Camera.from_pan_tilt_roll(
                pan + off[0], tilt + off[1], roll, cam.position, cam.fx * off[2], (W, H)
            )
        )
        g, p = template_H_image_from_camera(cam), template_H_image_from_camera(wrong)
        assert g is not None and p is not None
        out.append((p, g))
    return out


class TestHomographyIous:
    def test_matches_the_published_raster_code(self) -> None:
        pairs = _pairs()
        part, whole = homography_ious(np.stack([p for p, _ in pairs]), np.stack([g for _, g in pairs]))
        ref_part = np.array([ref_iou_part(p, g) for p, g in pairs])
        ref_whole = np.array([ref_iou_whole(p, g) for p, g in pairs])
        assert 0.3 < ref_part.min() < 0.99 and ref_whole.min() < 0.99  # the perturbations matter
        np.testing.assert_allclose(part, ref_part, atol=1e-3)  # OpenCV's 1/32 px fixed point at the edges
        np.testing.assert_allclose(whole, ref_whole, atol=1e-3)

    def test_perfect_prediction_is_one(self) -> None:
        _, g = _pairs()[0]
        part, whole = homography_ious(g, g)
        assert part[0] == 1.0 and whole[0] == 1.0

    def test_template_shift_gives_the_overlap_ratio(self) -> None:
        # pred = shift(dx) o gt: the whole template moves dx yards, IoU_whole = (L - dx) / (L + dx)
        _, g = _pairs()[1]
        dx = 6.0
        p = np.array([[1, 0, dx], [0, 1, 0], [0, 0, 1.0]]) @ g
        _, whole = homography_ious(p, g)
        assert whole[0] == pytest.approx((L_YD - dx) / (L_YD + dx), abs=0.01)

    def test_bad_pairs_are_nan_not_an_error(self) -> None:
        _, g = _pairs()[0]
        part, whole = homography_ious(np.stack([np.zeros((3, 3)), g]), np.stack([g, g]))
        assert np.isnan(part[0]) and np.isnan(whole[0]) and part[1] == 1.0

    def test_shape_mismatch_raises(self) -> None:
        with pytest.raises(ValueError, match="same shape"):
            homography_ious(np.eye(3)[None].repeat(2, 0), np.eye(3))


def ref_iou_whole_image(pred: np.ndarray, gt: np.ndarray) -> float:
    """KpSFR's ``calc_iou_whole_with_poly``, re-written with OpenCV's convex polygon intersection (the fixtures'
    quadrilaterals are convex): the frame's corners through ``gt`` and back through ``pred^-1``, IoU'd with the
    frame."""
    corners = np.array([[0, 0], [W - 1, 0], [W - 1, H - 1], [0, H - 1]], np.float64)[:, None]
    quad = cv2.perspectiveTransform(cv2.perspectiveTransform(corners, gt), np.linalg.inv(pred))[:, 0]
    frame = corners[:, 0].astype(np.float32)
    inter, _ = cv2.intersectConvexConvex(frame, quad.astype(np.float32))
    union = cv2.contourArea(frame) + cv2.contourArea(quad.astype(np.float32)) - inter
    return float(inter / union)


class TestIouWholeImage:
    def test_matches_the_polygon_code(self) -> None:
        pairs = _pairs()
        ours = iou_whole_image(np.stack([p for p, _ in pairs]), np.stack([g for _, g in pairs]))
        ref = np.array([ref_iou_whole_image(p, g) for p, g in pairs])
        assert ref.min() < 0.95
        np.testing.assert_allclose(ours, ref, atol=1e-4)  # float32 in OpenCV

    def test_image_shift_gives_the_overlap_ratio(self) -> None:
        # pred = gt o shift(-dx px): the frame's quadrilateral is the frame moved dx px, IoU = (W-1-dx)/(W-1+dx)
        _, g = _pairs()[2]
        dx = 40.0
        p = g @ np.array([[1, 0, -dx], [0, 1, 0], [0, 0, 1.0]])
        assert iou_whole_image(p, g)[0] == pytest.approx((W - 1 - dx) / (W - 1 + dx), abs=1e-9)

    def test_a_crossed_quadrilateral_is_zero_and_singular_is_nan(self) -> None:
        # P^-1 G sends the frame's corners to a bow-tie (the horizon crosses the frame): shapely calls it invalid
        _, g = _pairs()[0]
        src = np.array([[0, 0], [W - 1, 0], [W - 1, H - 1], [0, H - 1]], np.float32)
        bow = np.array([[0, 0], [W - 1, H - 1], [W - 1, 0], [0, H - 1]], np.float32)
        m = cv2.getPerspectiveTransform(src, bow)
        assert iou_whole_image(g @ np.linalg.inv(m), g)[0] == 0.0
        assert np.isnan(iou_whole_image(np.zeros((3, 3)), g)[0])


def test_camera_homography_maps_the_centre_mark_to_the_template_centre() -> None:
    cam = broadcast_cameras(1)[0].rescaled((W, H))
    px = cam.pitch_to_image(np.array([[0.0, 0.0, 0.0], [52.5, 34.0, 0.0]]))  # centre mark, a corner (+x, +y)
    h = template_H_image_from_camera(cam)
    assert h is not None
    q = np.column_stack([px, np.ones(2)]) @ h.T
    np.testing.assert_allclose(q[:, :2] / q[:, 2:], [[L_YD / 2, W_YD / 2], [L_YD, W_YD]], atol=0.02)
    np.testing.assert_allclose(template_H_pitch() @ [52.5, 34.0, 1.0], [L_YD, W_YD, 1.0], atol=0.01)


def _write_fixture(tmp_path):  # noqa: ANN001, ANN202 - pytest's tmp_path
    gt_dir, pred_dir = tmp_path / "gt", tmp_path / "pred"
    gt_dir.mkdir()
    pred_dir.mkdir()
    cams = [c.rescaled((W, H)) for c in broadcast_cameras(4)]
    for i, cam in enumerate(cams, 1):
        g = template_H_image_from_camera(cam)
        assert g is not None
        if i % 2:
            (gt_dir / f"{i}.homographyMatrix").write_text(
                "\n".join(" ".join(f"{v:.10g}" for v in r) for r in g)
            )
        else:
            np.save(gt_dir / f"{i}_homography.npy", g)
    cams[0].to_json(pred_dir / "camera_1.json")  # a camera JSON
    np.save(pred_dir / "2_homography.npy", template_H_image_from_camera(cams[1]) * 3.0)  # any scale
    (pred_dir / "3.homographyMatrix").write_text("1 2 3")  # unreadable: that frame's error
    return gt_dir, pred_dir  # frame 4: no prediction


def test_folders_read_both_conventions(tmp_path) -> None:  # noqa: ANN001
    gt_dir, pred_dir = _write_fixture(tmp_path)
    frames, summary = evaluate_homography_folders(gt_dir, pred_dir)
    assert [f.id for f in frames] == ["1", "2", "3", "4"]
    assert frames[0].iou_part == pytest.approx(1.0) and frames[0].iou_whole == pytest.approx(1.0)
    assert frames[1].iou_part == pytest.approx(1.0)
    assert frames[2].error is not None and "9 numbers" in frames[2].error
    assert frames[3].missing
    assert summary.frames == 4 and summary.predicted == 2 and summary.completeness == 0.5
    with pytest.raises(HomographyFileError):
        evaluate_homography_folders(tmp_path / "nope", pred_dir)


def test_read_homography_text_matches_npy(tmp_path) -> None:  # noqa: ANN001
    h = np.array([[0.1, 0.02, 5.0], [0.0, 0.3, 20.0], [1e-4, 2e-3, 2.0]])
    (tmp_path / "a.homographyMatrix").write_text(" ".join(map(repr, h.ravel().tolist())))
    np.save(tmp_path / "b.npy", h)
    np.testing.assert_allclose(read_homography(tmp_path / "a.homographyMatrix"), h / 2.0)
    np.testing.assert_allclose(read_homography(tmp_path / "b.npy"), h / 2.0)


def test_cli(tmp_path) -> None:  # noqa: ANN001
    gt_dir, pred_dir = _write_fixture(tmp_path)
    res = CliRunner().invoke(
        app,
        [
            "evaluate-homography",
            "--gt",
            str(gt_dir),
            "--pred",
            str(pred_dir),
            "--json",
            str(tmp_path / "s.json"),
            "--csv",
            str(tmp_path / "f.csv"),
        ],  # fmt: skip
    )
    assert res.exit_code == 0, res.output
    assert "IoU_part  mean 1.0000" in res.output and "completeness 0.5000" in res.output
    assert json.loads((tmp_path / "s.json").read_text())["predicted"] == 2
    assert (tmp_path / "f.csv").read_text().splitlines()[4].startswith("4,,,,,missing")
    bad = CliRunner().invoke(app, ["evaluate-homography", "--gt", str(tmp_path), "--pred", str(pred_dir)])
    assert bad.exit_code == 2 and "no <id>.homographyMatrix" in bad.output
