"""The SoccerNet camera metric against the official evaluator's numbers, hand-built cases, the CLI, the keypoint metric."""

from __future__ import annotations

import functools
import json
import math
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from factories import SN22_DEV, TESTS_DATA, require_shared
from pitchcal.cli import app
from pitchcal.evaluate import (
    CLASS_ORDER,
    DiscoveryError,
    FrameRecord,
    GroundTruth,
    GroundTruthError,
    Summary,
    aggregate,
    evaluate_camera,
    evaluate_folder,
    evaluate_json,
    evaluate_keypoints,
    evaluate_polylines,
    find_ground_truth,
    find_predictions,
    keypoint_errors,
    keypoints_from_record,
    normalise_thresholds,
    point_polyline_distances,
    scale_annotation,
)
from pitchcal.pitch import MIRROR, Marking
from pitchcal.polylines import PackedPolylines

FIXTURE = TESTS_DATA / "sn22"

# ../shared/data/sn22-dev/REFERENCE.md: the official evalai_camera.py logic, 960x540, NBJW cameras (float32 values)
REFERENCE_NBJW = {
    5: dict(acc=0.7538703, score=0.7425623, precision=0.7598202, recall=0.982533),
    10: dict(acc=0.89554423, score=0.8821111, precision=0.90252864, recall=0.98651075),
    20: dict(acc=0.93330485, score=0.91930526, precision=0.94070643, recall=0.98737407),
}
REFERENCE_PNLCALIB = {"acc@5": 0.81271, "acc@10": 0.92558, "acc@20": 0.94819, "score": 0.80052}


@functools.lru_cache(maxsize=2)
def _dev(method: str) -> tuple[Summary, list[FrameRecord]]:
    """The dev set evaluated once per pytest process (each run is 400 frames)."""
    dev = require_shared(SN22_DEV)
    return evaluate_folder(dev / "gt", dev / method)


def _per_image(path: Path) -> dict[str, dict]:
    return {r["id"]: r for r in (json.loads(line) for line in path.read_text().splitlines() if line.strip())}


# ------------------------------------------------------------------------------------------ reference numbers
def test_reference_numbers_nbjw() -> None:
    summary, _ = _dev("nbjw")
    assert (summary.frames, summary.predicted) == (400, 394)
    assert summary.completeness == pytest.approx(0.985, abs=1e-12)
    for t, ref in REFERENCE_NBJW.items():
        assert summary.accuracy[t] == pytest.approx(ref["acc"], abs=1e-6), t
        assert summary.completeness * summary.accuracy[t] == pytest.approx(ref["score"], abs=1e-6), t
        assert summary.precision[t] == pytest.approx(ref["precision"], abs=1e-6), t
        assert summary.recall[t] == pytest.approx(ref["recall"], abs=1e-6), t
    assert summary.score == pytest.approx(REFERENCE_NBJW[5]["score"], abs=1e-6)
    assert summary.errors == []


def test_reference_numbers_pnlcalib() -> None:
    summary, _ = _dev("pnlcalib")
    d = summary.to_dict()
    for key, ref in REFERENCE_PNLCALIB.items():
        assert d[key] == pytest.approx(ref, abs=5e-6), key  # REFERENCE.md gives 5 decimals
    # and to 1e-6: what the official code computes for these files (measured with the official functions)
    assert d["acc@5"] == pytest.approx(0.8127112984657288, abs=1e-6)
    assert d["score"] == pytest.approx(0.800520658493042, abs=1e-6)
    assert d["completeness"] == pytest.approx(0.985)


def test_per_image_values_match_official_on_all_400() -> None:
    dev = require_shared(SN22_DEV)
    official = _per_image(dev / "nbjw_per_image.jsonl")
    _, records = _dev("nbjw")
    assert {r.id for r in records} == set(official)
    worst = 0.0
    for rec in records:
        ref = official[rec.id]
        if rec.result is None:
            assert "acc@5" not in ref, rec.id
            continue
        mine = rec.result.to_record()
        worst = max(worst, *(abs(mine[f"acc@{t}"] - ref[f"acc@{t}"]) for t in (5, 10, 20)))
    assert worst < 1e-9


