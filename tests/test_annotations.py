"""The annotation pipeline: exact on simulated annotations of real cameras, pinned on real files, safe on bad input."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from factories import SN22_DEV, TESTS_DATA, broadcast_cameras, require_shared
from pitchcal.annotations import (
    CONIC_DERIVED_INDICES,
    AnnotationError,
    Derived,
    derive,
    load_annotation,
)
from pitchcal.camera import Camera
from pitchcal.cli import app
from pitchcal.pitch import LINE_MODEL_CLASSES, MIRROR, SOCCERNET_PITCH, Marking
from pitchcal.synth.annotator import simulate_annotation, true_keypoints, true_lines

W, H = 960, 540
CAMS = broadcast_cameras()
FIXTURE = TESTS_DATA / "annotations"
PINNED = json.loads((TESTS_DATA / "annotations_pinned.json").read_text())
MIRROR_PERM = SOCCERNET_PITCH.keypoint_permutation(-1.0, -1.0)


def truth_for(d: Derived, cam: Camera) -> np.ndarray:
    """True keypoints in the labelling the derivation ended with (mirrored after a remap)."""
    t = true_keypoints(cam, (W, H))
    if d.remapped:
        m = np.full_like(t, np.nan)
        m[MIRROR_PERM] = t
        return m
    return t


def test_noise_free_simulation_is_exact_for_every_keypoint() -> None:
    n_points = 0
    for ci, cam in enumerate(CAMS):
        d = derive(simulate_annotation(cam, (W, H), np.random.default_rng(ci)))
        t = truth_for(d, cam)
        got = np.isfinite(d.keypoints[:, 0])
        assert not np.any(got & ~np.isfinite(t[:, 0])), (ci, np.flatnonzero(got & ~np.isfinite(t[:, 0])))
        err = np.linalg.norm(d.keypoints[got] - t[got], axis=1)
        assert err.max() < 0.5, (ci, err.max(), [d.sources[i] for i in np.flatnonzero(got)])
        n_points += int(got.sum())
        # nothing in the image that the geometry could give is lost (line-line points of two annotated lines)
        assert np.all(np.isfinite(d.quality[got])) and np.all((d.quality[got] >= 0) & (d.quality[got] <= 1))
    assert n_points > 15 * len(CAMS)


def test_every_group_is_exercised_and_exact() -> None:
    seen: dict[str, int] = {}
    for ci, cam in enumerate(CAMS):
        d = derive(simulate_annotation(cam, (W, H), np.random.default_rng(ci)))
        for s in d.sources:
            if s:
                seen[s] = seen.get(s, 0) + 1
    assert {"line-line", "line-conic", "tangent", "homography"} <= set(seen)
    assert seen["line-conic"] > 20 and seen["tangent"] > 20


def test_noisy_clicks_stay_close() -> None:
    errs = []
    for ci, cam in enumerate(CAMS[:25]):
        ann = simulate_annotation(cam, (W, H), np.random.default_rng(100 + ci), noise_px=1.0)
        d = derive(ann)
        t = truth_for(d, cam)
        ok = np.isfinite(d.keypoints[:, 0]) & np.isfinite(t[:, 0])
        errs.extend(np.linalg.norm(d.keypoints[ok] - t[ok], axis=1).tolist())
    e = np.array(errs)
    assert np.median(e) < 1.5
    assert np.percentile(e, 95) < 8.0


@pytest.mark.parametrize(
    ("source", "option", "ratio"),
    [("line-conic", "fuse_conics", 0.85), ("line-line", "fuse_line_line", 0.95)],
)
def test_fusing_with_the_annotation_homography_lowers_the_true_error(
    source: str, option: str, ratio: float
) -> None:
    """An analytic point (line-conic: a two-point local line fit and the arc; line-line: two straight fits
    extrapolated to the corner) and the annotation homography's prediction estimate the same image point with
    different errors; their inverse-variance mean is closer to the truth on noisy simulated clicks (measured on
    297 cameras: line-conic median 1.52 -> 0.91 px, line-line 1.66 -> 1.17 px)."""
    errs: dict[bool, list[float]] = {True: [], False: []}
    for ci, cam in enumerate(CAMS[:25]):
        ann = simulate_annotation(cam, (W, H), np.random.default_rng(100 + ci), noise_px=1.0)
        for fuse in (True, False):
            d = derive(ann, **{option: fuse})
            t = truth_for(d, cam)
            for i in range(57):
                if d.sources[i] == source and np.isfinite(t[i, 0]):
                    errs[fuse].append(float(np.linalg.norm(d.keypoints[i] - t[i])))
    assert len(errs[True]) >= 20 and abs(len(errs[True]) - len(errs[False])) <= 2
    assert np.median(errs[True]) < ratio * np.median(errs[False])


def test_line_targets_match_the_visible_segments() -> None:
    for ci, cam in enumerate(CAMS[:10]):
        d = derive(simulate_annotation(cam, (W, H), np.random.default_rng(ci)))
        tl = true_lines(cam, (W, H))
        for i, m in enumerate(LINE_MODEL_CLASSES):
            if d.remapped:
                continue
            assert np.isfinite(d.lines[i]).all() == np.isfinite(tl[i]).all(), (ci, m)
            if np.isfinite(tl[i]).all():
                d1 = np.linalg.norm(d.lines[i] - tl[i], axis=-1).max()
                d2 = np.linalg.norm(d.lines[i][::-1] - tl[i], axis=-1).max()
                assert min(d1, d2) < 1e-3


@pytest.mark.parametrize(
    ("ci", "wrong", "as_"),
    [(0, "Big rect. right main", "Big rect. left top"), (2, "Big rect. left main", "Big rect. left bottom")],
)
def test_one_mislabelled_class_is_dropped_not_the_whole_fill(ci: int, wrong: str, as_: str) -> None:
    """A class drawn under another class's name makes every homography of the whole annotation fail its gates;
    the class the robust fit disowns is dropped and the rest gives correct fills (true error < 5 px)."""
    ann = simulate_annotation(CAMS[ci], (W, H), np.random.default_rng(ci), noise_px=1.0)
    ann = {(as_ if k == wrong else k): v for k, v in ann.items()}
    before = derive(ann, drop_outlier_class=False)
    d = derive(ann)
    assert before.homography is None and d.homography is not None
    assert any(w.startswith(f"{as_}: inconsistent with the rest") for w in d.warnings), d.warnings
    assert Marking.from_name(as_) not in d.line_points
    assert d.n_keypoints >= before.n_keypoints + 4
    t = truth_for(d, CAMS[ci])
    ok = np.isfinite(d.keypoints[:, 0]) & np.isfinite(t[:, 0])
    assert ok.sum() >= d.n_keypoints - 1
    assert np.linalg.norm(d.keypoints[ok] - t[ok], axis=1).max() < 5.0


def test_real_image_with_a_mislabelled_touch_line_is_salvaged_not_rejected() -> None:
    """sn22 01610: 'Side line bottom' is drawn where no bottom touch line can be (720 px off the rest), which
    mixes the orientations of the ground triangles. Left out, the rest is consistent and gives points that agree
    with NBJW's independent camera of the frame (~2 px); without the salvage the image is rejected."""
    ann = load_annotation(FIXTURE / "01610.json")
    rejected = derive(ann, drop_outlier_class=False)
    assert rejected.n_keypoints == 0 and rejected.reflection == "inconsistent"
    d = derive(ann)
    assert d.reflection is None and d.homography is not None
    assert any(w.startswith("Side line bottom: mislabelled") for w in d.warnings), d.warnings
    assert Marking.SIDE_LINE_BOTTOM not in d.line_points
    assert d.n_keypoints >= 10
    nbjw = Camera.from_json((TESTS_DATA / "cameras" / "nbjw_01610.json").read_text())
    ok = np.isfinite(d.keypoints[:, 0])
    uv, _ = nbjw.project(SOCCERNET_PITCH.keypoints[ok])
    err = np.linalg.norm(uv - d.keypoints[ok], axis=1)
    assert np.median(err) < 3.0 and err.max() < 10.0


