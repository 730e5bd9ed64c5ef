"""`pitchcal synth --sequence`: a short synthetic broadcast video with per-frame ground truth."""

from __future__ import annotations

import json

import cv2
import pytest
from typer.testing import CliRunner

from pitchcal.camera import Camera
from pitchcal.cli import app


@pytest.mark.slow
def test_synth_sequence_writes_video_cameras_and_cuts(tmp_path):
    out = tmp_path / "seq"
    res = CliRunner().invoke(
        app,
        [
            "synth",
            "--sequence",
            "--out",
            str(out),
            "--seed",
            "5",
            "--width",
            "160",
            "--height",
            "90",
            "--shots",
            "2",
        ],
    )
    assert res.exit_code == 0, res.output
    info = json.loads((out / "sequence.json").read_text())
    assert len(info["cuts"]) == 1
    cams = sorted((out / "cameras").glob("camera_*.json"))
    assert len(cams) == info["frames"]
    cap = cv2.VideoCapture(str(out / "sequence.mp4"))
    n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    assert n == info["frames"]
    from _video_helpers import is_faststart

    assert is_faststart(out / "sequence.mp4")  # a copy cut short still decodes
    assert not any(p.name.startswith(".") for p in out.iterdir())  # no temp file left
    # within a shot the camera centre is fixed (a PTZ head on a tripod); a cut changes the shot
    cut = info["cuts"][0]
    c0, c1 = Camera.from_json(cams[0]), Camera.from_json(cams[cut - 1])
    assert abs(c0.position - c1.position).max() < 1e-6
    assert Camera.from_json(cams[0]).to_dict() != Camera.from_json(cams[1]).to_dict()


def test_synth_sequence_needs_out():
    res = CliRunner().invoke(app, ["synth", "--sequence"])
    assert res.exit_code != 0
