"""``bench/real_video.py``'s figures of a run folder: the alignment of each track and, with ``versus``, both codes'
stabilised alignment on the frames where both have a camera."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from _video_helpers import gt_sequence, write_video
from pitchcal.camera import Camera

BENCH = Path(__file__).resolve().parents[1] / "bench"


@pytest.fixture(scope="module")
def real_video():  # type: ignore[no-untyped-def]
    sys.path.insert(0, str(BENCH))
    try:
        import real_video as bench
    finally:
        sys.path.remove(str(BENCH))
    return bench


def _run_folder(path: Path, cams: list[Camera | None]) -> Path:
    """A run folder as `pitchcal video` writes it: cameras.jsonl, raw.jsonl (its meta line first), summary.json."""
    path.mkdir()
    recs = [{"index": i, "timestamp": i / 25, "camera": None if c is None else c.to_dict(), "confidence": 0.9,
             "shot": 0, "source": "measured", "reason": None} for i, c in enumerate(cams)]  # fmt: skip
    (path / "cameras.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    raw = [{"meta": {}}] + [{**r, "keypoints": None, "on_marking": None} for r in recs]
    (path / "raw.jsonl").write_text("".join(json.dumps(r) + "\n" for r in raw))
    (path / "summary.json").write_text(json.dumps({"frames_processed": len(cams), "shots": [{}]}))
    return path


def _shifted(cam: Camera, px: float) -> Camera:
    d = cam.to_dict()
    d["principal_point"] = [cam.cx + px, cam.cy + px]
    return Camera.from_dict(d)


def test_common_frames_compare_two_codes_on_the_same_frames(tmp_path: Path, real_video) -> None:  # type: ignore[no-untyped-def]
    """The true cameras fit the drawn markings; cameras moved 15 px across and down do not. Only the frames where both
    codes have a camera count as common, and swapping the codes swaps the two figures."""
    cams, _ = gt_sequence(4, shots=((0.0, 50.0, -14.0, 8.0),))
    video = write_video(tmp_path / "clip.mp4", list(cams))
    true_run = _run_folder(tmp_path / "true", list(cams))
    off: list[Camera | None] = [_shifted(c, 15.0) for c in cams]
    off[1] = None  # this code has no camera on frame 1
    off_run = _run_folder(tmp_path / "off", off)

    a = real_video.measure(video, true_run, off_run)
    assert a["common_frames"] == 3 and a["cam_stab"] == 4
    assert a["a_common"] > 0.9 and a["a_common_versus"] < 0.5, a
    assert a["a_stab"] == pytest.approx(a["a_stab_same"]) and a["a_stab"] > 0.8
    b = real_video.measure(video, off_run, true_run)
    assert b["common_frames"] == 3
    assert b["a_common"] == pytest.approx(a["a_common_versus"]) and b["a_common_versus"] == pytest.approx(a["a_common"])
    assert "a_common" not in real_video.measure(video, true_run)
    assert np.isfinite(a["j_stab_p90"])
