"""Synthetic frames: reproducibility, agreement with the metric, occlusion, rendering geometry, the sampler."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from factories import SHARED_DATA, require_shared
from pitchcal.evaluate import evaluate_camera
from pitchcal.pitch import LINE_LINE_SOURCES, SOCCERNET_PITCH, Marking
from pitchcal.polylines import project_polylines
from pitchcal.synth import SynthConfig, SynthFrame, iter_frames, render_frame, sample_camera
from pitchcal.synth.annotator import simulate_annotation
from pitchcal.synth.cameras import CameraSamplerConfig, ViewKind, load_pose_table, pitch_coverage
from pitchcal.synth.frames import frame_rngs, occlusion_test
from pitchcal.synth.scene import SceneConfig
from pitchcal.synth.writer import frame_paths, write_split

SMALL = SynthConfig(image_wh=(320, 180))
CLEAN_SCENE = SceneConfig(
    players=False, half_shadow_prob=0.0, motion_blur_prob=0.0, blur_prob=0.0, noise_sigma_max=0.0, jpeg_prob=0.0,
    overlay_prob=0.0,
)  # fmt: skip


def test_render_frame_same_seed_same_bytes() -> None:
    a, b = render_frame(7, 3, SMALL), render_frame(7, 3, SMALL)
    assert a.image.tobytes() == b.image.tobytes()
    assert json.dumps(a.annotation) == json.dumps(b.annotation)
    assert a.camera.to_json() == b.camera.to_json()
    c = render_frame(7, 4, SMALL)
    assert c.image.tobytes() != a.image.tobytes()
    assert render_frame(8, 3, SMALL).camera.to_json() != a.camera.to_json()


def test_frame_contract_shapes() -> None:
    f = render_frame(0, 1, SMALL)
    assert isinstance(f, SynthFrame)
    assert f.image.shape == (180, 320, 3) and f.image.dtype == np.uint8
    assert f.keypoints.shape == (57, 2) and f.lines.shape == (23, 2, 2)
    assert f.camera.image_wh == (320, 180)
    assert f.occlusion is not None and f.occlusion.shape == (180, 320)


def test_iter_frames_matches_render_frame() -> None:
    it = iter_frames(2, start=5, config=SMALL)
    for index in (5, 6):
        assert next(it).image.tobytes() == render_frame(2, index, SMALL).image.tobytes()


def test_annotation_agrees_with_true_camera() -> None:
    """The GT camera scores Acc@5 = 1 on its annotation; the classes are exactly the metric's visible ones."""
    cfg = replace(SMALL, image_wh=(480, 270))
    for i in range(12):
        f = render_frame(1, i, cfg)
        visible = {m.value for m in project_polylines(f.camera, (480, 270))}
        assert set(f.annotation) == visible
        res = evaluate_camera(f.camera, f.annotation, (480, 270), thresholds=(5.0,))
        assert res.accuracy[0] == pytest.approx(1.0), i


def test_occluded_points_absent_but_classes_kept() -> None:
    """Points under players are dropped except a straight class's extremities and a circle's last two points."""
    cfg = replace(SMALL, image_wh=(480, 270))
    thinned = 0
    for i in range(16):
        f = render_frame(4, i, cfg)
        assert f.occlusion is not None
        occluded = occlusion_test(f.occlusion, cfg.occlusion_margin_px)
        # the same annotation without occlusion: same classes, at least as many points
        ann_rng = frame_rngs(4, i)[3]
        free = simulate_annotation(f.camera, (480, 270), ann_rng)
        assert set(free) == set(f.annotation)
        for name, pts in f.annotation.items():
            uv = np.array([[p["x"] * 479, p["y"] * 269] for p in pts])
            hidden = occluded(uv)
            if Marking.from_name(name).is_conic:
                assert len(pts) >= min(2, len(free[name]))
                if len(pts) > 2:
                    assert not hidden.any()
            else:
                assert not hidden[1:-1].any()
            thinned += len(free[name]) - len(pts)
    assert thinned > 0  # the players did hide some points


