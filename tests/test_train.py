"""Training pieces: flip relabelling, augmentations, losses against hand-computed values, configs."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from factories import broadcast_cameras
from pitchcal.camera import Camera
from pitchcal.pitch import FLIP_KEYPOINTS, FLIP_LINES, LINE_MODEL_CLASSES, Keypoint, Marking
from pitchcal.synth.annotator import true_keypoints, true_lines
from pitchcal.train.data import AugmentConfig, Record, augment, flip_record
from pitchcal.train.loop import config_from_dict, load_config
from pitchcal.train.losses import adaptive_wing, awl_weight_map, gmse, heatmap_loss, mse

WH = (960, 540)


def _mirrored_camera(cam: Camera, w: int) -> Camera:
    """The camera whose image is ``cam``'s image flipped left-right, looking at the x -> -x mirrored world."""
    s = np.diag([-1.0, 1.0, 1.0])
    return Camera(cam.fx, cam.fy, w - 1 - cam.cx, cam.cy, s @ cam.rotation @ s, s @ cam.position)


def _record(cam: Camera) -> Record:
    return Record(
        np.zeros((WH[1], WH[0], 3), np.uint8),
        true_keypoints(cam, WH),
        np.ones(57, bool),
        true_lines(cam, WH),
        np.ones(23, bool),
        WH,
    )


def test_flip_permutation_names() -> None:
    assert FLIP_KEYPOINTS[Keypoint.L_GOAL_TL_POST] == Keypoint.R_GOAL_TR_POST
    assert FLIP_KEYPOINTS[Keypoint.CENTER_MARK] == Keypoint.CENTER_MARK
    assert FLIP_KEYPOINTS[Keypoint.BL_PITCH_CORNER] == Keypoint.BR_PITCH_CORNER
    idx = {m: i for i, m in enumerate(LINE_MODEL_CLASSES)}
    assert (
        FLIP_LINES[idx[Marking.from_name("Big rect. left top")]]
        == idx[Marking.from_name("Big rect. right top")]
    )
    assert (FLIP_KEYPOINTS[FLIP_KEYPOINTS] == np.arange(57)).all()


@pytest.mark.parametrize("cam", broadcast_cameras(6))
def test_flip_relabelling_matches_the_mirrored_camera(cam: Camera) -> None:
    cam = dataclasses.replace(cam, distortion=np.zeros(12))
    flipped = flip_record(_record(cam))
    twin = _mirrored_camera(cam, WH[0])
    want_kp = true_keypoints(twin, WH)
    np.testing.assert_allclose(flipped.keypoints, want_kp, atol=1e-6)
    want_lines = true_lines(twin, WH)
    assert (np.isfinite(flipped.lines[:, 0, 0]) == np.isfinite(want_lines[:, 0, 0])).all()
    vis = np.isfinite(want_lines[:, 0, 0])
    got = np.sort(flipped.lines[vis], axis=1)
    np.testing.assert_allclose(got, np.sort(want_lines[vis], axis=1), atol=1e-4)
    assert np.isfinite(want_kp).any()


def test_flip_image_and_annotation() -> None:
    img = np.zeros((4, 6, 3), np.uint8)
    img[1, 0] = 255
    rec = Record(
        img,
        np.full((57, 2), np.nan),
        np.ones(57, bool),
        np.full((23, 2, 2), np.nan),
        np.ones(23, bool),
        (6, 4),
        {"Big rect. left top": [{"x": 0.25, "y": 0.5}]},
    )
    out = flip_record(rec)
    assert out.image_bgr[1, 5].tolist() == [255, 255, 255]
    assert out.annotation == {"Big rect. right top": [{"x": 0.75, "y": 0.5}]}


def test_augment_probabilities_zero_is_identity_and_one_changes() -> None:
    cam = broadcast_cameras(1)[0]
    rec = _record(cam)
    rec.image_bgr[:] = 100
    off = AugmentConfig(p_flip=0, p_noise=0, p_color=0)
    same = augment(rec, off, np.random.default_rng(0))
    assert np.array_equal(same.image_bgr, rec.image_bgr)
    np.testing.assert_array_equal(same.keypoints, rec.keypoints)
    on = augment(rec, AugmentConfig(p_flip=1, p_noise=1, p_color=1), np.random.default_rng(0))
    assert not np.array_equal(on.image_bgr, rec.image_bgr)
    np.testing.assert_array_equal(on.keypoints, flip_record(rec).keypoints)