def test_reflected_label_set_is_detected_and_repaired() -> None:
    tb = {m.value: n.value for m, n in SOCCERNET_PITCH.marking_permutation(1.0, -1.0).items()}
    repaired = 0
    for ci, cam in enumerate(CAMS[:20]):
        ann = simulate_annotation(cam, (W, H), np.random.default_rng(ci))
        good = derive(ann)
        if good.n_keypoints < 6 or sum(s == "line-line" for s in good.sources) < 4:
            continue
        bad = derive({tb[k]: v for k, v in ann.items()})  # top/bottom swapped alone: no camera can see this
        assert bad.reflection == "repaired", (ci, bad.warnings)
        assert any("reflected label set" in w for w in bad.warnings)
        t = truth_for(bad, cam)
        ok = np.isfinite(bad.keypoints[:, 0])
        assert ok.sum() >= 4
        assert np.linalg.norm(bad.keypoints[ok] - t[ok], axis=1).max() < 0.5
        repaired += 1
    assert repaired >= 5


def test_behind_the_goal_view_is_remapped_so_the_near_goal_is_left() -> None:
    # a camera behind the right goal looking along the long axis towards -x
    cam = Camera.from_pan_tilt_roll(-90.0, 75.0, 0.0, [70.0, 0.0, -18.0], 900.0)
    ann = simulate_annotation(cam, (W, H), np.random.default_rng(0))
    assert any("right" in k for k in ann)
    d = derive(ann)
    assert d.remapped
    assert set(d.line_points) | set(d.conic_points) == {Marking.from_name(MIRROR[k]) for k in ann}
    t = truth_for(d, cam)
    ok = np.isfinite(d.keypoints[:, 0])
    assert ok.sum() >= 6
    assert np.linalg.norm(d.keypoints[ok] - t[ok], axis=1).max() < 0.5
    assert not derive(ann, remap=False).remapped