def test_fixture_per_image_values_pinned() -> None:
    """No shared data needed: the shipped fixture against the official per-image values."""
    official = _per_image(FIXTURE / "nbjw_per_image.jsonl")
    summary, records = evaluate_folder(FIXTURE / "gt", FIXTURE / "nbjw")
    assert (summary.frames, summary.predicted) == (14, 12)
    assert sum(1 for r in records if r.missing) == 2
    for rec in records:
        ref = official[rec.id]
        if rec.result is None:
            assert "acc@5" not in ref
            continue
        mine = rec.result.to_record()
        for t in (5, 10, 20):
            assert mine[f"acc@{t}"] == pytest.approx(ref[f"acc@{t}"], abs=1e-12), (rec.id, t)
    # frames chosen for the mirror rule: 01766 is scored with the mirrored labels at every threshold,
    # 00110 only at 5 px (where both labellings give 0: the tie keeps the mirrored one)
    by_id = {r.id: r.result for r in records}
    assert by_id["01766"] is not None and by_id["01766"].mirrored.all()
    assert by_id["00110"] is not None and by_id["00110"].mirrored.tolist() == [True, False, False]
    mean5 = np.mean([np.float32(official[r.id]["acc@5"]) for r in records if r.result is not None])
    assert summary.accuracy[5.0] == pytest.approx(float(mean5), abs=1e-6)
    assert summary.score == pytest.approx(12 / 14 * float(mean5), abs=1e-6)


# ------------------------------------------------------------------------------------------ hand-built cases
def _packed(polylines: dict[Marking, list[tuple[float, float]]]) -> PackedPolylines:
    order = list(Marking)
    items = sorted(polylines.items(), key=lambda kv: order.index(kv[0]))
    pts = np.array([p for _, pl in items for p in pl], dtype=np.float64).reshape(-1, 2)
    offsets = np.concatenate([[0], np.cumsum([len(pl) for _, pl in items])]).astype(np.int64)
    idx = np.array([order.index(m) for m, _ in items], dtype=np.int64)
    return PackedPolylines(tuple(m for m, _ in items), pts, offsets, idx)


def _gt(classes: dict[str, list[tuple[float, float]]]) -> GroundTruth:
    """A pixel GT (960x540) from pixel points, through the normalised format."""
    return scale_annotation({k: [{"x": x / 959, "y": y / 539} for x, y in v] for k, v in classes.items()})


def test_point_polyline_distance_hand_values() -> None:
    poly = _packed(
        {
            Marking.SIDE_LINE_TOP: [(0, 0), (10, 0), (10, 10)],  # an L
            Marking.MIDDLE_LINE: [(100, 100)],  # a 1-point polyline
            Marking.CIRCLE_CENTRAL: [(0, 50), (0, 50), (4, 50)],  # with a zero-length segment
        }
    )
    pts = np.array([[5, 3], [-3, 4], [13, 5], [10, 0], [103, 104], [-3, 46], [2, 51]], dtype=np.float64)
    which = np.array([0, 0, 0, 0, 1, 2, 2])
    order = [m for m in Marking if m in poly.markings]
    assert order == list(poly.markings)
    k_top, k_mid, k_circ = (
        poly.markings.index(m) for m in (Marking.SIDE_LINE_TOP, Marking.MIDDLE_LINE, Marking.CIRCLE_CENTRAL)
    )
    which = np.array([k_top] * 4 + [k_mid] + [k_circ] * 2)
    d = point_polyline_distances(pts, poly, which)
    np.testing.assert_allclose(d, [3.0, 5.0, 3.0, 0.0, 5.0, 5.0, 1.0], atol=1e-12)