def test_mse_and_mask() -> None:
    pred = torch.zeros(1, 2, 2, 2)
    target = torch.ones(1, 2, 2, 2)
    target[0, 1] = 3.0
    assert float(mse(pred, target)) == pytest.approx(5.0)
    assert float(mse(pred, target, torch.tensor([[1.0, 0.0]]))) == pytest.approx(1.0)


def test_adaptive_wing_hand_computed() -> None:
    alpha, omega, eps, theta = 2.1, 14.0, 1.0, 0.5
    # small error branch: y = 0, yhat = 0.3 -> omega ln(1 + 0.3^2.1)
    small = omega * math.log1p(0.3**2.1)
    got = adaptive_wing(torch.tensor([0.3]).view(1, 1, 1, 1), torch.zeros(1, 1, 1, 1), use_weight_map=False)
    assert float(got) == pytest.approx(small, rel=1e-5)
    # large error branch: y = 1, yhat = 0.2 (|d| = 0.8 >= theta)
    p = alpha - 1.0
    a = omega * (1 / (1 + (theta / eps) ** p)) * p * (theta / eps) ** (p - 1) / eps
    c = theta * a - omega * math.log1p((theta / eps) ** p)
    large = a * 0.8 - c
    got = adaptive_wing(torch.tensor([0.2]).view(1, 1, 1, 1), torch.ones(1, 1, 1, 1), use_weight_map=False)
    assert float(got) == pytest.approx(large, rel=1e-5)
    # continuity at theta
    y = torch.ones(1, 1, 1, 1)
    below = adaptive_wing(y - (theta - 1e-4), y, use_weight_map=False)
    above = adaptive_wing(y - (theta + 1e-4), y, use_weight_map=False)
    assert float(below) == pytest.approx(float(above), abs=1e-2)


def test_awl_weight_map_dilates_foreground() -> None:
    t = torch.zeros(1, 1, 5, 5)
    t[0, 0, 2, 2] = 0.9
    w = awl_weight_map(t)
    assert float(w[0, 0, 1:4, 1:4].min()) == 11.0 and float(w[0, 0, 0, 0]) == 1.0
    assert int((w == 11.0).sum()) == 9


def test_gmse_and_sum() -> None:
    pred, target = torch.zeros(1, 1, 1, 1), torch.ones(1, 1, 1, 1)
    assert float(gmse(pred, target)) == pytest.approx(math.exp(-1 / 32))
    total = heatmap_loss("mse+gmse", pred, target)
    assert float(total) == pytest.approx(1 + math.exp(-1 / 32))
    with pytest.raises(ValueError, match="unknown loss"):
        heatmap_loss("l1", pred, target)


def test_config_rejects_unknown_and_wrong_types(tmp_path) -> None:
    cfg = config_from_dict(
        {"data": {"input_wh": [320, 180]}, "stages": [{"loss": "awl", "lr": 1e-4}]}, "lines"
    )
    assert cfg.data.input_wh == (320, 180) and cfg.model.task == "lines" and cfg.model.num_outputs == 23
    assert cfg.resolved_codec.stride == 4 and cfg.stages[0].loss == "awl"
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['lr_max'\]"):
        config_from_dict({"stages": [{"lr_max": 1}]}, "keypoints")
    with pytest.raises(ValueError, match="data.batch_size: expected an integer"):
        config_from_dict({"data": {"batch_size": "8"}}, "keypoints")
    p = tmp_path / "c.yaml"
    p.write_text("model:\n  backbone: w18\n  colour: red\n")
    with pytest.raises(ValueError, match="colour"):
        load_config(p, "keypoints")


def test_shipped_configs_load() -> None:
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "configs"
    files = sorted(root.glob("*.yaml"))
    assert {"default_keypoints.yaml", "default_lines.yaml"} <= {f.name for f in files}
    for f in files:
        if "line_head" in f.name:  # pitchcal train-line-head's own config
            from pitchcal.train.line_head import load_line_head_config

            assert load_line_head_config(f).codec.scheme == "ridge"
            continue
        task = "lines" if "lines" in f.name else "keypoints"
        cfg = load_config(f, task)
        assert cfg.task == task


