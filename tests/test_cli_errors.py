"""A newcomer's mistakes end with a non-zero exit and one line saying what was expected (no traceback, no
silent success), and the commands' outputs feed each other (issue 18)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from pitchcal.cli import app

DATA = Path(__file__).resolve().parent / "data"
GT = DATA / "sn22" / "gt"
CAMERA = DATA / "cameras" / "nbjw_01610.json"


def run(*args: str) -> tuple[int, str]:
    res = CliRunner().invoke(app, [str(a) for a in args])
    return res.exit_code, res.output


def one_error_line(output: str, *needles: str) -> str:
    """The output is one ``error: ...`` line (no traceback) holding every needle."""
    lines = [line for line in output.splitlines() if line.strip()]
    assert "Traceback" not in output, output
    assert len(lines) == 1 and lines[0].startswith("error: "), output
    for n in needles:
        assert n in lines[0], (n, output)
    return lines[0]


# ------------------------------------------------------------------------------- missing or empty inputs
def test_calibrate_annotations_missing_folder_is_an_error(tmp_path: Path) -> None:
    code, out = run("calibrate-annotations", "--annotations", tmp_path / "nope", "--out", tmp_path / "o")
    assert code == 2
    one_error_line(out, "no such folder", "annotations")
    assert not (tmp_path / "o").exists()


def test_calibrate_annotations_empty_folder_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    code, out = run("calibrate-annotations", "--annotations", tmp_path / "empty", "--out", tmp_path / "o")
    assert code == 2
    one_error_line(out, "no <id>.json annotation files")
    assert not (tmp_path / "o").exists()


def test_calibrate_keypoints_empty_file_is_an_error(tmp_path: Path) -> None:
    f = tmp_path / "kp.jsonl"
    f.write_text("\n")
    code, out = run("calibrate-keypoints", "--keypoints", f, "--out", tmp_path / "o")
    assert code == 2
    one_error_line(out, "is empty", "JSONL")
    assert not (tmp_path / "o").exists()
    code, out = run("calibrate-keypoints", "--keypoints", tmp_path / "nope.jsonl", "--out", tmp_path / "o")
    assert code == 2
    one_error_line(out, "no such file")


def test_calibrate_empty_folder_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    code, out = run("calibrate", tmp_path / "empty", "--out", tmp_path / "o")
    assert code == 2
    one_error_line(out, "no images in")
    assert not (tmp_path / "o").exists()


def test_submit_empty_folder_writes_no_zip(tmp_path: Path) -> None:
    (tmp_path / "empty").mkdir()
    code, out = run("submit", "--images", tmp_path / "empty", "--out", tmp_path / "sub.zip")
    assert code == 2
    one_error_line(out, "no images")
    assert not (tmp_path / "sub.zip").exists()


def test_minimap_pixels_without_a_camera_is_an_error(tmp_path: Path) -> None:
    pts = tmp_path / "p.csv"
    pts.write_text("x,y\n480,400\n")
    code, out = run("minimap", "--points", pts, "--pixels", "--out", tmp_path / "mm.png")
    assert code == 2
    one_error_line(out, "--pixels needs --camera")
    assert not (tmp_path / "mm.png").exists()


def test_minimap_unknown_extension_is_an_error(tmp_path: Path) -> None:
    code, out = run("minimap", "--camera", CAMERA, "--out", tmp_path / "mm.jpg")
    assert code == 2
    one_error_line(out, ".png", ".mp4", "folder")
    assert not (tmp_path / "mm.jpg").exists()
    code, out = run("minimap", "--camera", CAMERA, "--out", tmp_path / "mm.png")
    assert code == 0 and (tmp_path / "mm.png").is_file(), out


@pytest.mark.parametrize("flag", ["--dropout", "--outliers"])
def test_detector_simulation_probabilities_are_checked(tmp_path: Path, flag: str) -> None:
    code, out = run("calibrate-annotations", "--annotations", GT, "--out", tmp_path / "o", flag, "1.5")
    flat = " ".join(out.split())
    assert code == 2 and flag in out and "1.5 is not in the range 0.0<=x<=1.0" in flat
    assert not (tmp_path / "o").exists()


# ------------------------------------------------------------------------------------------------ evaluate
def _predictions(tmp_path: Path) -> Path:
    """A folder as `pitchcal calibrate` leaves it: camera_<id>.json, summary.json, results.jsonl."""
    pred = tmp_path / "pred"
    pred.mkdir()
    shutil.copy(CAMERA, pred / "camera_00010.json")
    (pred / "summary.json").write_text(json.dumps({"inputs": 1}))
    (pred / "results.jsonl").write_text("")
    return pred


def test_evaluate_with_gt_and_pred_swapped_says_so(tmp_path: Path) -> None:
    pred = _predictions(tmp_path)
    code, out = run("evaluate", "--gt", pred, "--pred", GT, "--no-progress", "-j", "1")
    assert code == 2
    one_error_line(out, "swapped")


def test_evaluate_never_counts_summary_json_as_a_frame(tmp_path: Path) -> None:
    gt = tmp_path / "gt"
    gt.mkdir()
    shutil.copy(GT / "00010.json", gt / "00010.json")
    (gt / "summary.json").write_text("{}")
    code, out = run("evaluate", "--gt", gt, "--pred", _predictions(tmp_path), "--no-progress", "-j", "1")
    assert code == 0, out
    assert "frames 1," in out and "error" not in out


def test_evaluate_error_list_names_only_a_file_that_is_written(tmp_path: Path) -> None:
    gt = tmp_path / "gt"
    gt.mkdir()
    shutil.copy(GT / "00010.json", gt / "00010.json")
    (gt / "00011.json").write_text("not json")
    pred = _predictions(tmp_path)
    code, out = run("evaluate", "--gt", gt, "--pred", pred, "--no-progress", "-j", "1")
    assert code == 0 and "1 frame(s) with errors" in out and "--json" not in out, out
    code, out = run("evaluate", "--gt", gt, "--pred", pred, "--no-progress", "--json", tmp_path / "s.json")
    assert code == 0 and "listed in --json" in out, out


def test_evaluate_reads_the_cameras_jsonl_of_pitchcal_video(tmp_path: Path) -> None:
    """Frame N of cameras.jsonl predicts annotation N; the score equals that of the same camera as a file."""
    from pitchcal.camera import Camera

    cam = Camera.from_json(CAMERA).to_dict()
    gt = tmp_path / "annotations"
    gt.mkdir()
    shutil.copy(GT / "00010.json", gt / "000003.json")
    shutil.copy(GT / "00018.json", gt / "000004.json")
    jsonl = tmp_path / "cameras.jsonl"
    recs = [{"index": 3, "camera": cam}, {"index": 4, "camera": None}, {"index": 5, "camera": cam}]
    jsonl.write_text("".join(json.dumps(r) + "\n" for r in recs))
    code, out = run("evaluate", "--gt", gt, "--pred", jsonl, "--json", tmp_path / "a.json", "--no-progress")
    assert code == 0, out
    a = json.loads((tmp_path / "a.json").read_text())
    pred = tmp_path / "pred"
    pred.mkdir()
    shutil.copy(CAMERA, pred / "camera_000003.json")
    code, out = run("evaluate", "--gt", gt, "--pred", pred, "--json", tmp_path / "b.json", "--no-progress")
    assert code == 0, out
    b = json.loads((tmp_path / "b.json").read_text())
    assert a["frames"] == b["frames"] == 2
    assert a["completeness"] == b["completeness"] == 0.5
    assert a["score"] == b["score"] and a["acc@5"] == b["acc@5"] and a["acc@20"] == b["acc@20"]
    assert a["acc@20"] is not None and a["acc@20"] > 0  # the camera really was read and scored
    bad = tmp_path / "bad.jsonl"
    bad.write_text("{}\n")
    code, out = run("evaluate", "--gt", gt, "--pred", bad, "--no-progress")
    assert code == 2
    one_error_line(out, "no frame records")


# ------------------------------------------------------------------------------------ tracebacks -> 1 line
@pytest.mark.parametrize("content", [None, "refine: [1, 2\n", "no_such_field: 3\n", "- a list\n"])
def test_calibrate_annotations_bad_config_is_one_line(tmp_path: Path, content: str | None) -> None:
    cfg = tmp_path / "bad.yaml"
    if content is not None:
        cfg.write_text(content)
    code, out = run("calibrate-annotations", "--annotations", GT, "--out", tmp_path / "o", "--config", cfg)
    assert code == 2
    one_error_line(out, "--config", str(cfg))
    assert not (tmp_path / "o").exists()


def test_export_weights_of_a_non_safetensors_file_is_one_line(tmp_path: Path) -> None:
    src = tmp_path / "state.pt"
    src.write_bytes(b"\x80\x02not a safetensors file at all" * 10)
    code, out = run("export-weights", src, tmp_path / "w.safetensors")
    assert code == 2
    one_error_line(out, "not a safetensors weights file")
    assert not (tmp_path / "w.safetensors").exists()


# ---------------------------------------------------------------------------------------------- help texts
def test_help_shows_no_value_placeholder_for_flags_and_keeps_the_tune_extra() -> None:
    code, out = run("calibrate", "--help")
    assert code == 0 and "--overlay" in out and "--flip-test" in out
    assert "<bool>" not in out
    assert "<path>" in out  # options that take a value still show it
    code, out = run("tune", "--help")
    assert code == 0 and "pitchcal[tune]" in " ".join(out.split()) and "``" not in out
    for cmd in ("calibrate", "video", "export-onnx"):  # the extras an option needs are named, not eaten as markup
        code, out = run(cmd, "--help")
        assert code == 0 and "pitchcal[train]" in "".join(out.split()), cmd