def _luma(img: np.ndarray) -> np.ndarray:
    return img.astype(np.float64) @ np.array([0.114, 0.587, 0.299])


@pytest.mark.parametrize("distortion", [0.0, 1.0])
def test_markings_rendered_where_the_camera_projects_them(distortion: float) -> None:
    """Ground line intersections are drawn (bright) at their true projection, with and without distortion."""
    cfg = SynthConfig(
        image_wh=(480, 270),
        cameras=CameraSamplerConfig(other_views_share=0.0, distortion_prob=distortion),
        scene=CLEAN_SCENE,
    )
    ground = [k for k in LINE_LINE_SOURCES if SOCCERNET_PITCH.keypoints[k][2] == 0.0]
    bright, base = [], []
    for i in range(8):
        f = render_frame(9, i, cfg)
        if distortion:
            assert f.camera.has_distortion
        y = _luma(f.image)
        for k in ground:
            u, v = f.keypoints[k]
            if np.isfinite(u) and 3 <= u <= 476 and 3 <= v <= 266:
                bright.append(y[int(round(v)), int(round(u))])
        grass = f.camera.pitch_to_image(
            np.array([[-30.0, -20.0], [30.0, 20.0], [-20.0, 25.0], [20.0, -25.0]])
        )
        for u, v in grass:
            if np.isfinite(u) and 0 <= u < 480 and 0 <= v < 270:
                base.append(y[int(v), int(u)])
    assert len(bright) >= 10 and len(base) >= 4
    assert np.median(bright) > np.median(base) + 40


def test_sampler_other_views() -> None:
    cfg = CameraSamplerConfig(other_views_share=1.0, high_wide_share=0.0)
    rng = np.random.default_rng(0)
    kinds = set()
    for _ in range(30):
        cam, kind = sample_camera(rng, (960, 540), cfg)
        kinds.add(kind)
        assert kind is not ViewKind.BROADCAST
        assert pitch_coverage(cam, (960, 540)) >= cfg.min_pitch_fraction
        assert len(project_polylines(cam, (960, 540))) >= cfg.min_classes
    assert kinds == {ViewKind.BEHIND_GOAL, ViewKind.TACTICAL, ViewKind.CLOSE_UP}


def test_sampler_high_wide_views() -> None:
    """High wide scouting views: 25-45 m up, set back from the near touch line, wide lens, most of the pitch."""
    cfg = CameraSamplerConfig(high_wide_share=1.0, distortion_prob=0.0)
    rng = np.random.default_rng(5)
    xs, ys = np.meshgrid(np.linspace(-52.5, 52.5, 22), np.linspace(-34.0, 34.0, 15))
    pitch_pts = np.column_stack([xs.ravel(), ys.ravel()])
    shown = []
    for _ in range(25):
        cam, kind = sample_camera(rng, (960, 540), cfg)
        assert kind is ViewKind.HIGH_WIDE
        assert 25.0 <= -cam.position[2] <= 45.0 and 40.0 <= cam.position[1] <= 80.0
        hfov = 2 * np.degrees(np.arctan(480.0 / cam.fx))
        assert 60.0 - 1e-6 <= hfov <= 95.0 + 1e-6
        assert pitch_coverage(cam, (960, 540)) >= cfg.min_pitch_fraction
        uv = cam.pitch_to_image(pitch_pts)
        inside = np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] < 960) & (uv[:, 1] >= 0)
        inside &= uv[:, 1] < 540
        shown.append(inside.mean())
    assert min(shown) >= 0.4 and np.median(shown) >= 0.7, shown
    # the default config draws them at about their share, and never with the broadcast-only settings
    rng = np.random.default_rng(6)
    kinds = [sample_camera(rng, (320, 180))[1] for _ in range(150)]
    assert 5 <= kinds.count(ViewKind.HIGH_WIDE) <= 35
    off = CameraSamplerConfig(other_views_share=0.0, high_wide_share=0.0)
    assert all(sample_camera(rng, (320, 180), off)[1] is ViewKind.BROADCAST for _ in range(20))