def test_folder_source_derives_targets_and_flips(tmp_path) -> None:
    """A SoccerNet-format folder built from synthetic frames: derived targets match the exact ones."""
    import json

    import cv2

    from pitchcal.synth import render_frame
    from pitchcal.train.data import FolderSource, FrameDataset

    frame = render_frame(7, 0)
    cv2.imwrite(str(tmp_path / "a.jpg"), frame.image, [cv2.IMWRITE_JPEG_QUALITY, 95])
    (tmp_path / "a.json").write_text(json.dumps(frame.annotation))
    (tmp_path / "b.jpg").write_bytes(b"not an image")
    (tmp_path / "b.json").write_text("{}")
    src = FolderSource(tmp_path, (480, 270))
    assert len(src) == 2 and src.record(1) is None
    rec = src.record(0)
    exact = (frame.keypoints + 0.5) * 0.5 - 0.5
    both = np.isfinite(rec.keypoints).all(1) & np.isfinite(exact).all(1)
    assert both.sum() >= 4
    assert np.abs(rec.keypoints[both] - exact[both]).max() < 2.0
    flipped = src.record(0, flip=True)
    fb = np.isfinite(flipped.keypoints).all(1) & np.isfinite(rec.keypoints[FLIP_KEYPOINTS]).all(1)
    mirrored = rec.keypoints[FLIP_KEYPOINTS].copy()
    mirrored[:, 0] = 479 - mirrored[:, 0]
    assert fb.sum() >= 4 and np.abs(flipped.keypoints[fb] - mirrored[fb]).max() < 1.0
    # derived targets are cached, images are not (a real training set would not fit in memory twice)
    assert set(src._labels) == {(0, False), (1, False), (0, True)} and src._labels[(1, False)] is None
    assert src._images == {(1, False): None}
    np.testing.assert_array_equal(src.record(0).image_bgr, rec.image_bgr)
    ds = FrameDataset(src, augment_config=AugmentConfig())
    sample = ds[1]  # the unreadable frame falls back to the good one
    assert sample["image"].shape == (3, 270, 480) and sample["keypoints"].shape == (57, 2)


def _synth_root(root, n_train: int = 4, n_valid: int = 2, wh=(128, 72)):
    """A SoccerNet-Calibration root (train/, valid/) written by ``pitchcal synth`` at a tiny size."""
    from typer.testing import CliRunner

    from pitchcal.cli import app

    for split, n, seed in (("train", n_train, 11), ("valid", n_valid, 12)):
        args = ["synth", "--n", str(n), "--out", str(root / split), "--seed", str(seed)]
        res = CliRunner().invoke(app, [*args, "--width", str(wh[0]), "--height", str(wh[1])])
        assert res.exit_code == 0, res.output
    return root


def test_resolve_folder_root_and_split(tmp_path) -> None:
    from pitchcal.train.data import resolve_folder

    root = _synth_root(tmp_path / "sn", n_train=2, n_valid=1)
    assert resolve_folder(root) == (root / "train", root / "valid")
    assert resolve_folder(root / "train") == (root / "train", None)


