"""From a tracker's output to players in metres, on a synthetic broadcast with true cameras and true player paths.

The clip is one smooth pan/tilt/zoom shot (25 fps); ``pitchcal video --every 5`` is played by
:func:`pitchcal.players.calibrate_video` with a detector that answers noisy single-frame fits on every fifth frame,
so four frames in five get interpolated cameras. Players run straight lines at known speeds; their foot points
are projected with the true camera of every frame (plus pixel noise) and written as a CSV and a MOT file.
"""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from _video_helpers import WH, OracleDetector, gt_sequence, per_frame_results, write_video
from pitchcal.cli import app
from pitchcal.geometry.rotations import interpolate_rotation, rotation_matrices, rotation_vectors
from pitchcal.players import (
    PlayersInputError,
    TrackConfig,
    calibrate_video,
    complete_cameras_file,
    interpolate_camera,
    load_cameras,
    project_detections,
    read_detections,
    smooth_tracks,
)

FPS = 25.0
N_FRAMES = 51  # frames 0..50: with --every 5 the last frame is a calibrated one
EVERY = 5
BOX_WH = (16.0, 48.0)  # a player's box in pixels; the foot point is its bottom centre

runner = CliRunner()


def _players(n: int = 8, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Start points (n, 2) metres near the view's centre and constant velocities (n, 2) m/s of 2-6 m/s."""
    rng = np.random.default_rng(seed)
    start = np.column_stack([rng.uniform(-12, 8, n), rng.uniform(-8, 10, n)])
    ang, speed = rng.uniform(0, 2 * np.pi, n), np.linspace(2.0, 6.0, n)
    return start, np.column_stack([np.cos(ang), np.sin(ang)]) * speed[:, None]


def _csv_rows(text: str) -> list[dict[str, str]]:
    return list(csv.DictReader(io.StringIO(text.lstrip("\ufeff"))))


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """(folder, video, true cameras, true positions (frames, players, 2), velocities, cameras result)."""
    d = tmp_path_factory.mktemp("players")
    cams, _ = gt_sequence(N_FRAMES, shots=((0.0, 50.0, -14.0, 8.0),))
    video = write_video(d / "clip.mp4", cams, fps=FPS)
    res = per_frame_results(cams, seed=2, noise_px=1.0, miss=0.0)
    vc = calibrate_video(video, d / "out", every=EVERY, detector=OracleDetector(res))
    start, vel = _players()
    t = np.arange(N_FRAMES)[:, None, None] / FPS
    truth = start[None] + t * vel[None]
    rng = np.random.default_rng(7)
    csv_lines, mot_lines = ["frame,id,x,y"], []
    for f, cam in enumerate(cams):
        uv = cam.pitch_to_image(np.column_stack([truth[f], np.zeros(len(start))]))
        uv += rng.normal(0, 0.5, uv.shape)
        for p, (u, v) in enumerate(uv):
            left, top = round(float(u) - BOX_WH[0] / 2, 2), round(float(v) - BOX_WH[1], 2)
            csv_lines.append(f"{f},{p + 1},{left + BOX_WH[0] / 2!r},{top + BOX_WH[1]!r}")
            mot_lines.append(f"{f + 1},{p + 1},{left},{top},{BOX_WH[0]},{BOX_WH[1]},0.9,-1,-1,-1")
    (d / "det.csv").write_text("\n".join(csv_lines) + "\n")
    (d / "det.txt").write_text("\n".join(mot_lines) + "\n")
    return d, video, cams, truth, vel, vc


# ---------------------------------------------------------------------------------------------- cameras
def test_interpolate_rotation_is_the_geodesic():
    a = rotation_matrices(np.array([0.1, -0.2, 0.3]))
    b = a @ rotation_matrices(np.array([0.0, 0.4, 0.0]))
    mid = interpolate_rotation(a, b, 0.5)
    assert np.allclose(rotation_vectors(a.T @ mid), [0.0, 0.2, 0.0], atol=1e-12)
    assert np.allclose(interpolate_rotation(a, b, np.array([0.0, 1.0])), [a, b], atol=1e-12)
    with pytest.raises(ValueError, match="expected two"):
        interpolate_rotation(np.eye(2), b, 0.5)


def test_interpolated_camera_between_true_ones_is_close():
    cams, _ = gt_sequence(11, shots=((0.0, 50.0, -14.0, 8.0),))
    mid = interpolate_camera(cams[0], cams[10], 0.5)
    ground = np.array([[0.0, 0.0, 0.0], [-20.0, 10.0, 0.0], [15.0, -20.0, 0.0]])
    err = np.linalg.norm(mid.pitch_to_image(ground) - cams[5].pitch_to_image(ground), axis=1)
    assert err.max() < 2.0  # pixels, over a 0.4 s gap of a moving pan and zoom


def test_calibrate_video_gives_every_frame_a_camera(clip):
    d, video, cams, _, _, vc = clip
    assert list(vc) == list(range(N_FRAMES))
    assert all(vc[f] is not None for f in vc)
    assert {vc.source(f) for f in vc if f % EVERY} == {"interpolated"}
    assert all(vc.source(f) != "interpolated" for f in vc if f % EVERY == 0)
    lines = [json.loads(x) for x in (d / "out" / "cameras.jsonl").read_text().splitlines()]
    assert [r["index"] for r in lines] == list(range(N_FRAMES))
    fp = lines[0]["video"]
    assert (
        fp["frames"] == N_FRAMES and fp["frame_wh"] == list(WH) and fp["size_bytes"] == video.stat().st_size
    )
    assert abs(lines[7]["timestamp"] - 7 / FPS) < 1e-3
    assert load_cameras(d / "out").fingerprint == fp
    before = (d / "out" / "cameras.jsonl").read_text()
    assert complete_cameras_file(d / "out", video, EVERY) == N_FRAMES - N_FRAMES // EVERY - 1  # idempotent
    assert (d / "out" / "cameras.jsonl").read_text() == before
    results = vc.image_results()  # the single-frame calibrations, id = the frame index
    assert sorted(results) == list(range(0, N_FRAMES, EVERY))
    assert all(r.id == str(f) and r.camera is not None and r.image_wh == WH for f, r in results.items())


def test_video_cli_writes_the_same_cameras(clip, tmp_path, monkeypatch):
    """`pitchcal video --every 5` and calibrate_video: the same cameras.jsonl, every frame, one fingerprint."""
    from pitchcal.cli import video_cmd

    d, video, cams, _, _, _ = clip
    res = per_frame_results(cams, seed=2, noise_px=1.0, miss=0.0)
    monkeypatch.setattr(video_cmd, "make_detector", lambda *a, **k: (OracleDetector(res), ""))
    r = runner.invoke(app, ["video", str(video), "--out", str(tmp_path), "--every", str(EVERY)])
    assert r.exit_code == 0, r.output
    assert f"{N_FRAMES - N_FRAMES // EVERY - 1} between them interpolated" in r.output
    assert (tmp_path / "cameras.jsonl").read_text() == (d / "out" / "cameras.jsonl").read_text()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interpolated"] == N_FRAMES - N_FRAMES // EVERY - 1 and summary["video"]["frames"] == N_FRAMES


# ---------------------------------------------------------------------------------------------- metres
def _project(d, *args: str) -> tuple[list[dict[str, str]], str]:
    r = runner.invoke(app, ["project", "--cameras", str(d / "out" / "cameras.jsonl"), *args])
    assert r.exit_code == 0, r.output
    return _csv_rows(r.stdout), r.stderr


def test_metres_within_0_3_m_at_every_frame(clip):
    d, video, _, truth, _, _ = clip
    rows, report = _project(d, "--points", str(d / "det.csv"), "--video", str(video))
    assert "interpolated" in report
    err = np.zeros(truth.shape[:2])
    for r in rows:
        f, p = int(r["frame"]), int(r["id"]) - 1
        assert r["no_camera"] == r["outside_image"] == r["off_pitch"] == "0"
        err[f, p] = np.hypot(float(r["pitch_x"]) - truth[f, p, 0], float(r["pitch_y"]) - truth[f, p, 1])
    per_frame = np.median(err, axis=1)
    assert per_frame.max() < 0.3, per_frame.round(3)
    assert {r["camera"] for r in rows if int(r["frame"]) % EVERY} == {"interpolated"}


def test_mot_gives_the_same_metres_as_csv(clip):
    d = clip[0]
    a, _ = _project(d, "--points", str(d / "det.csv"))
    b, _ = _project(d, "--points", str(d / "det.txt"), "--format", "mot")
    key = lambda r: (int(r["frame"]), r["id"])  # noqa: E731
    a, b = sorted(a, key=key), sorted(b, key=key)
    assert [key(r) for r in a] == [key(r) for r in b] and len(a) == N_FRAMES * 8
    assert [(r["pitch_x"], r["pitch_y"]) for r in a] == [(r["pitch_x"], r["pitch_y"]) for r in b]
    # the same file with 1-based frames, a byte-order mark and ';' separators (Excel) reads the same
    text = (d / "det.csv").read_text().splitlines()
    excel = ["frame;id;x;y"] + [
        ";".join([str(int(x.split(",")[0]) + 1), *x.split(",")[1:]]) for x in text[1:]
    ]
    (d / "excel.csv").write_text("\ufeff" + "\n".join(excel) + "\n")
    c, _ = _project(d, "--points", str(d / "excel.csv"), "--frame-base", "1")
    assert [(r["pitch_x"], r["pitch_y"]) for r in sorted(c, key=key)] == [
        (r["pitch_x"], r["pitch_y"]) for r in a
    ]


def test_speeds_within_10_percent(clip):
    d, _, _, _, vel, _ = clip
    rows, _ = _project(d, "--points", str(d / "det.csv"))
    proj = d / "proj.csv"
    proj.write_text("frame,id,pitch_x,pitch_y\n" + "".join(
        f"{r['frame']},{r['id']},{r['pitch_x']},{r['pitch_y']}\n" for r in rows))  # fmt: skip
    r = runner.invoke(
        app, ["tracks", "--points", str(proj), "--fps", str(FPS), "--summary", str(d / "s.csv")]
    )
    assert r.exit_code == 0, r.output
    tracks = _csv_rows(r.stdout)
    summary = {s["id"]: s for s in _csv_rows((d / "s.csv").read_text())}
    true_speed = np.linalg.norm(vel, axis=1)
    for p, v in enumerate(true_speed):
        tid = str(p + 1)
        sp = np.array([float(t["speed"]) for t in tracks if t["id"] == tid])
        assert len(sp) == N_FRAMES
        assert abs(np.median(sp) - v) < 0.1 * v, (tid, np.median(sp), v)
        assert abs(float(summary[tid]["mean_speed_mps"]) - v) < 0.1 * v
        assert (
            abs(float(summary[tid]["distance_m"]) - v * (N_FRAMES - 1) / FPS) < 0.1 * v * (N_FRAMES - 1) / FPS
        )


def test_tracks_leave_gaps_as_gaps():
    f = np.r_[np.arange(0, 20), np.arange(60, 80)]
    xy = np.column_stack([f * 0.2, np.zeros(len(f))])  # 5 m/s along x, 1.6 s missing in the middle
    tr = smooth_tracks(["7"] * len(f), f, xy, TrackConfig(fps=25.0))
    assert list(tr.frame) == list(f)  # no rows invented in the gap
    assert tr.summary[0]["segments"] == 2
    assert abs(tr.summary[0]["distance_m"] - 2 * 19 * 0.2) < 0.05  # nothing counted across the gap
    assert np.allclose(tr.speed, 5.0, atol=0.1)  # the ends of a segment too


def test_flags_and_library_call(clip):
    d, _, cams, _, _, vc = clip
    det = read_detections(d / "det.csv")
    det.uv[0] = (-50.0, 100.0)  # left of the image
    det.uv[1] = (480.0, -4000.0)  # above the horizon
    det.frame[2] = N_FRAMES + 3  # a frame without a camera
    pr = project_detections(det, vc.series)
    assert pr.outside_image[0] and pr.off_pitch[1] and pr.no_camera[2] and np.isnan(pr.xyz[2]).all()
    assert pr.ok[3:].all() and not (pr.outside_image[3:] | pr.off_pitch[3:] | pr.no_camera[3:]).any()


# ---------------------------------------------------------------------------------------------- refusals
def _fails(args: list[str], *needles: str) -> str:
    r = runner.invoke(app, args)
    assert r.exit_code != 0, r.output
    assert "Traceback" not in r.output
    assert r.exception is None or isinstance(r.exception, SystemExit), r.exception
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def test_wrong_inputs_fail_in_one_line(clip, tmp_path):
    d, video, cams, truth, _, _ = clip
    cams_jl = str(d / "out" / "cameras.jsonl")
    # pixels of a half-size copy of the frames against the full-size cameras
    half = tmp_path / "half.csv"
    half.write_text("frame,id,x,y\n" + "".join(
        f"{r['frame']},{r['id']},{float(r['x']) / 2},{float(r['y']) / 2}\n" for r in _csv_rows((d / "det.csv").read_text())
    ))  # fmt: skip
    _fails(["project", "--cameras", cams_jl, "--points", str(half)], "--image-size")
    rows, _ = _project(d, "--points", str(half), "--image-size", f"{WH[0] // 2}x{WH[1] // 2}")
    r0 = next(r for r in rows if r["frame"] == "10" and r["id"] == "1")
    assert np.hypot(float(r0["pitch_x"]) - truth[10, 0, 0], float(r0["pitch_y"]) - truth[10, 0, 1]) < 0.5
    # another video's cameras
    other = write_video(tmp_path / "other.mp4", cams[:20], fps=FPS)
    _fails(
        ["project", "--cameras", cams_jl, "--points", str(d / "det.csv"), "--video", str(other)],
        "another video",
    )
    # the summary or the video given as cameras; a frame that is not a number; a MOT file read as a CSV
    _fails(
        ["project", "--cameras", str(d / "out" / "summary.json"), "--points", str(d / "det.csv")], "summary"
    )
    _fails(["project", "--cameras", str(video), "--points", str(d / "det.csv")], "is a video")
    bad = tmp_path / "bad.csv"
    bad.write_text("frame,id,x,y\n0,1,100,200\nabc,1,100,200\n")
    _fails(["project", "--cameras", cams_jl, "--points", str(bad)], "line 3", "'abc'")
    _fails(["project", "--cameras", cams_jl, "--points", str(d / "det.txt")], "--format mot")
    # metres expected, pixels given
    _fails(["project", "--cameras", cams_jl, "--points", str(d / "det.csv"), "--inverse"], "not pitch metres")
    _fails(["minimap", "--cameras", cams_jl, "--points", str(d / "det.csv"), "--out", str(tmp_path / "m.png")],
           "--pixels")  # fmt: skip
    _fails(["tracks", "--points", str(d / "det.csv")], "not pitch metres")


def test_read_detections_errors(tmp_path):
    p = tmp_path / "d.csv"
    p.write_text("frame,id,x,y\n0,1,1,2\n")
    with pytest.raises(PlayersInputError, match="frame base"):
        read_detections(p, frame_base=2)
    with pytest.raises(PlayersInputError, match="--frame-base 0"):
        read_detections(p, frame_base=1)
    with pytest.raises(PlayersInputError, match="unknown format"):
        read_detections(p, format="json")



def test_load_cameras_refuses_what_is_no_cameras_jsonl_and_skips_bad_lines(tmp_path, caplog):
    """Each refusal names what was given instead; lines that are no camera record are passed over with a count."""
    cases = {"summary.json": json.dumps({"frames_processed": 3, "shots": []}, indent=2),
             "camera.jsonl": json.dumps({"pan_degrees": 1.0}), "image.jsonl": b"\x89PNG\xff\xfe\n",
             "list.jsonl": "[1]\nnot json\n"}  # fmt: skip
    why = {"summary.json": "run's summary", "camera.jsonl": "single camera", "image.jsonl": "not text",
           "list.jsonl": "has no camera records"}  # fmt: skip
    for name, content in cases.items():
        f = tmp_path / name
        f.write_bytes(content if isinstance(content, bytes) else content.encode())
        with pytest.raises(PlayersInputError, match=why[name]):
            load_cameras(f)
    f = tmp_path / "cameras.jsonl"
    f.write_bytes(b"[1]\n\xff\xfe\n" + json.dumps({"index": 4, "camera": None}).encode() + b"\n{cut")
    with caplog.at_level("WARNING"):
        assert list(load_cameras(f, max_gap=0).cameras) == [4]
    assert "3 lines are not camera records" in caplog.text

# ---------------------------------------------------------------------------------------------- pictures
def test_minimap_png_is_a_file_and_the_view_reaches_the_far_edge(clip, tmp_path):
    import cv2

    from pitchcal.draw import Minimap, view_footprint

    d, _, cams, _, _, _ = clip
    png = tmp_path / "mm.png"
    r = runner.invoke(app, ["minimap", "--cameras", str(d / "out"), "--points", str(d / "det.csv"), "--pixels",
                            "--out", str(png), "--frame", "12"])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert png.is_file() and cv2.imread(str(png)) is not None
    r = runner.invoke(app, ["minimap", "--cameras", str(d / "out"), "--out", str(tmp_path / "all.png")])
    assert r.exit_code == 0 and (tmp_path / "all.png").is_file()
    mm = Minimap()
    hl, hw, m = mm.pitch.length / 2, mm.pitch.width / 2, mm.style.margin_m
    poly = view_footprint(cams[0], WH, 48, 1e4, (-hl - m, -hw - m, hl + m, hw + m))
    assert poly is not None and poly[:, 1].min() <= -hw - m + 1e-6  # the far touch line lies inside the view
    # steady: consecutive (interpolated) frames' outlines move by little
    polys = [view_footprint(cams[f], WH, 48, 1e4, (-hl - m, -hw - m, hl + m, hw + m)) for f in range(6)]
    areas = [cv2.contourArea(p.astype(np.float32)) for p in polys]
    assert max(areas) / min(areas) < 1.1


def test_minimap_beside_the_video(clip, tmp_path):
    import cv2

    d, video, _, _, _, _ = clip
    out = tmp_path / "side.mp4"
    r = runner.invoke(app, ["minimap", "--cameras", str(d / "out"), "--points", str(d / "det.csv"), "--pixels",
                            "--video", str(video), "--out", str(out)])  # fmt: skip
    assert r.exit_code == 0, r.output
    cap = cv2.VideoCapture(str(out))
    n, w, h = (int(cap.get(p)) for p in (cv2.CAP_PROP_FRAME_COUNT, cv2.CAP_PROP_FRAME_WIDTH, cv2.CAP_PROP_FRAME_HEIGHT))
    cap.release()
    assert n == N_FRAMES and h == WH[1] and w > WH[0] + 0.5 * WH[1]  # the frame, then the minimap at its height
    _fails(["minimap", "--cameras", str(d / "out"), "--video", str(video), "--out", str(tmp_path / "x.png")], ".mp4")


def test_tracks_leave_out_off_pitch_rows(tmp_path):
    from pitchcal.players.files import tracks_file

    rows = [f"{f},1,{f * 0.2:.3f},0.0,0" for f in range(30)]
    rows[10] = "10,1,400.0,-250.0,1"  # near the horizon: projected far away, flagged by project
    p = tmp_path / "p.csv"
    p.write_text("frame,id,pitch_x,pitch_y,off_pitch\n" + "\n".join(rows) + "\n")
    tr = tracks_file(p, TrackConfig(fps=25.0), {"x": None, "y": None, "frame": None, "id": None})
    assert 10 not in tr.frame and len(tr.frame) == 29
    assert np.allclose(tr.speed, 5.0, atol=0.1)
