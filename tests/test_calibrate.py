"""The calibration engine on synthetic keypoints projected by real broadcast cameras, and on degenerate input."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from factories import broadcast_cameras
from pitchcal.calibrate import ALGORITHMS, CalibrationResult, FailReason, SolverConfig, calibrate
from pitchcal.calibrate import voter as voter_mod
from pitchcal.calibrate.config import load_solver_config
from pitchcal.calibrate.sanity import camera_problem
from pitchcal.camera import Camera
from pitchcal.pitch import SOCCERNET_PITCH, Keypoint, Marking
from pitchcal.synth.annotator import simulate_annotation

WH = (960, 540)
CAMERAS = broadcast_cameras()


def project_keypoints(camera: Camera, margin: float = 0.0) -> np.ndarray:
    """(57, 3) pixels + confidence 1 of the keypoints the camera sees inside the image (NaN elsewhere)."""
    uv, front = camera.project(SOCCERNET_PITCH.keypoints)
    inside = front & (uv[:, 0] >= -margin) & (uv[:, 0] < WH[0] + margin)
    inside &= (uv[:, 1] >= -margin) & (uv[:, 1] < WH[1] + margin)
    kp = np.full((57, 3), np.nan)
    kp[inside, :2] = uv[inside]
    kp[inside, 2] = 1.0
    return kp


def annotated_markings(camera: Camera, noise_px: float = 0.0, seed: int = 0) -> dict[Marking, np.ndarray]:
    """Simulated annotator clicks per class, in pixels."""
    ann = simulate_annotation(camera, WH, np.random.default_rng(seed), noise_px=noise_px)
    return {
        Marking.from_name(k): np.array([[p["x"] * (WH[0] - 1), p["y"] * (WH[1] - 1)] for p in v])
        for k, v in ann.items()
        if v
    }


def ground_count(kp: np.ndarray) -> int:
    return int(np.sum(np.isfinite(kp[:, 0]) & (SOCCERNET_PITCH.keypoints[:, 2] == 0)))


def assert_close(found: Camera, true: Camera, f_rel: float, pos_m: float, angle_deg: float) -> None:
    assert abs(found.fx - true.fx) / true.fx < f_rel, (found.fx, true.fx)
    assert np.linalg.norm(found.position - true.position) < pos_m, (found.position, true.position)
    r = found.rotation @ true.rotation.T
    angle = np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1)))
    assert angle < angle_deg


def well_covered(n: int, min_ground: int = 8) -> list[Camera]:
    return [c for c in CAMERAS if ground_count(project_keypoints(c)) >= min_ground][:n]


# ----------------------------------------------------------------------------------------- exact recovery
@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("refine", [False, True])
def test_exact_recovery_every_algorithm(algorithm: str, refine: bool) -> None:
    cfg = SolverConfig(algorithm=algorithm, refine=refine, roll_prior_deg=0.0)
    for cam in well_covered(8):
        r = calibrate(project_keypoints(cam), config=cfg)
        assert r, (algorithm, r.reason)
        assert_close(r.camera, cam, 1e-6, 1e-4, 1e-5)
        assert r.rmse < 1e-3
        assert r.camera.cx == 480.0 and r.camera.cy == 270.0
        assert r.camera.fx == r.camera.fy
        assert r.algorithm.startswith(algorithm)
        assert r.inliers.sum() == np.isfinite(project_keypoints(cam)[:, 0]).sum()


def test_default_priors_barely_move_exact_solutions() -> None:
    """The default roll and distortion priors pull exact data by a negligible amount."""
    for cam in well_covered(8):
        kp = project_keypoints(cam)
        r = calibrate(kp)
        assert r, r.reason
        assert_close(r.camera, cam, 1e-3, 0.1, 0.05)
        assert r.rmse < 0.1


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_recovery_with_noise(algorithm: str) -> None:
    rng = np.random.default_rng(1)
    cfg = SolverConfig(algorithm=algorithm)
    for cam in well_covered(8, min_ground=10):
        kp = project_keypoints(cam)
        kp[:, :2] += rng.normal(0, 0.5, (57, 2))
        r = calibrate(kp, config=cfg)
        assert r, r.reason
        assert_close(r.camera, cam, 0.03, 1.5, 0.3)
        assert r.rmse < 2.0


def test_goal_plane_points_are_used() -> None:
    with_goal = [c for c in CAMERAS if np.isfinite(project_keypoints(c)[[0, 1, 24, 25], 0]).sum() >= 2]
    assert with_goal, "the fixture should hold cameras that see a crossbar"
    rng = np.random.default_rng(2)
    for cam in with_goal[:5]:
        kp = project_keypoints(cam)
        kp[:, :2] += rng.normal(0, 0.3, (57, 2))
        for algorithm in ALGORITHMS:
            r = calibrate(kp, config=SolverConfig(algorithm=algorithm, distortion="none"))
            assert r, (algorithm, r.reason)
            assert_close(r.camera, cam, 0.03, 1.5, 0.3)
        r = calibrate(kp, config=SolverConfig(algorithm="multiplane", refine=False))
        crossbar = [k for k in (0, 1, 24, 25) if np.isfinite(kp[k, 0])]
        assert r.inliers[crossbar].all()


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_recovery_with_distortion(algorithm: str) -> None:
    """k1 is recovered from keypoints plus annotated line and conic points (with a weak prior on k1; the
    default prior is tuned for real frames, whose k1 is small, and pulls a large k1 towards 0)."""
    cfg = SolverConfig(algorithm=algorithm, distortion="k1", distortion_prior_sigma=2.0)
    for cam0 in well_covered(4, min_ground=10):
        k1 = -0.08
        cam = cam0.with_distortion([k1] + [0.0] * 11)
        marks = annotated_markings(cam)
        lines = {m: p for m, p in marks.items() if not m.is_conic}
        conics = {m: p for m, p in marks.items() if m.is_conic}
        r = calibrate(project_keypoints(cam), lines, conics, config=cfg)
        assert r, r.reason
        assert "refine" in r.algorithm
        assert abs(r.camera.distortion[0] - k1) < 0.01, r.camera.distortion[0]
        assert_close(r.camera, cam, 0.01, 0.5, 0.1)
        uv, _ = r.camera.project(SOCCERNET_PITCH.keypoints)
        true_uv, _ = cam.project(SOCCERNET_PITCH.keypoints)
        seen = np.isfinite(project_keypoints(cam)[:, 0])
        assert np.max(np.linalg.norm(uv[seen] - true_uv[seen], axis=1)) < 0.5


def test_distortion_none_fits_worse_than_k1_on_distorted_frames() -> None:
    cam = well_covered(1, min_ground=10)[0].with_distortion([-0.08] + [0.0] * 11)
    marks = annotated_markings(cam)
    kp = project_keypoints(cam)
    lines = {m: p for m, p in marks.items() if not m.is_conic}
    errs = {}
    for d in ("none", "k1", "k1k2"):
        r = calibrate(kp, lines, config=SolverConfig(distortion=d, distortion_prior_sigma=2.0))
        assert r
        errs[d] = r.rmse
    assert errs["k1"] < 0.3 and errs["k1k2"] < 0.3
    assert errs["none"] > 3 * errs["k1"]


def test_lines_fill_missing_keypoints() -> None:
    """With only 3 keypoints, the annotated lines' intersections (also outside the image) make it solvable."""
    cam = well_covered(1, min_ground=10)[0]
    kp = project_keypoints(cam)
    keep = np.flatnonzero(np.isfinite(kp[:, 0]))[:3]
    few = np.full((57, 3), np.nan)
    few[keep] = kp[keep]
    assert calibrate(few).reason is FailReason.TOO_FEW_POINTS
    marks = annotated_markings(cam)
    lines = {m: p for m, p in marks.items() if not m.is_conic}
    r = calibrate(few, lines, config=SolverConfig(distortion="none"))
    assert r, r.reason
    assert len(r.diagnostics["filled_from_lines"]) >= 2
    assert_close(r.camera, cam, 0.01, 0.5, 0.1)