def test_strict_threshold_fp_fn_and_accuracy() -> None:
    poly = _packed(
        {
            Marking.SIDE_LINE_TOP: [(0, 100), (900, 100)],
            Marking.MIDDLE_LINE: [(450, 0), (450, 500)],
            Marking.CIRCLE_CENTRAL: [(300, 300), (310, 300)],  # seen but not annotated: FP
        }
    )
    gt = GroundTruth(
        classes=np.array(
            [
                CLASS_ORDER.index("Side line top"),
                CLASS_ORDER.index("Middle line"),
                CLASS_ORDER.index("Side line left"),
            ]
        ),  # fmt: skip
        points=np.array([[450, 104.0], [200, 105.0], [455.0, 250], [10, 10]]),  # 4 px, exactly 5 px, 5 px; FN
        offsets=np.array([0, 2, 3, 4]),
    )
    res = evaluate_polylines(poly, gt, (5.0, 10.0))
    # 5 px: 'Side line top' has a point at exactly 5 px (not < 5) -> FP, 'Middle line' at exactly 5 px -> FP,
    # the circle is an FP (not annotated), 'Side line left' an FN: accuracy 0, the same as with the mirrored labels
    # (TP 0, FP 3, FN 2: the sides become 'Side line bottom' / 'right', unseen), and the tie keeps the mirrored
    assert (res.tp.tolist(), res.fp.tolist(), res.fn.tolist()) == ([0, 2], [3, 1], [2, 1])
    assert res.mirrored.tolist() == [True, False]
    assert res.accuracy.dtype == np.float32
    assert res.accuracy.tolist() == [0.0, pytest.approx(2 / 4)]
    assert res.precision[1] == pytest.approx(2 / 3) and res.recall[1] == pytest.approx(2 / 3)
    # per-class point confusion [TP, FP, FN] at 10 px (original labels: mirrored ones see nothing)
    assert not res.mirrored[1]
    cp = {
        CLASS_ORDER[c]: res.class_points[c, 1].tolist()
        for c in range(len(CLASS_ORDER))
        if res.class_points[c, 1].any()
    }
    assert cp == {"Side line top": [2, 0, 0], "Middle line": [1, 0, 0], "Circle central": [0, 9, 0],
                  "Side line left": [0, 0, 1]}  # fmt: skip


def test_mirror_rule_and_tie() -> None:
    poly = _packed(
        {Marking.SIDE_LINE_BOTTOM: [(0, 400), (900, 400)], Marking.MIDDLE_LINE: [(450, 0), (450, 500)]}
    )
    # labelled 'Side line top' where the camera sees the bottom one: only the mirrored labels fit
    res = evaluate_polylines(
        poly, _gt({"Side line top": [(100, 401), (800, 399)], "Middle line": [(450, 10)]}), (5,)
    )
    assert res.mirrored.tolist() == [True] and res.accuracy.tolist() == [1.0]
    # the original labels fit: kept only because strictly better
    res = evaluate_polylines(poly, _gt({"Side line bottom": [(100, 401)], "Middle line": [(450, 10)]}), (5,))
    assert res.mirrored.tolist() == [False] and res.accuracy.tolist() == [1.0]
    # a tie (a class that is its own mirror) keeps the mirrored labels
    res = evaluate_polylines(poly, _gt({"Middle line": [(450, 10)]}), (5,))
    assert res.mirrored.tolist() == [True] and res.accuracy[0] == pytest.approx(0.5)


def test_camera_that_sees_nothing_scores_zero() -> None:
    cam = json.loads((FIXTURE / "nbjw" / "camera_00010.json").read_text())
    cam["tilt_degrees"] = 0.0  # straight down from 15 m: the centre of the pitch only...
    cam["position_meters"] = [0.0, 0.0, 1000.0]  # ...but below the ground, looking at the sky side
    rec = evaluate_json("x", (FIXTURE / "gt" / "00010.json").read_text(), json.dumps(cam))
    assert rec.result is not None and rec.result.visible == ()
    assert rec.result.accuracy.tolist() == [0.0, 0.0, 0.0]
    assert math.isnan(rec.result.precision[0]) and rec.result.recall[0] == 0.0


