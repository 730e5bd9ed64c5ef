"""``bench/gpu_speed.py --video``: the rows of ``pitchcal video`` runs, checked where no GPU is (``--device cuda``
falls back to the CPU with a warning, so the table's code runs; its figures are then not GPU figures)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from _video_helpers import gt_sequence, write_video

BENCH = Path(__file__).resolve().parents[1] / "bench"


@pytest.mark.slow
def test_video_rows_run_pitchcal_video_per_setting(tmp_path: Path) -> None:
    sys.path.insert(0, str(BENCH))
    try:
        import gpu_speed
    finally:
        sys.path.remove(str(BENCH))
    cams, _ = gt_sequence(12, shots=((0.0, 50.0, -14.0, 8.0),))
    clip = write_video(tmp_path / "synthetic.mp4", cams)
    rows = gpu_speed.video_rows([clip], [4], 10)
    body = [r for r in rows if r.startswith("| synthetic ")]
    assert [r.split(" | ")[1] for r in body] == [
        "CPU, default", "cuda fp16, batch 4, every frame", "cuda fp16, batch 4, default keyframes"]  # fmt: skip
    for r in body:
        fps, ratio = float(r.split(" | ")[2]), r.split(" | ")[3]
        assert fps > 0 and ratio.endswith("x")
    assert body[0].split(" | ")[3] == "1.00x"
    with pytest.raises(RuntimeError, match="failed"):
        gpu_speed._video_fps(tmp_path / "missing.mp4", tmp_path / "o", [])