def test_night_frames_darker_surroundings_exact_labels() -> None:
    """Night frames: the stands and sky (off the floor) are darker than by day; labels stay exact."""
    cams = CameraSamplerConfig(high_wide_share=1.0, distortion_prob=0.0)
    day = SynthConfig(image_wh=(480, 270), cameras=cams, scene=replace(CLEAN_SCENE, night_prob=0.0))
    night = replace(day, scene=replace(CLEAN_SCENE, night_prob=1.0))
    ratios = []
    for i in range(4):
        fd, fn = render_frame(3, i, day), render_frame(3, i, night)
        # same camera stream: same camera, same ground truth
        assert fd.camera.to_json() == fn.camera.to_json()
        np.testing.assert_array_equal(fd.keypoints, fn.keypoints)
        np.testing.assert_array_equal(fd.lines, fn.lines)
        assert json.dumps(fd.annotation) == json.dumps(fn.annotation)
        res = evaluate_camera(fn.camera, fn.annotation, (480, 270), thresholds=(5.0,))
        assert res.accuracy[0] == pytest.approx(1.0), i
        # off the pitch-and-surround floor (ground point beyond 70 m x 50 m, or the sky)
        h, w = 270, 480
        uu, vv = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
        g = fn.camera.image_to_pitch(np.column_stack([uu.ravel(), vv.ravel()]))[:, :2].reshape(h, w, 2)
        with np.errstate(invalid="ignore"):
            off = ~((np.abs(g[..., 0]) < 60.0) & (np.abs(g[..., 1]) < 42.0))
        on = ~off & np.isfinite(g[..., 0])
        if off.mean() < 0.05:
            continue
        ratios.append(_luma(fn.image)[off].mean() / _luma(fd.image)[off].mean())
        # the floodlit pitch stays bright against its surroundings
        assert _luma(fn.image)[on].mean() > _luma(fn.image)[off].mean()
    assert len(ratios) >= 2 and max(ratios) < 0.75, ratios


def test_sampler_rescales_to_image_size() -> None:
    cam, _ = sample_camera(np.random.default_rng(3), (480, 270), CameraSamplerConfig(other_views_share=0.0))
    assert (cam.cx, cam.cy) == (240.0, 135.0)
    assert 100 < cam.fx < 6000


def test_pose_table_is_compact_and_real() -> None:
    table = load_pose_table()
    assert table.shape[1] == 7 and len(table) > 2000
    path = Path(__file__).resolve().parents[1] / "src" / "pitchcal" / "data" / "broadcast_poses.npz"
    assert path.stat().st_size < 200_000


def test_sampler_statistics_match_real_cameras() -> None:
    """With no other views, median focal and camera height are within 10% of the real SoccerNet cameras."""
    src = require_shared(SHARED_DATA / "broadcast-cameras-sn23.jsonl")
    rows = [json.loads(line) for line in src.read_text().splitlines() if line.strip()]
    real_f = np.median([r["x_focal_length"] for r in rows])
    real_h = np.median([-r["position_meters"][2] for r in rows])
    rng = np.random.default_rng(11)
    cfg = CameraSamplerConfig(other_views_share=0.0, high_wide_share=0.0, distortion_prob=0.0)
    cams = [sample_camera(rng, (960, 540), cfg)[0] for _ in range(300)]
    f = np.median([c.fx for c in cams])
    h = np.median([-c.position[2] for c in cams])
    assert abs(f / real_f - 1) < 0.10, (f, real_f)
    assert abs(h / real_h - 1) < 0.10, (h, real_h)
    # correlations are kept: higher cameras look down more steeply in both sets
    tilt = np.array([c.pan_tilt_roll[1] for c in cams])
    assert np.corrcoef(-np.array([c.position[2] for c in cams]), tilt)[0, 1] < 0