def test_scale_annotation_official_rules() -> None:
    gt = scale_annotation(
        {"Middle line": [{"x": 0.5, "y": 1.0}], "Side line top": [], "Goal unknown": [{"x": 1, "y": 0}]}
    )
    assert gt.names == ["Middle line", "Goal unknown"]  # empty classes dropped
    np.testing.assert_array_equal(gt.points, [[0.5 * 959, 539.0], [959.0, 0.0]])  # x·(W−1), y·(H−1)
    for bad, msg in [
        ([1, 2], "JSON object"),
        ({"Side line middle": [{"x": 0, "y": 0}]}, "unknown class"),
        ({"Goal left post left": [{"x": 0, "y": 0}]}, "unknown class"),  # the trailing space matters
        ({"Middle line": {"x": 0}}, "list of points"),
        ({"Middle line": [{"x": 0}]}, "not an {'x', 'y'} object"),
        ({"Middle line": [[0, 1]]}, "not an {'x', 'y'} object"),
        ({"Middle line": [{"x": "0.5", "y": 0}]}, "non-numeric"),
        ({"Middle line": [{"x": float("nan"), "y": 0}]}, "non-finite"),
    ]:
        with pytest.raises(GroundTruthError, match=msg):
            scale_annotation(bad)


def test_unknown_classes_always_fn() -> None:
    cam = (FIXTURE / "nbjw" / "camera_00051.json").read_text()
    gt = json.loads((FIXTURE / "gt" / "00051.json").read_text())
    base = evaluate_json("a", json.dumps(gt), cam).result
    gt["Line unknown"] = [{"x": 0.5, "y": 0.5}]
    res = evaluate_json("a", json.dumps(gt), cam).result
    assert base is not None and res is not None
    assert (res.fn - base.fn).tolist() == [1, 1, 1] and (res.tp == base.tp).all()


def test_evaluate_camera_accepts_normalised_dict() -> None:
    from pitchcal.camera import Camera

    cam = Camera.from_json(FIXTURE / "nbjw" / "camera_00051.json")
    gt = json.loads((FIXTURE / "gt" / "00051.json").read_text())
    res = evaluate_camera(cam, gt)
    assert res.accuracy.tolist() == [1.0, 1.0, 1.0]
    assert set(res.visible) >= {k for k in gt if gt[k]} - {"Line unknown", "Goal unknown"}


def test_mirror_table_is_an_involution_over_all_metric_classes() -> None:
    assert set(CLASS_ORDER) == set(MIRROR) and len(CLASS_ORDER) == 28
    assert all(MIRROR[MIRROR[c]] == c for c in CLASS_ORDER)


# ------------------------------------------------------------------------------------------ aggregation
def test_aggregate_missing_frames_and_errors() -> None:
    gt = (FIXTURE / "gt" / "00051.json").read_bytes()
    cam = (FIXTURE / "nbjw" / "camera_00051.json").read_bytes()
    recs = [
        evaluate_json("a", gt, cam),
        evaluate_json("b", gt, None),  # missing prediction: out of the mean, lowers completeness
        evaluate_json("c", gt, b"{not json"),  # unreadable prediction: counted as missing, reported
        evaluate_json("d", b"[]", cam),  # unusable GT: skipped, reported
    ]
    s = aggregate(recs, (5.0, 10.0, 20.0))
    assert (s.frames, s.predicted) == (3, 1)
    assert s.completeness == pytest.approx(1 / 3)
    assert s.accuracy[5.0] == 1.0
    assert s.score == pytest.approx(float(np.float32(1 / 3)), abs=1e-7)
    assert [e["id"] for e in s.errors] == ["c", "d"]
    assert recs[2].to_json()["missing"] is True and "error" in recs[2].to_json()
    assert recs[3].to_json()["skipped"] is True
    d = s.to_dict()
    for key in ("frames", "predicted", "completeness", "acc@5", "acc@10", "acc@20", "precision@5", "recall@20",
                "score", "per_class", "errors"):  # fmt: skip
        assert key in d
    assert d["per_class"]["Goal left post left "]["acc@5"] == 1.0 and "Middle line" not in d["per_class"]


def test_aggregate_is_float32_mean() -> None:
    gt = json.loads((FIXTURE / "gt" / "00010.json").read_text())
    recs = [evaluate_json(i, (FIXTURE / "gt" / f"{i}.json").read_text(), (FIXTURE / "nbjw" / f"camera_{i}.json").read_text())
            for i in ("00010", "00018", "00039")]  # fmt: skip
    s = aggregate(recs)
    accs = np.array([r.result.accuracy[0] for r in recs if r.result is not None], dtype=np.float32)
    assert s.accuracy[5.0] == float(np.mean(accs))
    assert gt  # the annotation was read


