"""docs/players.md runs as written: its bash and python blocks, in order, in one folder, and the metres they give
are those of the stand-in players it draws."""

from __future__ import annotations

import csv
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "players.md"


def blocks(text: str) -> list[tuple[str, str]]:
    """(language, code) of every fenced ```bash / ```python block, in order."""
    return re.findall(r"^```(bash|python)[^\n]*\n(.*?)^```", text, flags=re.S | re.M)


def test_the_readme_example_is_this_pages_own():
    """The README's video-to-metres blocks are blocks of this page (so the test below runs them as written)."""
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Video to players in metres", 1)[1].split("\n## ", 1)[0]
    page = DOC.read_text()
    found = blocks(section)
    assert [lang for lang, _ in found] == ["bash", "python"]
    assert found[1][1] in page
    for line in found[0][1].splitlines():
        assert line in page, line


def test_blocks_are_found():
    found = blocks(DOC.read_text())
    assert [lang for lang, _ in found] == ["bash", "python", "bash", "python"]
    assert "calibrate_video" in found[3][1] and "--format mot" in found[2][1]


@pytest.mark.slow
def test_players_doc_runs_as_written(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src"), env.get("PYTHONPATH", "")])
    ns: dict[str, Any] = {"__name__": "players_doc"}
    for k, (lang, code) in enumerate(blocks(DOC.read_text())):
        if lang == "bash":
            r = subprocess.run(["bash", "-euo", "pipefail", "-c", code], env=env, capture_output=True, text=True)
            assert r.returncode == 0, f"block {k + 1}:\n{r.stdout}\n{r.stderr}"
            assert "Traceback" not in r.stderr
        else:
            exec(compile(code, f"docs/players.md block {k + 1}", "exec"), ns)  # noqa: S102 - the docs under test
    # every frame has a camera line, and the stand-in players land near where they were drawn
    cams, players = ns["cams"], ns["players"]
    assert len(cams) >= ns["frames"] - 5  # up to every - 1 frames after the last calibrated one
    assert any(cams.source(f) == "interpolated" for f in cams)
    rows = list(csv.DictReader(open("players.csv")))
    assert len(rows) == len(ns["lines"]) > ns["frames"]
    errs = []
    for r in rows:
        if r["pitch_x"]:
            x, y, vx, vy = players[int(r["id"])]
            t = int(r["frame"]) / 25
            errs.append(((float(r["pitch_x"]) - x - vx * t) ** 2 + (float(r["pitch_y"]) - y - vy * t) ** 2) ** 0.5)
    errs.sort()
    assert len(errs) >= 0.9 * len(rows) and errs[len(errs) // 2] < 1.0, errs[len(errs) // 2]
    assert Path("minimap.png").is_file() and Path("tracks_summary.csv").is_file() and Path("side.mp4").is_file()
    speeds = {s["id"]: s["mean_speed_mps"] for s in ns["tracks"].summary}
    assert abs(speeds["1"] - 17**0.5) < 0.15 * 17**0.5 and abs(speeds["2"] - 3.0) < 0.15 * 3.0, speeds
