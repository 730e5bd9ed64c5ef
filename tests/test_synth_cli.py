"""``pitchcal synth``: folder layout, resumability through the CLI, and the contact sheet."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
from typer.testing import CliRunner

from pitchcal.camera import Camera
from pitchcal.cli import app


def test_synth_cli_writes_split(tmp_path: Path) -> None:
    out = tmp_path / "split"
    args = ["synth", "--n", "2", "--out", str(out), "--width", "192", "--height", "108", "--seed", "3"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in out.glob("*.json")) == ["00000.json", "00001.json"]
    assert cv2.imread(str(out / "00001.jpg")).shape == (108, 192, 3)
    cam = Camera.from_json(out / "cameras" / "camera_00001.json")
    assert cam.image_wh == (192, 108)
    truth = json.loads((out / "truth" / "00001.json").read_text())
    assert truth["id"] == "00001"
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0 and "2 already there" in res.output
    res = CliRunner().invoke(app, [*args[:-1], "4"])  # another seed into the same folder
    assert res.exit_code == 0 and "0 already there, 2 of another seed or settings written again" in res.output


def test_synth_cli_preview(tmp_path: Path) -> None:
    png = tmp_path / "sheet.png"
    res = CliRunner().invoke(app, ["synth", "--preview", str(png), "--width", "160", "--height", "90"])
    assert res.exit_code == 0, res.output
    sheet = cv2.imread(str(png))
    assert sheet.shape == (4 * 270, 4 * 480, 3)


def test_synth_cli_needs_out_or_preview() -> None:
    res = CliRunner().invoke(app, ["synth", "--n", "1"])
    assert res.exit_code != 0