def test_mixed_dataset_batches_hold_the_configured_ratio(tmp_path) -> None:
    """A folder written by ``pitchcal synth`` mixed with synthetic frames: exact per-batch ratio, seeded."""
    from pitchcal.train.data import DataConfig, MixedDataset, make_train_dataset

    root = _synth_root(tmp_path / "sn", n_train=6)
    cfg = DataConfig(input_wh=(128, 72), synthetic_fraction=0.25, synth={"image_wh": [128, 72]})
    ds, val = make_train_dataset([str(root), "synthetic"], cfg, AugmentConfig(), seed=3)
    assert isinstance(ds, MixedDataset) and val == str(root / "valid")
    assert len(ds) == 8  # ceil(6 / 0.75): every folder frame once + 2 synthetic
    kinds = [ds.kind(i) for i in range(len(ds))]
    for b in range(0, len(ds), 4):  # batch 4 at f = 0.25: exactly one synthetic frame per batch
        assert sum(k == "synthetic" for k, _ in kinds[b : b + 4]) == 1
    assert sorted(j for k, j in kinds if k == "folder") == list(range(6))
    again, _ = make_train_dataset([str(root), "synthetic"], cfg, AugmentConfig(), seed=3)
    assert [again.kind(i) for i in range(len(ds))] == kinds  # seeded
    ds.set_epoch(1)
    kinds1 = [ds.kind(i) for i in range(len(ds))]
    syn0 = {j for k, j in kinds if k == "synthetic"}
    syn1 = {j for k, j in kinds1 if k == "synthetic"}
    assert not syn0 & syn1  # fresh synthetic frames every epoch
    assert [j for k, j in kinds1 if k == "folder"] != [j for k, j in kinds if k == "folder"]  # reshuffled
    # two DDP processes: each rank's positions keep the ratio and together they cover the folder
    ddp = MixedDataset(ds.folder, ds.synthetic, 0.5, world=2, seed=3)
    for rank in (0, 1):
        ks = [ddp.kind(i)[0] for i in range(rank, len(ddp), 2)]
        assert all(ks[p : p + 2].count("synthetic") == 1 for p in range(0, len(ks) - 1, 2))
    assert {ddp.kind(i)[1] for i in range(len(ddp)) if ddp.kind(i)[0] == "folder"} == set(range(6))
    # real samples: both kinds, the model input size, flagged
    ds.set_epoch(0)
    samples = [ds[i] for i in range(4)]
    assert [bool(s["synthetic"]) for s in samples] == [k == "synthetic" for k, _ in kinds[:4]]
    assert all(s["image"].shape == (3, 72, 128) and s["keypoints"].shape == (57, 2) for s in samples)


def test_mixed_data_rejects_two_folders_and_bad_fraction(tmp_path) -> None:
    from pitchcal.train.data import DataConfig, make_train_dataset

    with pytest.raises(ValueError, match="synthetic_fraction"):
        DataConfig(synthetic_fraction=1.0)
    with pytest.raises(ValueError, match="one folder"):
        make_train_dataset([str(tmp_path), str(tmp_path)], DataConfig(), None)


def test_stage_target_selects_the_encoder() -> None:
    """A stage's ``target: blob`` changes the training targets, not the decoding codec."""
    import dataclasses as dc

    from pitchcal.train.loop import Runner, TrainStageConfig

    cfg = config_from_dict({"data": {"input_wh": [128, 72]}}, "lines")
    runner = Runner(cfg, torch.device("cpu"), amp=False)
    lines = np.full((1, 23, 2, 2), np.nan, np.float32)
    lines[0, 0] = [[21.5, 17.5], [101.5, 49.5]]
    batch = {"lines": torch.from_numpy(lines), "lines_known": torch.ones(1, 23, dtype=torch.bool)}
    blob = runner.targets(batch, "blob")["heatmaps"][0, 0]
    gauss = runner.targets(batch)["heatmaps"][0, 0]
    assert float(blob[4, 6]) == pytest.approx(0.790931, abs=1e-5)  # a blob neighbour (hand value)
    assert float(gauss[4, 6]) == pytest.approx(math.exp(-1 / 32), abs=1e-6)  # sigma-4 Gaussian
    assert runner.codec.config.target == "gaussian" and runner.encoder("blob").config.target == "blob"
    assert dc.replace(runner.codec.config, target="blob") == runner.encoder("blob").config
    with pytest.raises(ValueError, match="stage target"):
        TrainStageConfig(target="box")


def test_train_state_reads_the_counters_of_every_version() -> None:
    """state.pt keeps its counters as a plain dict: one written before a key existed (stage_elapsed) resumes."""
    from pitchcal.train.loop import TrainState

    old = {"stage": 1, "stage_epoch": 3, "epoch": 8, "best": -0.7, "stale": 0, "best_stage_loss": 0.62,
           "elapsed": 64.0, "step": 464}  # fmt: skip
    st = TrainState.from_counters(old)
    assert st.step == 464 and st.stage == 1 and st.stage_elapsed == 0.0
    assert TrainState.from_counters(st.to_counters()) == st
    st.next_stage()
    assert (st.stage, st.stage_epoch, st.stale, st.best_stage_loss, st.step) == (2, 0, 0, math.inf, 464)
    with pytest.raises(ValueError, match="unknown counters"):
        TrainState.from_counters({**old, "bogus": 1})