def test_write_split_workers_independent_and_resumable(tmp_path: Path) -> None:
    cfg = SynthConfig(image_wh=(160, 90))
    a, b = tmp_path / "a", tmp_path / "b"
    ra = write_split(a, 3, seed=5, config=cfg, workers=1)
    rb = write_split(b, 3, seed=5, config=cfg, workers=2)
    assert all(r.error is None for r in ra + rb)
    for i in range(3):
        for key, pa in frame_paths(a, i).items():
            assert pa.read_bytes() == frame_paths(b, i)[key].read_bytes(), (i, key)
    top_json = sorted(p.name for p in a.glob("*.json"))
    assert top_json == ["00000.json", "00001.json", "00002.json"]
    truth = json.loads(frame_paths(a, 0)["truth"].read_text())
    assert truth["id"] == "00000" and len(truth["keypoints"]) == 57 and len(truth["lines"]) == 23
    # resume: a missing file is re-made with the same bytes, complete frames are skipped
    img = frame_paths(a, 1)["image"]
    before = img.read_bytes()
    img.unlink()
    again = write_split(a, 4, seed=5, config=cfg, workers=1)
    assert [r.skipped for r in again] == [True, False, True, False]
    assert img.read_bytes() == before


def test_write_split_resumes_only_its_own_seed_and_settings(tmp_path: Path) -> None:
    """A rerun with another seed or settings into the same folder writes its own frames (it skipped them all and
    kept the other set's before the run key); the other set's frames beyond n go; a folder without a key (an older
    pitchcal) is written again; the same key resumes."""
    from pitchcal.synth import render_frame
    from pitchcal.synth.writer import RUN_FILE, split_run_key

    cfg = SynthConfig(image_wh=(160, 90))
    out = tmp_path / "split"
    write_split(out, 3, seed=5, config=cfg)
    assert json.loads((out / RUN_FILE).read_text())["run_key"] == split_run_key(5, cfg)["run_key"]
    assert [r.skipped for r in write_split(out, 3, seed=5, config=cfg)] == [True, True, True]
    again = write_split(out, 2, seed=6, config=cfg)
    assert [(r.skipped, r.replaced) for r in again] == [(False, True), (False, True)]
    for i in range(2):
        assert json.loads(frame_paths(out, i)["annotation"].read_text()) == render_frame(6, i, cfg).annotation
    assert not any(p.exists() for p in frame_paths(out, 2).values())  # seed 5's third frame is gone
    assert sorted(p.name for p in out.glob("*.json")) == ["00000.json", "00001.json"]  # the key is no .json
    other = SynthConfig(image_wh=(192, 108))
    assert split_run_key(6, other)["run_key"] != split_run_key(6, cfg)["run_key"]
    assert [r.replaced for r in write_split(out, 2, seed=6, config=other)] == [True, True]
    (out / RUN_FILE).unlink()  # written by a pitchcal without the key: its frames cannot be trusted
    assert [r.replaced for r in write_split(out, 2, seed=6, config=other)] == [True, True]
    assert [r.skipped for r in write_split(out, 2, seed=6, config=other)] == [True, True]


@pytest.mark.slow
def test_write_split_workers_after_opencv_and_torch_threads_ran(tmp_path):
    """A pool forked from a process whose OpenCV/torch thread pools have run deadlocks in the child's first cv2
    call; write_split's forkserver pool must not (run in a subprocess, so a hang is a timeout, not a stuck suite)."""
    import subprocess
    import sys
    import textwrap

    script = tmp_path / "run.py"
    script.write_text(
        textwrap.dedent(f"""
        import cv2, numpy as np, torch
        from pathlib import Path
        from pitchcal.synth.writer import write_split

        if __name__ == "__main__":
            img = np.random.default_rng(0).integers(0, 255, (1080, 1920, 3), dtype=np.uint8)
            for _ in range(3):
                cv2.GaussianBlur(img, (31, 31), 5)
            torch.ones(500, 500) @ torch.ones(500, 500)
            write_split(Path({str(tmp_path / "split")!r}), 4, seed=5, workers=2)
            print("done")
    """)
    )
    r = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=180)
    assert r.returncode == 0 and "done" in r.stdout, r.stderr[-2000:]
    assert len(list((tmp_path / "split").glob("*.jpg"))) == 4