def test_thresholds_always_include_5() -> None:
    assert normalise_thresholds([10]) == (5.0, 10.0)
    assert normalise_thresholds(None) == (5.0, 10.0, 20.0)
    with pytest.raises(ValueError):
        normalise_thresholds([0])


def test_bad_predictions_reported_per_frame() -> None:
    gt = (FIXTURE / "gt" / "00010.json").read_text()
    cam = json.loads((FIXTURE / "nbjw" / "camera_00010.json").read_text())
    nan_cam = json.dumps({**cam, "x_focal_length": float("nan")})  # json writes NaN, which json reads
    no_key = json.dumps({k: v for k, v in cam.items() if k != "thin_prism_distortion"})
    for text, msg in [(nan_cam, "not finite"), (no_key, "misses key"), ("[1]", "object"), ("", "JSON")]:
        rec = evaluate_json("x", gt, text)
        assert rec.result is None and rec.missing and rec.error is not None and msg in rec.error, (
            text,
            rec.error,
        )


# ------------------------------------------------------------------------------------------ discovery and CLI
def _copy_fixture(dst: Path, split: str | None = None, pred_split: str | None = None) -> tuple[Path, Path]:
    gt_dir = dst / "gt" / split if split else dst / "gt"
    pred_dir = dst / "pred" / pred_split if pred_split else dst / "pred"
    shutil.copytree(FIXTURE / "gt", gt_dir)
    shutil.copytree(FIXTURE / "nbjw", pred_dir)
    return dst / "gt", dst / "pred"


def _zip(folder: Path, out: Path, with_dirs: bool = False) -> Path:
    with zipfile.ZipFile(out, "w") as zf:
        for p in sorted(folder.rglob("*")):
            rel = p.relative_to(folder).as_posix()
            if p.is_dir():
                if with_dirs:
                    zf.writestr(rel + "/", "")  # what `zip -r` writes
            else:
                zf.write(p, rel)
    return out


runner = CliRunner()


def _run(*args: str) -> tuple[int, str]:
    res = runner.invoke(app, ["evaluate", *args, "--no-progress"])
    return res.exit_code, res.output


def test_cli_folder_json_and_per_image(tmp_path: Path) -> None:
    gt, pred = _copy_fixture(tmp_path)
    code, out = _run("--gt", str(gt), "--pred", str(pred), "--json", str(tmp_path / "o.json"),
                     "--per-image", str(tmp_path / "o.jsonl"), "-t", "5", "-t", "10", "-t", "20")  # fmt: skip
    assert code == 0, out
    assert "Score" in out
    doc = json.loads((tmp_path / "o.json").read_text())
    assert (doc["frames"], doc["predicted"]) == (14, 12)
    assert doc["completeness"] == pytest.approx(12 / 14)
    assert doc["score"] == pytest.approx(doc["completeness"] * doc["acc@5"], abs=1e-6)
    lines = _per_image(tmp_path / "o.jsonl")
    official = _per_image(FIXTURE / "nbjw_per_image.jsonl")
    assert set(lines) == set(official)
    for i, ref in official.items():
        if "acc@5" in ref:
            assert lines[i]["acc@5"] == pytest.approx(ref["acc@5"], abs=1e-12)
        else:
            assert lines[i] == {"id": i, "missing": True}


def test_cli_zips_and_split_folders(tmp_path: Path) -> None:
    expected = evaluate_folder(FIXTURE / "gt", FIXTURE / "nbjw")[0].to_dict()
    gt, pred = _copy_fixture(tmp_path / "a", split="test", pred_split="test")
    (gt / "test" / "per_match_info.json").write_text("{}")  # SoccerNet metadata: not a frame
    cases = [
        (gt, pred),  # split subfolders in both
        (_zip(gt, tmp_path / "gt.zip", with_dirs=True), _zip(pred, tmp_path / "pred.zip")),  # evalai layout
        (
            _zip(gt / "test", tmp_path / "flat.zip"),
            _zip(pred / "test", tmp_path / "flatpred.zip"),
        ),  # NBJW layout
    ]
    for g, p in cases:
        code, out = _run("--gt", str(g), "--pred", str(p), "--json", str(tmp_path / "o.json"))
        assert code == 0, out
        doc = json.loads((tmp_path / "o.json").read_text())
        for k in ("frames", "predicted", "acc@5", "acc@10", "acc@20", "score"):
            assert doc[k] == expected[k], (g, k)