def test_deterministic_with_outliers() -> None:
    rng = np.random.default_rng(3)
    cam = well_covered(1, min_ground=12)[0]
    kp = project_keypoints(cam)
    idx = np.flatnonzero(np.isfinite(kp[:, 0]))[:3]
    kp[idx, :2] = rng.uniform([0, 0], WH, (3, 2))
    a = calibrate(kp)
    b = calibrate(kp)
    assert a and b
    assert np.array_equal(a.camera.rotation, b.camera.rotation) and a.camera.fx == b.camera.fx
    assert_close(a.camera, cam, 0.02, 1.0, 0.2)
    assert not a.inliers[idx].any()


# ----------------------------------------------------------------------------------------- degenerate input
def _assert_failure(r: CalibrationResult, reason: FailReason) -> None:
    assert r.camera is None and not r
    assert r.reason is reason, r.reason
    assert r.confidence == 0.0


def test_too_few_points() -> None:
    kp = project_keypoints(CAMERAS[0])
    idx = np.flatnonzero(np.isfinite(kp[:, 0]))
    kp[idx[3:]] = np.nan
    _assert_failure(calibrate(kp), FailReason.TOO_FEW_POINTS)
    _assert_failure(calibrate(np.full((57, 3), np.nan)), FailReason.TOO_FEW_POINTS)


