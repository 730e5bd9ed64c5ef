"""Pitch coordinates: image <-> pitch round trips on real cameras, and the `project` / `minimap` commands."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from factories import SHARED_DATA, broadcast_cameras, require_shared
from pitchcal.camera import Camera
from pitchcal.cli import app
from pitchcal.draw import valid_view_mask

WH = (960, 540)
GRID = np.column_stack(
    [a.ravel() for a in np.meshgrid(np.linspace(-60, 60, 61), np.linspace(-40, 40, 41))] + [np.zeros(61 * 41)]
)


def _distortion(rng: np.random.Generator, cam: Camera) -> np.ndarray:
    """Broadcast-lens-like distortion for this camera's field of view: radial terms that move the image corner
    by up to ~8 % (k1) and ~3 % (k2, k3, and a rational k4), tangential / thin-prism terms up to ~0.5 %."""
    rc2 = (cam.cx / cam.fx) ** 2 + (cam.cy / cam.fy) ** 2  # squared normalised radius of the image corner
    d = np.zeros(12)
    d[0] = rng.uniform(-0.08, 0.08) / rc2
    d[1] = rng.uniform(-0.03, 0.03) / rc2**2
    d[2] = rng.uniform(-0.01, 0.01) / rc2**3
    d[3] = rng.uniform(-0.02, 0.02) / rc2
    rc = np.sqrt(rc2)
    d[6:8] = rng.uniform(-0.003, 0.003, 2) / rc
    d[8:12] = rng.uniform(-0.002, 0.002, 4) / np.array([rc, rc**3, rc, rc**3])
    return d


def _round_trip_errors(cam: Camera, world: np.ndarray, z: float = 0.0) -> np.ndarray:
    uv = cam.pitch_to_image(world)
    vis = (
        np.all(np.isfinite(uv), axis=1)
        & (uv[:, 0] >= 0)
        & (uv[:, 0] < WH[0])
        & (uv[:, 1] >= 0)
        & (uv[:, 1] < WH[1])
    )
    vis &= valid_view_mask(cam, world, WH)  # points a real lens shows (not folded in by the polynomial)
    back = cam.image_to_pitch(uv[vis], z=z)
    e = np.linalg.norm(back - world[vis], axis=1)
    return np.where(np.isfinite(e), e, np.inf)


@pytest.mark.slow
def test_round_trip_all_real_cameras_with_distortion():
    path = require_shared(SHARED_DATA / "broadcast-cameras-sn23.jsonl")
    cams = [Camera.from_dict(json.loads(x)) for x in path.read_text().splitlines() if x.strip()]
    assert len(cams) == 2444
    rng = np.random.default_rng(0)
    n, worst = 0, 0.0
    for cam in cams:
        for c in (cam, cam.with_distortion(_distortion(rng, cam))):
            e = _round_trip_errors(c, GRID)
            n += len(e)
            worst = max(worst, float(e.max(initial=0.0)))
    assert n > 1_000_000
    assert worst < 1e-3  # 1 mm


def test_round_trip_fixture_cameras_and_heights():
    rng = np.random.default_rng(1)
    for cam in broadcast_cameras(20):
        c = cam.with_distortion(_distortion(rng, cam))
        assert _round_trip_errors(c, GRID).max(initial=0) < 1e-3
        head = GRID.copy()
        head[:, 2] = -1.8  # a player's head
        assert _round_trip_errors(c, head, z=-1.8).max(initial=0) < 1e-3


def test_folded_points_are_not_visible():
    """A strong barrel lens folds far-away pitch points into the image: they are not "visible"."""
    from pitchcal.camera import distortion_fold_radius

    cam = broadcast_cameras(1)[0]
    rc2 = (cam.cx / cam.fx) ** 2 + (cam.cy / cam.fy) ** 2
    cam = cam.with_distortion([-0.2 / rc2] + [0.0] * 11)
    fold = distortion_fold_radius(cam.distortion)
    assert abs(fold - np.sqrt(rc2 / 0.6)) < 0.01 * fold  # r (1 + k1 r^2) peaks at r^2 = -1 / (3 k1)
    uv = cam.pitch_to_image(GRID)
    inside = (
        np.all(np.isfinite(uv), axis=1)
        & (uv[:, 0] >= 0)
        & (uv[:, 0] < 960)
        & (uv[:, 1] >= 0)
        & (uv[:, 1] < 540)
    )
    pc = cam.world_to_camera(GRID)
    r = np.linalg.norm(pc[:, :2] / pc[:, 2:3], axis=1)
    folded = inside & (r > 1.2 * fold)
    assert folded.any()  # the fixture really folds points in
    assert not valid_view_mask(cam, GRID[folded], WH).any()
    assert valid_view_mask(cam, GRID[inside & (r < 0.9 * fold)], WH).all()
    back = cam.image_to_pitch(uv[folded])
    assert not np.any(np.linalg.norm(back - GRID[folded], axis=1) < 1.0)  # never the folded point itself


def test_above_horizon_is_nan():
    cam = broadcast_cameras(1)[0]
    g = cam.image_to_pitch(np.array([[480.0, -5000.0], [480.0, 500.0]]))
    assert np.isnan(g[0]).all() and np.isfinite(g[1]).all()


# ---------------------------------------------------------------------------------------------- CLI
runner = CliRunner()


def _plain(text: str) -> str:
    """CLI output without rich's box drawing and line wrapping."""
    return " ".join(text.replace("│", " ").replace("╭", " ").replace("╰", " ").replace("─", " ").split())