def test_cli_bad_files_never_crash(tmp_path: Path) -> None:
    gt, pred = _copy_fixture(tmp_path)
    (gt / "99990.json").write_text("{broken")
    (gt / "99991.json").write_text(json.dumps({"Side line middle": [{"x": 0.1, "y": 0.2}]}))
    shutil.copy(gt / "00010.json", gt / "99992.json")
    shutil.copy(gt / "00010.json", gt / "99993.json")
    (pred / "camera_99992.json").write_text('{"pan_degrees": NaN}')
    cam = json.loads((pred / "camera_00010.json").read_text())
    cam["position_meters"] = [0, 0]
    (pred / "camera_99993.json").write_text(json.dumps(cam))
    code, out = _run("--gt", str(gt), "--pred", str(pred), "--json", str(tmp_path / "o.json"),
                     "--per-image", str(tmp_path / "o.jsonl"))  # fmt: skip
    assert code == 0, out
    doc = json.loads((tmp_path / "o.json").read_text())
    errors = {e["id"]: e["error"] for e in doc["errors"]}
    assert set(errors) == {"99990", "99991", "99992", "99993"}
    assert "not valid JSON" in errors["99990"] and "unknown class" in errors["99991"]
    assert "misses key" in errors["99992"] and "position_meters" in errors["99993"]
    assert (doc["frames"], doc["predicted"]) == (16, 12)  # unusable GT skipped, bad cameras = missing
    lines = _per_image(tmp_path / "o.jsonl")
    assert lines["99990"]["skipped"] and lines["99992"]["missing"] and "error" in lines["99993"]


def test_cli_workers_match_single_process(tmp_path: Path) -> None:
    """Enough frames for the worker pool: the same records in the same order as one process."""
    (tmp_path / "gt").mkdir()
    (tmp_path / "pred").mkdir()
    for k in range(8):
        for p in (FIXTURE / "gt").glob("*.json"):
            shutil.copy(p, tmp_path / "gt" / f"r{k}_{p.name}")
            cam = FIXTURE / "nbjw" / f"camera_{p.name}"
            if cam.exists():
                shutil.copy(cam, tmp_path / "pred" / f"camera_r{k}_{p.name}")
    outs = []
    for w in ("1", "2"):
        code, out = _run("--gt", str(tmp_path / "gt"), "--pred", str(tmp_path / "pred"), "--workers", w,
                         "--per-image", str(tmp_path / f"o{w}.jsonl"))  # fmt: skip
        assert code == 0, out
        outs.append((tmp_path / f"o{w}.jsonl").read_text())
    assert outs[0] == outs[1] and len(outs[0].splitlines()) == 112


def test_discovery_rules(tmp_path: Path) -> None:
    (tmp_path / "valid").mkdir()
    (tmp_path / "test").mkdir()
    shutil.copy(FIXTURE / "gt" / "00010.json", tmp_path / "valid")
    shutil.copy(FIXTURE / "gt" / "00018.json", tmp_path / "test")
    with pytest.raises(DiscoveryError, match="several split folders"):
        find_ground_truth(tmp_path)
    code, out = _run("--gt", str(tmp_path), "--pred", str(tmp_path))
    assert code == 2 and "several split folders" in out
    shutil.copy(FIXTURE / "gt" / "00039.json", tmp_path)  # the top level wins; subfolders are never mixed in
    src, ids = find_ground_truth(tmp_path)
    assert ids == ["00039"] and src.prefix == ""
    with pytest.raises(DiscoveryError, match="does not exist"):
        find_ground_truth(tmp_path / "nope")
    # predictions in several split folders: the GT's split is preferred
    (tmp_path / "p" / "valid").mkdir(parents=True)
    (tmp_path / "p" / "test").mkdir()
    for s in ("valid", "test"):
        shutil.copy(FIXTURE / "nbjw" / "camera_00010.json", tmp_path / "p" / s)
    src, preds = find_predictions(tmp_path / "p", "test")
    assert src.prefix == "test/" and preds == {"00010": "camera_00010.json"}
    with pytest.raises(DiscoveryError):
        find_predictions(tmp_path / "p", None)