def test_collinear_points() -> None:
    """Only points on the halfway line (and the centre mark on it)."""
    cam = CAMERAS[0]
    uv, _ = cam.project(SOCCERNET_PITCH.keypoints)
    kp = np.full((57, 3), np.nan)
    line = [Keypoint.T_TOUCH_AND_HALFWAY_LINES_INTERSECTION, Keypoint.B_TOUCH_AND_HALFWAY_LINES_INTERSECTION,
            Keypoint.T_HALFWAY_LINE_AND_CENTER_CIRCLE_INTERSECTION,
            Keypoint.B_HALFWAY_LINE_AND_CENTER_CIRCLE_INTERSECTION, Keypoint.CENTER_MARK]  # fmt: skip
    kp[line, :2] = uv[line]
    kp[line, 2] = 1.0
    _assert_failure(calibrate(kp), FailReason.DEGENERATE_PLANE)


def test_all_points_on_one_goal_plane() -> None:
    cam = CAMERAS[0]
    uv, _ = cam.project(SOCCERNET_PITCH.keypoints)
    goal = [i for i, p in enumerate(SOCCERNET_PITCH.keypoints) if abs(p[0] + 52.5) < 1e-9]
    kp = np.full((57, 3), np.nan)
    kp[goal, :2] = uv[goal]
    kp[goal, 2] = 1.0
    assert len(goal) >= 8
    _assert_failure(calibrate(kp), FailReason.DEGENERATE_PLANE)


def test_nan_and_inf() -> None:
    kp = project_keypoints(well_covered(1)[0])
    bad_conf = kp.copy()
    bad_conf[np.flatnonzero(np.isfinite(kp[:, 0]))[0], 2] = np.nan
    _assert_failure(calibrate(bad_conf), FailReason.INVALID_INPUT)
    inf = kp.copy()
    inf[0, 0] = np.inf
    _assert_failure(calibrate(inf), FailReason.INVALID_INPUT)
    _assert_failure(
        calibrate(kp, {Marking.MIDDLE_LINE: np.array([[0.0, np.inf], [1, 2]])}), FailReason.INVALID_INPUT
    )
    # NaN rows of lines are ignored, NaN keypoints are missing
    partial = kp.copy()
    partial[np.flatnonzero(np.isfinite(kp[:, 0]))[0]] = np.nan
    assert calibrate(partial, {Marking.MIDDLE_LINE: np.array([[np.nan, np.nan]])})


def test_wrong_shapes_raise() -> None:
    with pytest.raises(ValueError, match=r"\(57, 3\)"):
        calibrate(np.zeros((57, 2)))
    with pytest.raises(ValueError, match="shape"):
        calibrate(np.full((57, 3), np.nan), {Marking.MIDDLE_LINE: np.zeros((3, 3))})


def test_duplicate_points() -> None:
    kp = project_keypoints(well_covered(1, min_ground=12)[0])
    same = kp.copy()
    same[np.isfinite(kp[:, 0]), :2] = [400.0, 300.0]
    _assert_failure(calibrate(same), FailReason.TOO_FEW_POINTS)
    # a collapsed fill of some points next to good ones: the duplicates are dropped and the rest calibrates
    idx = np.flatnonzero(np.isfinite(kp[:, 0]))
    collapsed = kp.copy()
    collapsed[idx[:3], :2] = collapsed[idx[3], :2]
    r = calibrate(collapsed)
    assert r, r.reason
    assert set(r.diagnostics["dropped_duplicates"]) == set(idx[:4].tolist())