@pytest.mark.parametrize("pid", sorted(PINNED))
def test_real_annotations_pinned(pid: str) -> None:
    d = derive(load_annotation(FIXTURE / f"{pid}.json"))
    want = PINNED[pid]
    assert d.sources == want["sources"]
    assert d.remapped == want["remapped"] and d.reflection == want["reflection"]
    for got, exp in zip(d.keypoints, want["keypoints"], strict=True):
        if exp is None:
            assert not np.isfinite(got).any()
        else:
            np.testing.assert_allclose(got, exp, atol=0.05)
    assert Derived.to_record(d, pid)["keypoints"] == [
        None if p is None else [round(p[0], 3), round(p[1], 3)] for p in d.to_record(pid)["keypoints"]
    ]


def test_no_two_keypoints_on_one_pixel_on_the_fixture() -> None:
    for f in sorted(FIXTURE.glob("*.json")):
        k = derive(load_annotation(f)).keypoints
        k = k[np.isfinite(k[:, 0])]
        if len(k) < 2:
            continue
        d = np.linalg.norm(k[:, None] - k[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        assert d.min() >= 1.0, f.name


def test_bad_input_gives_warnings_not_exceptions(tmp_path: Path) -> None:
    d = derive({})
    assert d.n_keypoints == 0 and d.lines.shape == (23, 2, 2)
    d = derive({"Side line top": [], "Middle line": [{"x": 0.5, "y": 0.1}]})
    assert any("no valid points" in w for w in d.warnings)
    assert any("single point" in w for w in d.warnings)
    d = derive({"Side line top": [{"x": 0.1, "y": 0.1}, {"x": 0.1, "y": 0.1}, {"x": 0.9, "y": 0.2}]})
    assert any("duplicate" in w for w in d.warnings)
    assert np.isfinite(d.lines[LINE_MODEL_CLASSES.index(Marking.SIDE_LINE_TOP)]).all()
    collinear = [{"x": 0.1 * i, "y": 0.1 * i} for i in range(1, 7)]
    d = derive({"Circle central": collinear, "Middle line": [{"x": 0.5, "y": 0.0}, {"x": 0.5, "y": 1.0}]})
    assert any("collinear" in w for w in d.warnings)
    d = derive(
        {"Side line top": [{"x": float("nan"), "y": 0.1}, {"x": 0.2, "y": None}, {"x": 0.3, "y": 0.3}]}
    )
    assert any("invalid point" in w for w in d.warnings)
    d = derive({"Line unknown": [{"x": 0.1, "y": 0.1}], "Goal unknown": [], "Weird": [1, 2]})
    assert sorted(d.unknown_classes) == ["Goal unknown", "Line unknown", "Weird"]
    d = derive([1, 2, 3])  # type: ignore[arg-type]
    assert d.n_keypoints == 0 and d.warnings
    d = derive({"Side line top": "oops"})
    assert any("not a list" in w for w in d.warnings)
    bad = tmp_path / "x.json"
    bad.write_text("{not json")
    with pytest.raises(AnnotationError, match="not valid JSON"):
        load_annotation(bad)
    bad.write_text("[1, 2]")
    with pytest.raises(AnnotationError):
        load_annotation(bad)
    with pytest.raises(AnnotationError):
        load_annotation(tmp_path / "missing.json")


def test_keypoints_cli_writes_sorted_records_and_survives_bad_files(tmp_path: Path) -> None:
    src = tmp_path / "gt"
    src.mkdir()
    for f in sorted(FIXTURE.glob("*.json"))[:2]:
        (src / f.name).write_text(f.read_text())
    (src / "00000.json").write_text("{broken")
    out = tmp_path / "kp.jsonl"
    res = CliRunner().invoke(
        app, ["keypoints", "--annotations", str(src), "--out", str(out), "--workers", "1"]
    )
    assert res.exit_code == 0, res.output
    recs = [json.loads(x) for x in out.read_text().splitlines()]
    assert [r["id"] for r in recs] == sorted(r["id"] for r in recs)
    assert "error" in recs[0] and recs[0]["id"] == "00000"
    for r in recs[1:]:
        assert len(r["keypoints"]) == 57 and len(r["sources"]) == 57 and len(r["lines"]) == 23
        assert set(r) >= {"id", "keypoints", "sources", "lines", "remapped", "warnings"}
        assert r["keypoints"] == PINNED[r["id"]]["keypoints"] or all(
            (a is None) == (b is None)
            for a, b in zip(r["keypoints"], PINNED[r["id"]]["keypoints"], strict=True)
        )


def test_show_annotations_draws_a_png(tmp_path: Path) -> None:
    out = tmp_path / "a.png"
    res = CliRunner().invoke(app, ["show-annotations", str(FIXTURE / "00028.json"), "--out", str(out)])
    assert res.exit_code == 0, res.output
    import cv2

    img = cv2.imread(str(out))
    assert img is not None and img.shape == (540, 960, 3)
    assert (img != 40).any()


@pytest.mark.slow
def test_dev_set_consistency_and_safety() -> None:
    """The issue's measurements on the 400 real dev annotations (see bench/annotations_quality.py)."""
    gt = require_shared(SN22_DEV / "gt")
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    from annotations_quality import consistency_errors, piled, reference_std

    files = sorted(gt.glob("*.json"))
    assert len(files) == 400
    derived = [derive(load_annotation(f)) for f in files]
    assert not any(piled(d) for d in derived)
    yields = np.array([d.n_keypoints for d in derived])
    assert yields.mean() > 14.0 and (yields >= 6).sum() >= 385
    errs, stds = [], []
    for d in derived:
        e = consistency_errors(d)
        if e:
            rs = reference_std(d)
            for k, v in e.items():
                errs.append(v)
                stds.append(rs.get(k, np.inf))
    a, s = np.array(errs), np.array(stds)
    assert len(a) > 500
    # measured: median 5.7 px, 33% beyond 10 px (the reference: 9.2 px, 48%) -- dominated by the error of the
    # protocol's own line-line homography where it extrapolates; where it is well determined (prediction std
    # < 2 px) the conic points agree: median 1.4 px, none beyond 10 px (see bench/annotations_quality.py)
    assert np.median(a) < 7.0 and np.mean(a > 10) < 0.40
    good = a[s < 2.0]
    assert len(good) > 50 and np.median(good) < 3.0 and np.mean(good > 10) < 0.05
    assert set(CONIC_DERIVED_INDICES) >= {44, 45, 46, 47, 51, 52, 53, 54}
