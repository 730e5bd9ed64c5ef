"""A fixed-seed sample of the fuzz harness (bench/fuzz.py): hostile variants of every reader's and command's
inputs end with a result or a documented one-line rejection, never a traceback or a hang, and every case is
counted. ``python bench/fuzz.py --cases 10000`` runs the full set."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

pytest.importorskip("hypothesis")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

import fuzz  # noqa: E402

N = 300


@pytest.mark.slow
def test_a_fixed_seed_sample_neither_crashes_nor_hangs() -> None:
    records = fuzz.fuzz(N, seed_=20261223, limit_s=60.0)
    assert len(records) == N  # every case accounted for
    assert {r.target for r in records} == set(fuzz.BY_NAME)
    bad = [f"{r.target}: {r.outcome}: {r.text}" for r in records if r.outcome in ("crash", "hang")]
    assert not bad, "\n".join(bad)
    assert all(r.text and "\n" not in r.text for r in records)  # one line each
    outcomes = {r.outcome for r in records}
    assert {"ok", "rejected"} <= outcomes  # the sample reaches past the first check


def test_the_json_edits_do_what_they_say() -> None:
    base = {"a": [1, 2], "b": {"c": 3}}
    paths = fuzz._paths(base)
    assert ("a", 1) in paths and ("b", "c") in paths and paths[0] == ()
    edited = fuzz._edit(base, [(paths.index(("b", "c")), None), (paths.index(("a",)), fuzz._DELETE)])
    assert edited == {"b": {"c": None}} and base == {"a": [1, 2], "b": {"c": 3}}


def test_a_huge_png_header_in_a_tiny_file_is_what_it_claims() -> None:
    import struct

    png = fuzz._png_header_only(100_000, 70_000)
    assert len(png) < 100 and struct.unpack(">II", png[16:24]) == (100_000, 70_000)


# ------------------------------------------------------------------------------- the bugs the fuzzer found


def test_a_binary_camera_file_is_a_format_error(tmp_path: Path) -> None:
    from pitchcal.camera import Camera, CameraFormatError

    p = tmp_path / "camera.json"
    p.write_bytes(b'{"pan_degrees": \xff\xfe}')
    with pytest.raises(CameraFormatError, match="not UTF-8"):
        Camera.from_json(p)


def test_cameras_jsonl_passes_over_lines_that_are_no_object_or_no_text(tmp_path: Path) -> None:
    from pitchcal.video import read_cameras_jsonl

    good = json.dumps({"index": 3, "camera": None})
    p = tmp_path / "cameras.jsonl"
    p.write_bytes(b"true\n[1, 2]\n\x89PNG\xff\n" + good.encode() + b"\n")
    assert list(read_cameras_jsonl(p)) == [3]


def test_an_image_claiming_a_huge_size_is_a_value_error(tmp_path: Path) -> None:
    pytest.importorskip("torch")
    from pitchcal.pipeline import load_image

    p = tmp_path / "huge.png"
    p.write_bytes(fuzz._png_header_only(100_000, 100_000))
    with pytest.raises(ValueError, match="not an image OpenCV can decode"):
        load_image(p)


def test_a_csv_that_is_not_text_is_one_error_line(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from pitchcal.cli import app

    (tmp_path / "p.csv").write_bytes(b"x,y\n\xff\xfe,1\n")
    cam = Path(__file__).resolve().parent / "data" / "cameras" / "nbjw_01610.json"
    r = CliRunner().invoke(app, ["project", "--camera", str(cam), "--points", str(tmp_path / "p.csv")])
    assert r.exit_code == 2 and "not a text file" in r.output and "Traceback" not in r.output


def test_a_resumed_video_passes_over_raw_lines_that_are_no_object(tmp_path: Path) -> None:
    """raw.jsonl whose meta line or frame lines are JSON but not objects (or not text): a fresh run, no crash."""
    from pitchcal.camera import Camera
    from pitchcal.video import process_video

    with __import__("tempfile").TemporaryDirectory() as w:
        videos, raw, _ = fuzz._video_bases(Path(w), Camera.from_json(fuzz.DATA / "cameras" / "nbjw_01610.json"))
    video = tmp_path / "v.mp4"
    video.write_bytes(videos[0])
    cam = Camera.from_json(fuzz.DATA / "cameras" / "nbjw_01610.json")
    for text in (b"[1]\n", json.dumps(raw[0]).encode() + b"\n[2]\n\"x\"\n\xff\xfe\n"):
        out = tmp_path / f"out{len(text)}"
        out.mkdir()
        (out / "raw.jsonl").write_bytes(text)
        s = process_video(video, out, fuzz.fake_detector(cam), batch=4)
        assert s.frames_decoded == 12 and s.with_camera == 12


def test_a_results_line_whose_id_no_file_can_be_named_after_is_passed_over(tmp_path: Path) -> None:
    """results.jsonl with an id holding a NUL byte (a corrupt resume file): no camera file can exist for it, so
    the record is not kept as done, and nothing raises."""
    import json

    from pitchcal.pipeline.runs import done_records, read_records

    (tmp_path / "results.jsonl").write_text(
        json.dumps({"id": "a\x00b", "found": True, "run_key": "k"}) + "\n"
        + json.dumps({"id": "c", "found": False, "reason": "TOO_FEW_POINTS", "run_key": "k"}) + "\n"
    )
    assert list(done_records(read_records(tmp_path), tmp_path, "k")) == ["c"]


def test_a_minimap_csv_with_a_header_alone_draws_an_empty_diagram(tmp_path: Path) -> None:
    from typer.testing import CliRunner

    from pitchcal.cli import app

    (tmp_path / "p.csv").write_text("pitch_x,pitch_y,frame\n")
    r = CliRunner().invoke(app, ["minimap", "--points", str(tmp_path / "p.csv"), "--out", str(tmp_path / "m.png")])
    assert "Traceback" not in r.output and r.exception is None or isinstance(r.exception, SystemExit), r.output