def test_reflected_point_set() -> None:
    """Top/bottom-swapped labels are a mirror image: refused, or repaired by relabelling."""
    cam = well_covered(1, min_ground=12)[0]
    kp = project_keypoints(cam)
    perm = SOCCERNET_PITCH.keypoint_permutation(1.0, -1.0)
    swapped = np.full_like(kp, np.nan)
    swapped[perm] = kp
    _assert_failure(calibrate(swapped, config=SolverConfig(repair_reflected=False)), FailReason.REFLECTED)
    r = calibrate(swapped)
    assert r, r.reason
    assert r.diagnostics["relabelled"] == "top-bottom"
    assert_close(r.camera, cam, 1e-4, 0.05, 0.01)
    # without the orientation check the mirror image fits only a camera under the pitch, which the limits refuse
    r = calibrate(swapped, config=SolverConfig(check_orientation=False, repair_reflected=False))
    _assert_failure(r, FailReason.CAMERA_BELOW_PITCH)


def _symmetric_error_px(camera: Camera, kp: np.ndarray) -> float:
    """Median error over the visible keypoints, of the camera or of its 180°-rotated labelling (the pitch is
    symmetric: a view of one goal area alone fits both; the SoccerNet metric scores the better one)."""
    vis = np.isfinite(kp[:, 0])
    rot = SOCCERNET_PITCH.keypoint_permutation(-1.0, -1.0)
    world = SOCCERNET_PITCH.keypoints
    return float(min(np.median(camera.reprojection_errors(w[vis], kp[vis, :2])) for w in (world, world[rot])))


def test_both_labels_of_a_symmetric_pair() -> None:
    """A detector unsure which goal it sees fires both labels of a 180°-symmetric pair (goal-area corner left
    and right) at one place, the wrong one even more confidently: every one-sided view of the fixture gets its
    camera (modulo the symmetry) from the left-only or right-only labels; without the split some do not."""
    rng = np.random.default_rng(0)
    rot = SOCCERNET_PITCH.keypoint_permutation(-1.0, -1.0)
    left_half = SOCCERNET_PITCH.keypoints[:, 0] < 0
    on_err, off_err, resolved = [], [], 0
    for cam in broadcast_cameras():
        kp = project_keypoints(cam)
        vis = np.isfinite(kp[:, 0])
        if vis.sum() < 6 or len(set(left_half[vis])) > 1:
            continue  # one-sided views only
        det = kp.copy()
        det[vis, :2] += rng.normal(0.0, 1.0, (int(vis.sum()), 2))
        det[vis, 2] = 0.8
        for i in np.flatnonzero(vis):
            if rng.random() < 0.9 and not vis[rot[i]]:
                det[rot[i], :2] = det[i, :2] + rng.normal(0.0, 2.0, 2)
                det[rot[i], 2] = 0.85
        on = calibrate(det)
        off = calibrate(det, config=SolverConfig(symmetric_conflict_px=0.0))
        assert on.camera is not None, on.reason
        assert on.diagnostics["symmetric_conflicts"]
        resolved += on.diagnostics["kept_labels"] != "both"
        on_err.append(_symmetric_error_px(on.camera, kp))
        off_err.append(np.inf if off.camera is None else _symmetric_error_px(off.camera, kp))
    assert len(on_err) >= 30
    assert max(on_err) < 2.5 and np.median(on_err) < 1.0
    assert resolved >= len(on_err) // 3
    assert max(off_err) > 2.5  # the split is what fixes those


def test_camera_below_pitch() -> None:
    """Points seen from under the ground plane give a camera below the pitch (when not caught as reflected)."""
    cam = well_covered(1, min_ground=12)[0]
    flip = np.diag([1.0, 1.0, -1.0])
    below = Camera(fx=cam.fx, fy=cam.fy, cx=cam.cx, cy=cam.cy, rotation=cam.rotation @ flip,
                   position=flip @ cam.position)  # fmt: skip
    # rotation @ flip has det -1; make it a rotation by flipping the image x axis as well
    below = replace(below, rotation=np.diag([-1.0, 1.0, 1.0]) @ below.rotation)
    kp = np.full((57, 3), np.nan)
    uv, front = below.project(SOCCERNET_PITCH.keypoints[:, :])
    ground = (SOCCERNET_PITCH.keypoints[:, 2] == 0) & front
    kp[ground, :2] = uv[ground]
    kp[ground, 2] = 1.0
    cfg = SolverConfig(check_orientation=False, algorithm="opencv")
    _assert_failure(calibrate(kp, config=cfg), FailReason.CAMERA_BELOW_PITCH)
    _assert_failure(calibrate(kp, config=SolverConfig(repair_reflected=False)), FailReason.REFLECTED)
    # by default the orientation check relabels top/bottom and the points fit a camera above the pitch exactly
    repaired = calibrate(kp)
    assert repaired, repaired.reason
    assert repaired.diagnostics["relabelled"] == "top-bottom"
    assert camera_problem(repaired.camera, SolverConfig()) is None and repaired.camera.position[2] < 0
    assert repaired.rmse < 0.01


