"""Kill-and-resume: a run killed (SIGKILL) at random moments and resumed each time ends with the files of an
uninterrupted run, and no temporary file is left behind. Real processes, real kills."""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

TESTS = Path(__file__).resolve().parent
SRC = str(TESTS.parent / "src")
ENV = {**os.environ, "PYTHONPATH": SRC + os.pathsep + str(TESTS) + os.pathsep + os.environ.get("PYTHONPATH", ""),
       "PITCHCAL_THREADS": "1"}  # fmt: skip
KILLS = int(os.environ.get("PITCHCAL_KILLS", "5"))
"""Kills per test (the issue's acceptance run: PITCHCAL_KILLS=20)."""

VIDEO_RUN = """
import sys
from factories import broadcast_cameras
from pitchcal._lock import OutputLock
from pitchcal.video import FrameCalibration, process_video

cams = broadcast_cameras()

def detect(images):  # a camera chosen by the frame's brightness: every frame its own, the same in every run
    return [FrameCalibration(0, cams[int(im[..., 0].mean()) % len(cams)].rescaled((im.shape[1], im.shape[0])),
                             0.9) for im in images]

with OutputLock(sys.argv[2]):
    process_video(sys.argv[1], sys.argv[2], detect, batch=4)
"""


def _video(path: Path, n: int) -> Path:
    from pitchcal.video import VideoWriter

    w = VideoWriter(path, 25.0, (64, 36))
    for i in range(n):
        w.write(np.full((36, 64, 3), ((7 * i) % 250, 100, 60), np.uint8))
    w.close()
    return path


def _run(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=ENV, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    return time.perf_counter() - t0


def _kill_and_resume(cmd: list[str], seconds: float, kills: int, rng: random.Random) -> int:
    """Start ``cmd`` ``kills`` times, each killed at a random moment of a run's length (each resumes the last);
    then once more to the end. Returns how many were killed before they finished."""
    killed = 0
    for _ in range(kills):
        p = subprocess.Popen(cmd, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            p.wait(rng.uniform(0.0, seconds))
        except subprocess.TimeoutExpired:
            p.kill()
            killed += 1
        p.wait(60)
    _run(cmd)
    return killed


def _hidden_left(out: Path) -> list[str]:
    return [p.name for p in out.rglob(".*") if p.name != ".pitchcal.lock"]


@pytest.mark.slow
def test_a_video_run_killed_at_random_moments_resumes_to_the_same_files(tmp_path: Path) -> None:
    video = _video(tmp_path / "v.mp4", 40)
    cmd = [sys.executable, "-c", VIDEO_RUN, str(video)]
    full = _run([*cmd, str(tmp_path / "full")])
    killed = _kill_and_resume([*cmd, str(tmp_path / "resumed")], full, KILLS, random.Random(7))
    a, b = tmp_path / "full", tmp_path / "resumed"
    assert (a / "cameras.jsonl").read_bytes() == (b / "cameras.jsonl").read_bytes()
    raw_a = {r.get("index"): r for r in map(json.loads, (a / "raw.jsonl").read_text().splitlines())}
    raw_b = {r.get("index"): r for r in map(json.loads, (b / "raw.jsonl").read_text().splitlines())}
    assert raw_a == raw_b  # every line whole (json.loads), the same frames
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    for k in ("seconds", "frames_per_second", "frames_resumed"):
        sa.pop(k), sb.pop(k)
    assert sa == sb and sa["frames_processed"] == 40
    assert _hidden_left(b) == []
    assert killed >= 1  # at least one run was cut short (the rest may have died in start-up or finished)


CALIBRATE_ARGS = ["--batch", "2", "--size", "960x540", "--no-flip-test"]


@pytest.mark.slow
def test_a_calibrate_run_killed_at_random_moments_resumes_to_the_same_files(tmp_path: Path) -> None:
    """`pitchcal calibrate` with the shipped model on synthetic frames: the cameras and the last record of each
    image are those of an uninterrupted run."""
    pytest.importorskip("torch")
    import cv2

    from pitchcal.synth import render_frame

    frames = tmp_path / "frames"
    frames.mkdir()
    for i in range(10):
        cv2.imwrite(str(frames / f"f{i:02d}.jpg"), cv2.resize(render_frame(5, i).image, (480, 270)))
    code = "from pitchcal.cli import main; main()"
    cmd = [sys.executable, "-c", code, "calibrate", str(frames), *CALIBRATE_ARGS, "--out"]
    full = _run([*cmd, str(tmp_path / "full")])
    killed = _kill_and_resume([*cmd, str(tmp_path / "resumed")], full, KILLS, random.Random(11))
    a, b = tmp_path / "full", tmp_path / "resumed"

    def last_records(d: Path) -> dict[str, dict]:
        recs: dict[str, dict] = {}
        for line in (d / "results.jsonl").read_text().splitlines():
            r = json.loads(line)  # every line whole
            r.pop("timings")
            recs[r["id"]] = r
        return recs

    assert last_records(a) == last_records(b) and len(last_records(a)) == 10
    cams = sorted(p.name for p in a.glob("camera_*.json"))
    assert cams == sorted(p.name for p in b.glob("camera_*.json"))
    assert all((a / c).read_bytes() == (b / c).read_bytes() for c in cams)
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert {k: sa[k] for k in ("inputs", "found", "reasons")} == {k: sb[k] for k in ("inputs", "found", "reasons")}
    assert sa["found"] >= 5  # the shipped model finds most synthetic frames: the cameras compared are real ones
    assert _hidden_left(b) == []
    assert killed >= 1