def _csv(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text)))


def test_project_cli_forward_and_inverse(tmp_path):
    cam = broadcast_cameras(1)[0].with_distortion([-0.1] + [0.0] * 11)
    cam_path = tmp_path / "camera_x.json"
    cam.to_json(cam_path, homography=cam.homography().tolist(), confidence=0.9)
    world = np.array([[0.0, 0.0, 0.0], [-10.0, 20.0, 0.0], [30.0, 30.0, 0.0]])
    uv = cam.pitch_to_image(world)
    pts = tmp_path / "players.csv"
    rows = ["id,team,x,y"] + [f"{i},{'ab'[i % 2]},{u:.6f},{v:.6f}" for i, (u, v) in enumerate(uv)]
    rows.append("9,a,480,-99999")  # above the horizon
    pts.write_text("\n".join(rows) + "\n")
    out = tmp_path / "pitch.csv"
    r = runner.invoke(app, ["project", "--camera", str(cam_path), "--points", str(pts), "--out", str(out)])
    assert r.exit_code == 0, r.output
    got = _csv(out.read_text())
    assert [g["id"] for g in got] == ["0", "1", "2", "9"] and got[0]["team"] == "a"
    xy = np.array([[float(g["pitch_x"]), float(g["pitch_y"])] for g in got[:3]])
    assert np.allclose(xy, world[:, :2], atol=1e-3)
    assert got[3]["pitch_x"] == ""
    # inverse: metres back to pixels
    inv = tmp_path / "inv.csv"
    r = runner.invoke(
        app, ["project", "--camera", str(cam_path), "--points", str(out), "--x-column", "pitch_x",
              "--y-column", "pitch_y", "--inverse", "--out", str(inv)],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    back = _csv(inv.read_text())
    assert np.allclose([[float(b["u"]), float(b["v"])] for b in back[:3]], uv, atol=0.02)


def test_project_cli_with_video_cameras(tmp_path):
    cams = broadcast_cameras(3)
    lines = [
        {"index": 0, "camera": cams[0].to_dict()},
        {"index": 5, "camera": None},
        {"index": 10, "camera": cams[2].to_dict()},
    ]
    jl = tmp_path / "cameras.jsonl"
    jl.write_text("".join(json.dumps(x) + "\n" for x in lines))
    g = np.array([[5.0, 10.0, 0.0]])
    u0, u2 = cams[0].pitch_to_image(g)[0], cams[2].pitch_to_image(g)[0]
    pts = tmp_path / "p.csv"
    pts.write_text(f"frame,x,y\n0,{u0[0]},{u0[1]}\n5,100,100\n10,{u2[0]},{u2[1]}\n7,1,1\n")
    r = runner.invoke(app, ["project", "--cameras", str(jl), "--points", str(pts)])
    assert r.exit_code == 0, r.output
    got = _csv(r.stdout)
    assert abs(float(got[0]["pitch_x"]) - 5) < 1e-3 and abs(float(got[2]["pitch_y"]) - 10) < 1e-3
    assert got[1]["pitch_x"] == "" and got[3]["pitch_x"] == ""
    assert "2 without a camera" in r.stderr


def test_project_cli_bad_input(tmp_path):
    cam_path = tmp_path / "camera.json"
    broadcast_cameras(1)[0].to_json(cam_path)
    pts = tmp_path / "p.csv"
    pts.write_text("a,b\n1,2\n")
    r = runner.invoke(app, ["project", "--camera", str(cam_path), "--points", str(pts)])
    assert r.exit_code != 0 and "no column 'x'" in _plain(r.output)
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    pts.write_text("x,y\n1,2\n")
    r = runner.invoke(app, ["project", "--camera", str(bad), "--points", str(pts)])
    assert r.exit_code != 0 and "misses key" in _plain(r.output)


def test_minimap_cli(tmp_path):
    import cv2

    cams = broadcast_cameras(2)
    cam_path = tmp_path / "camera.json"
    cams[0].to_json(cam_path)
    pts = tmp_path / "p.csv"
    pts.write_text("id,team,pitch_x,pitch_y\n1,a,0,0\n2,b,20,10\n3,b,,\n")
    png = tmp_path / "mm.png"
    r = runner.invoke(
        app,
        [
            "minimap",
            "--camera",
            str(cam_path),
            "--points",
            str(pts),
            "--out",
            str(png),
            "--label-column",
            "id",
        ],
    )
    assert r.exit_code == 0, r.output
    img = cv2.imread(str(png))
    assert img is not None and img.shape == (int(round(80 * 8)), int(round(117 * 8)), 3)
    # per-frame mp4 from cameras.jsonl
    jl = tmp_path / "cameras.jsonl"
    jl.write_text("".join(json.dumps({"index": i, "camera": cams[i % 2].to_dict()}) + "\n" for i in range(5)))
    mp4 = tmp_path / "mm.mp4"
    pts.write_text("frame,x,y\n0,0,0\n3,10,-5\n")
    r = runner.invoke(app, ["minimap", "--cameras", str(jl), "--points", str(pts), "--out", str(mp4)])
    assert r.exit_code == 0, r.output
    cap = cv2.VideoCapture(str(mp4))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 5
    cap.release()
    from _video_helpers import is_faststart

    assert is_faststart(mp4)
    d = tmp_path / "frames"
    r = runner.invoke(app, ["minimap", "--cameras", str(jl), "--out", str(d)])
    assert r.exit_code == 0, r.output
    assert len(list(d.glob("minimap_*.png"))) == 5