@pytest.mark.parametrize(
    ("overrides", "reason"),
    [
        ({"max_focal_px": 100.0}, FailReason.FOCAL_OUT_OF_RANGE),
        ({"max_abs_xy_m": 5.0}, FailReason.OUT_OF_BOUNDS),
        ({"max_height_m": 2.0}, FailReason.OUT_OF_BOUNDS),
        ({"min_height_m": 90.0}, FailReason.CAMERA_BELOW_PITCH),
    ],
)
def test_sanity_limits_are_configurable(overrides: dict, reason: FailReason) -> None:
    kp = project_keypoints(well_covered(1)[0])
    _assert_failure(
        calibrate(kp, config=SolverConfig(algorithm="multiplane").with_overrides(overrides)), reason
    )


def test_rmse_too_high() -> None:
    rng = np.random.default_rng(4)
    kp = project_keypoints(well_covered(1, min_ground=12)[0])
    kp[:, :2] += rng.normal(0, 8.0, (57, 2))
    cfg = SolverConfig(max_rmse_px=1.0, homography_fallback_px=1.0, max_final_rmse_px=1.0)
    _assert_failure(calibrate(kp, config=cfg), FailReason.RMSE_TOO_HIGH)
    assert calibrate(kp)


def test_iterative_voter_skips_identical_levels(monkeypatch: pytest.MonkeyPatch) -> None:
    """With saturated confidences every level has the same point set: the voter runs once, not three times."""
    calls = []
    real = voter_mod.fit_multiplane

    def counting(*args, **kw):  # noqa: ANN002, ANN003
        calls.append(1)
        return real(*args, **kw)

    monkeypatch.setattr(voter_mod, "fit_multiplane", counting)
    rng = np.random.default_rng(5)
    kp = project_keypoints(well_covered(1, min_ground=12)[0])
    kp[:, :2] += rng.normal(0, 8.0, (57, 2))
    failing = SolverConfig(max_rmse_px=1.0, homography_fallback_px=1.0)
    calibrate(kp, config=replace(failing, algorithm="voter"))
    single = len(calls)
    calls.clear()
    calibrate(kp, config=failing)
    assert len(calls) == single > 0
    # lower confidences make the lower levels differ: then they are run
    kp[np.isfinite(kp[:, 0]), 2] = np.linspace(0.25, 1.0, int(np.isfinite(kp[:, 0]).sum()))
    calls.clear()
    calibrate(kp, config=failing)
    assert len(calls) > single


def test_confidence_orders_good_and_bad_frames() -> None:
    rng = np.random.default_rng(6)
    cam = well_covered(1, min_ground=12)[0]
    kp = project_keypoints(cam)
    good = calibrate(kp)
    noisy = kp.copy()
    noisy[:, :2] += rng.normal(0, 4.0, (57, 2))
    bad = calibrate(noisy)
    assert good and bad
    assert 0.0 <= bad.confidence < good.confidence <= 1.0
    assert good.confidence > 0.8


def test_refine_keeps_start_when_it_cannot_improve(monkeypatch: pytest.MonkeyPatch) -> None:
    """A refinement that raises the robust cost is dropped: the camera is the strategy's own."""
    import types

    import scipy.optimize

    rng = np.random.default_rng(7)
    kp = project_keypoints(well_covered(1)[0])
    kp[:, :2] += rng.normal(0, 1.0, (57, 2))
    plain = calibrate(kp, config=SolverConfig(refine=False))

    def worse(fun, x0, **kw):  # noqa: ANN001, ANN003
        return types.SimpleNamespace(
            x=np.asarray(x0) + np.r_[50.0, 0.01, 0.0, 0.0, 1.0, 0.0, 0.0, np.zeros(len(x0) - 7)], nfev=1
        )

    monkeypatch.setattr(scipy.optimize, "least_squares", worse)  # refine_camera imports it where it runs
    r = calibrate(kp)
    assert r and plain
    assert r.diagnostics["refine"]["accepted"] is False
    assert r.diagnostics["refine"]["cost_after"] > r.diagnostics["refine"]["cost_before"]
    assert "refine" not in r.algorithm
    assert r.camera.fx == plain.camera.fx and np.array_equal(r.camera.position, plain.camera.position)