def test_frame_record_json_shapes() -> None:
    assert FrameRecord("7").to_json() == {"id": "7", "missing": True}


# ------------------------------------------------------------------------------------------ keypoint metric
def _kp(points: dict[int, tuple[float, float]]) -> np.ndarray:
    a = np.full((57, 2), np.nan)
    for i, p in points.items():
        a[i] = p
    return a


def test_keypoint_metric_hand_values() -> None:
    truth1 = _kp({0: (10, 10), 1: (100, 100), 2: (50, 50)})
    pred1 = _kp({0: (13, 14), 1: (100, 101), 5: (0, 0), 2: (60, 50)})
    conf1 = np.zeros(57)
    conf1[[0, 1, 5]] = 0.9
    conf1[2] = 0.4  # below the threshold: a miss, not an L2 sample
    truth2 = _kp({3: (0, 0)})
    m = evaluate_keypoints([(truth1, pred1, conf1), (truth2, None, None)], threshold=0.5)
    assert (m.images, m.missing_predictions) == (2, 1)
    assert (m.true_points, m.predicted_points, m.matched, m.misses, m.false_points) == (4, 3, 2, 2, 1)
    assert m.mean_l2_px == pytest.approx(3.0) and m.median_l2_px == pytest.approx(3.0)  # (5 + 1) / 2
    assert m.precision == pytest.approx(2 / 3) and m.recall == pytest.approx(2 / 4)
    assert m.per_keypoint["misses"][[2, 3]].tolist() == [1, 1] and m.per_keypoint["false_points"][5] == 1
    l2, present, detected = keypoint_errors(truth1, pred1, conf1, 0.3)  # now point 2 is detected: 10 px
    assert l2[2] == pytest.approx(10.0) and present.sum() == 3 and detected.sum() == 4
    with pytest.raises(ValueError, match="57"):
        keypoint_errors(np.zeros((56, 2)), np.zeros((57, 2)))


def test_keypoint_records_and_cli(tmp_path: Path) -> None:
    kps = [None] * 57
    kps[0], kps[4] = [10.0, 20.0], [30.0, 40.0]
    pk = [None] * 57
    pk[0], pk[4], pk[9] = [13.0, 24.0], [30.0, 40.0], [1.0, 1.0]
    conf = [0.0] * 57
    conf[0] = conf[4] = conf[9] = 0.8
    (tmp_path / "t.jsonl").write_text(
        json.dumps({"id": "a", "keypoints": kps}) + "\n" + json.dumps({"id": "b", "error": "not JSON"}) + "\n"
    )
    (tmp_path / "p.jsonl").write_text(
        json.dumps({"id": "a", "keypoints": pk, "confidence": conf}) + "\nnot json\n"
    )
    t, c = keypoints_from_record({"id": "a", "keypoints": pk, "confidence": conf})
    assert c is not None and t[9].tolist() == [1.0, 1.0] and np.isnan(t[1]).all()
    with pytest.raises(ValueError):
        keypoints_from_record({"keypoints": [None] * 3})
    res = runner.invoke(app, ["evaluate-keypoints", "--truth", str(tmp_path / "t.jsonl"), "--pred",
                              str(tmp_path / "p.jsonl"), "--json", str(tmp_path / "k.json")])  # fmt: skip
    assert res.exit_code == 0, res.output
    doc = json.loads((tmp_path / "k.json").read_text())
    assert (doc["matched"], doc["misses"], doc["false_points"]) == (2, 0, 1)
    assert doc["mean_l2_px"] == pytest.approx(2.5) and doc["median_l2_px"] == pytest.approx(2.5)
    assert len(doc["errors"]) == 2