# ----------------------------------------------------------------------------------------- config
def test_config_loading_rejects_unknown_keys(tmp_path: Path) -> None:
    good = tmp_path / "good.yaml"
    good.write_text("max_rmse_px: 30\nconf_threshs: [0.6, 0.3]\ndistortion: k1k2\n")
    cfg = load_solver_config(good)
    assert cfg.max_rmse_px == 30 and cfg.conf_threshs == (0.6, 0.3) and cfg.distortion == "k1k2"
    bad = tmp_path / "bad.json"
    bad.write_text('{"max_rmse": 30}')
    with pytest.raises(ValueError, match="max_rmse"):
        load_solver_config(bad)
    with pytest.raises(ValueError, match="algorithm"):
        SolverConfig(algorithm="magic")
    with pytest.raises(AttributeError):
        SolverConfig().max_rmse_px = 3.0  # type: ignore[misc]


def test_paper_defaults() -> None:
    cfg = SolverConfig()
    assert cfg.algorithm == "iterative_voter"
    assert cfg.conf_threshs == (0.5, 0.35, 0.2)
    assert (cfg.max_rmse_px, cfg.prefer_all_px, cfg.min_points_per_plane) == (55.0, 5.0, 6)
    assert (cfg.min_focal_px, cfg.max_focal_px, cfg.max_abs_xy_m, cfg.max_height_m) == (
        10.0,
        20000.0,
        250.0,
        100.0,
    )


def test_multiplane_passes_each_plane_once(monkeypatch: pytest.MonkeyPatch) -> None:
    """The reference passes the ground view ~50 times; here each plane is one view, goal planes included."""
    import cv2

    from pitchcal.calibrate import planar

    seen: list[int] = []
    real = cv2.calibrateCamera

    def recording(obj, img, *args, **kw):  # noqa: ANN001, ANN002, ANN003
        seen.append(len(obj))
        return real(obj, img, *args, **kw)

    monkeypatch.setattr(planar.cv2, "calibrateCamera", recording)
    cam = next(c for c in CAMERAS if np.isfinite(project_keypoints(c)[[0, 1, 24, 25], 0]).sum() >= 2)
    kp = project_keypoints(cam)
    r = calibrate(kp, config=SolverConfig(algorithm="multiplane", refine=False, min_points_per_plane=4))
    assert r
    goal_views = sum(
        np.isfinite(
            kp[
                [
                    i
                    for i, p in enumerate(SOCCERNET_PITCH.keypoints)
                    if abs(abs(p[0]) - 52.5) < 1e-9 and p[0] * s > 0
                ],
                0,
            ]
        ).sum()
        >= 4
        for s in (-1, 1)
    )
    assert seen == [1 + goal_views] and goal_views >= 1


def test_camera_ransac_finds_the_camera_among_outliers() -> None:
    """The last rescue: 40% of all points (goal-plane points included) moved anywhere -> the true camera."""
    from pitchcal.calibrate._points import PointSet
    from pitchcal.calibrate.planar import fit_camera_ransac

    rng = np.random.default_rng(3)
    cfg = SolverConfig()
    for cam in well_covered(6, min_ground=10):
        kp = project_keypoints(cam)
        idx = np.flatnonzero(np.isfinite(kp[:, 0]))
        bad = rng.choice(idx, int(0.4 * len(idx)), replace=False)
        kp[bad, :2] = rng.uniform([0, 0], WH, (len(bad), 2))
        fit = fit_camera_ransac(PointSet.from_keypoints(kp), WH, cfg)
        assert not isinstance(fit, FailReason), fit
        assert not fit.used[bad].any() or fit.used[bad].sum() <= 1  # a moved point may land near its spot
        assert fit.used.sum() >= len(idx) - len(bad) - 1
        assert_close(fit.camera, cam, 1e-3, 0.1, 0.05)


def test_camera_ransac_reports_too_few_ground_points() -> None:
    from pitchcal.calibrate._points import PointSet
    from pitchcal.calibrate.planar import fit_camera_ransac

    kp = project_keypoints(well_covered(1)[0])
    ground = np.flatnonzero(np.isfinite(kp[:, 0]) & (SOCCERNET_PITCH.keypoints[:, 2] == 0))
    kp[ground[3:]] = np.nan
    assert fit_camera_ransac(PointSet.from_keypoints(kp), WH, SolverConfig()) is FailReason.TOO_FEW_POINTS


def test_annotation_keypoints_never_look_symmetric() -> None:
    """Keypoints derived from real annotations carry one label per place: the symmetric split never runs."""
    from pitchcal.annotations import load_annotation
    from pitchcal.calibrate._points import PointSet
    from pitchcal.calibrate.core import _symmetric_conflicts
    from pitchcal.evaluate.oracle import oracle_input

    files = sorted((Path(__file__).parent / "data" / "annotations").glob("*.json"))
    assert len(files) >= 8
    for f in files:
        kp = oracle_input(f.stem, load_annotation(f), WH, False).keypoints
        assert _symmetric_conflicts(PointSet.from_keypoints(kp), SolverConfig()) == [], f.name


def test_solver_overrides_are_type_checked() -> None:
    """Strings from a config file or a CLI are not numbers or bools (``"no"`` was truthy: refinement stayed on)."""
    with pytest.raises(ValueError, match="max_rmse_px: expected a number"):
        SolverConfig().with_overrides({"max_rmse_px": "55"})
    with pytest.raises(ValueError, match="refine: expected true/false"):
        SolverConfig().with_overrides({"refine": "no"})
    with pytest.raises(ValueError, match="unknown key"):
        SolverConfig().with_overrides({"no_such_field": 1})
    cfg = SolverConfig().with_overrides({"max_rmse_px": 55, "refine": False, "conf_threshs": [0.5, 0.3]})
    assert cfg.max_rmse_px == 55.0 and isinstance(cfg.max_rmse_px, float)
    assert cfg.refine is False and cfg.conf_threshs == (0.5, 0.3)


def _judge_towards(sign: float, asked: list[Camera]):  # type: ignore[no-untyped-def]
    """A judge preferring cameras on one side of the pitch (the sign of y), noting what it was asked."""

    def judge(c: Camera) -> float:
        asked.append(c)
        return float(np.sign(c.position[1]) == sign)

    return judge


def test_judge_picks_among_symmetric_candidates() -> None:
    """A one-sided view whose detector fired both labels of its pairs: the left-only and right-only cameras
    (the view and its 180° rotation) explain the keypoints equally well; a judge (in the Calibrator: the image)
    decides between them, each way; without conflicts the judge is never asked."""
    rng = np.random.default_rng(1)
    rot = SOCCERNET_PITCH.keypoint_permutation(-1.0, -1.0)
    left_half = SOCCERNET_PITCH.keypoints[:, 0] < 0
    checked = 0
    for cam in broadcast_cameras():
        kp = project_keypoints(cam)
        vis = np.isfinite(kp[:, 0])
        if vis.sum() < 8 or len(set(left_half[vis])) > 1:
            continue
        det = kp.copy()
        det[vis, :2] += rng.normal(0.0, 0.5, (int(vis.sum()), 2))
        det[vis, 2] = 0.8
        for i in np.flatnonzero(vis):
            det[rot[i], :2] = det[i, :2] + rng.normal(0.0, 1.0, 2)
            det[rot[i], 2] = 0.8
        asked: list[Camera] = []
        picked = [calibrate(det, judge=_judge_towards(s, asked)) for s in (1.0, -1.0)]
        for s, r in zip((1.0, -1.0), picked, strict=True):
            assert r.camera is not None, r.reason
            assert np.sign(r.camera.position[1]) == s
            assert _symmetric_error_px(r.camera, kp) < 1.5
        assert all(r.diagnostics["symmetric_conflicts"] for r in picked)
        asked.clear()
        plain = calibrate(kp, judge=_judge_towards(1.0, asked))
        assert plain.camera is not None and not asked
        checked += 1
        if checked == 5:
            break
    assert checked == 5
