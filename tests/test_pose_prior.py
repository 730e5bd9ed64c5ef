"""The pose-prior rescue: a camera from few keypoints and the positions real broadcast cameras stand at."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from factories import broadcast_cameras
from pitchcal.annotations import load_annotation
from pitchcal.calibrate import FailReason, SolverConfig, calibrate
from pitchcal.calibrate._points import PointSet
from pitchcal.calibrate.pose_prior import _pair_angles, fit_camera_pose_prior, prior_positions
from pitchcal.camera import Camera
from pitchcal.evaluate import evaluate_camera
from pitchcal.evaluate.oracle import Perturbation, oracle_input, perturb
from pitchcal.pitch import SOCCERNET_PITCH, Keypoint, Plane
from test_calibrate import project_keypoints

WH = (960, 540)
CFG = SolverConfig()


def shifted_cameras(metres: float, seed: int = 0) -> list[Camera]:
    """The fixture's real cameras moved ``metres`` in a random direction: off the table's exact positions."""
    rng = np.random.default_rng(seed)
    out = []
    for cam in broadcast_cameras():
        off = rng.normal(size=3)
        out.append(dataclasses.replace(cam, position=cam.position + metres * off / np.linalg.norm(off)))
    return out


def few_points(kp: np.ndarray, idx: np.ndarray) -> np.ndarray:
    few = np.full((57, 3), np.nan)
    few[idx] = kp[idx]
    return few


def test_prior_positions_are_real_and_mirrored() -> None:
    pos = prior_positions()
    assert len(pos) > 500
    assert np.all(pos[:, 2] < 0)  # above the pitch (z points down)
    # mirrored: every position has a partner near (-x, y, z)
    mirrored = pos * np.array([-1.0, 1.0, 1.0])
    d = np.linalg.norm(pos[:, None] - mirrored[None], axis=2).min(axis=1)
    assert np.percentile(d, 95) < 3.0


@pytest.mark.parametrize(("n", "min_found", "max_median_px"), [(4, 0.8, 3.0), (6, 0.95, 1.5)])
def test_recovers_cameras_away_from_the_table(n: int, min_found: float, max_median_px: float) -> None:
    """n random visible keypoints of cameras 5 m off any table position: the camera explains every visible
    keypoint (not just the n given) to a few pixels."""
    rng = np.random.default_rng(n)
    errors, tried = [], 0
    for cam in shifted_cameras(5.0):
        kp = project_keypoints(cam)
        vis = np.flatnonzero(np.isfinite(kp[:, 0]))
        if len(vis) < n:
            continue
        tried += 1
        fit = fit_camera_pose_prior(PointSet.from_keypoints(few_points(kp, rng.choice(vis, n, False))), WH, CFG)
        if isinstance(fit, FailReason):
            continue
        assert fit.name == "pose-prior"
        e = fit.camera.reprojection_errors(SOCCERNET_PITCH.keypoints[vis], kp[vis, :2])
        errors.append(float(np.median(e)))
    assert tried >= 40
    assert len(errors) >= min_found * tried
    assert np.median(errors) < max_median_px


def test_calibrate_falls_back_to_it_when_ground_points_are_too_few() -> None:
    """Three ground points and the two crossbar junctions of a goal: no planar view, no homography."""
    for cam in broadcast_cameras():
        kp = project_keypoints(cam)
        vis = set(np.flatnonzero(np.isfinite(kp[:, 0])))
        ground = [i for i in sorted(vis) if SOCCERNET_PITCH.keypoints[i, 2] == 0 and i not in (0, 1, 24, 25)]
        bar = [i for i in (0, 1) if i in vis] or [i for i in (24, 25) if i in vis]
        if len(bar) == 2 and len(ground) >= 3:
            break
    else:
        pytest.skip("no fixture camera sees a crossbar and three ground points")
    idx = np.array(bar + ground[:3])
    few = few_points(kp, idx)
    off = dataclasses.replace(CFG, pose_prior_min_points=0)
    assert calibrate(few, config=off).reason is FailReason.DEGENERATE_PLANE
    r = calibrate(few)
    assert r, r.reason
    assert r.algorithm.startswith("pose-prior")
    assert r.camera.reprojection_errors(SOCCERNET_PITCH.keypoints[idx], kp[idx, :2]).max() < 1.0
    assert r.confidence < calibrate(kp).confidence


def test_an_outlier_is_left_out() -> None:
    rng = np.random.default_rng(7)
    cam = shifted_cameras(3.0, seed=1)[2]
    kp = project_keypoints(cam)
    vis = np.flatnonzero(np.isfinite(kp[:, 0]))
    idx = rng.choice(vis, 7, replace=False)
    few = few_points(kp, idx)
    few[idx[0], :2] += (180.0, -120.0)
    fit = fit_camera_pose_prior(PointSet.from_keypoints(few), WH, CFG)
    assert not isinstance(fit, FailReason)
    assert not fit.used[idx[0]] and fit.used[idx[1:]].all()
    assert np.median(fit.camera.reprojection_errors(SOCCERNET_PITCH.keypoints[vis], kp[vis, :2])) < 2.0


def test_refuses_degenerate_sets() -> None:
    cam = broadcast_cameras(1)[0]
    uv, _ = cam.project(SOCCERNET_PITCH.keypoints)
    kp = np.column_stack([uv, np.ones(57)])
    line = [Keypoint.T_TOUCH_AND_HALFWAY_LINES_INTERSECTION, Keypoint.B_TOUCH_AND_HALFWAY_LINES_INTERSECTION,
            Keypoint.T_HALFWAY_LINE_AND_CENTER_CIRCLE_INTERSECTION, Keypoint.CENTER_MARK]  # fmt: skip
    assert fit_camera_pose_prior(PointSet.from_keypoints(few_points(kp, np.array(line))), WH, CFG) is (
        FailReason.DEGENERATE_PLANE
    )
    goal = PointSet.from_keypoints(kp).on_plane(Plane.GOAL_LEFT)
    assert goal.count >= 6
    assert fit_camera_pose_prior(goal, WH, CFG) is FailReason.DEGENERATE_PLANE
    three = np.flatnonzero(np.isfinite(project_keypoints(cam)[:, 0]))[:3]
    assert fit_camera_pose_prior(PointSet.from_keypoints(few_points(kp, three)), WH, CFG) is (
        FailReason.TOO_FEW_POINTS
    )


FIXTURE = Path(__file__).parent / "data" / "annotations"
DETECTOR_NOISE = Perturbation(noise_px=2.0, dropout=0.2, outliers=0.05, seed=0)


@pytest.mark.parametrize("frame_id", ["01357", "02089"])
def test_recheck_rescues_few_noisy_points(frame_id: str) -> None:
    """Real sn22 frames under the issue's detector simulation (the CLI's draws, seed 0): 01357 keeps 6
    keypoints, one of them moved, and the voter's camera is pulled by it (9.9 px RMS); 02089 keeps 7 noisy ones
    and the voter's camera explains one. The recheck's pose-prior camera fits them and the annotation."""
    ann = load_annotation(FIXTURE / f"{frame_id}.json")
    clean = oracle_input(frame_id, ann, WH, False).keypoints
    kp, _ = perturb(clean, {}, WH, DETECTOR_NOISE, DETECTOR_NOISE.rng(frame_id))
    rechecked = calibrate(kp, image_size=WH)
    voter = calibrate(kp, image_size=WH, config=SolverConfig(recheck_max_points=0))
    assert "rechecked_from" in rechecked.diagnostics
    assert rechecked.algorithm.startswith("pose-prior")
    assert rechecked.camera is not None and voter.camera is not None
    acc = evaluate_camera(rechecked.camera, ann, WH, (5.0,)).accuracy[0]
    acc_voter = evaluate_camera(voter.camera, ann, WH, (5.0,)).accuracy[0]
    assert acc >= 0.5 > acc_voter
    assert rechecked.rmse < 3.0 < voter.rmse


def test_recheck_leaves_good_few_point_cameras_alone() -> None:
    """Exact keypoints of real cameras, at most 12 of them: nothing to recheck, no time spent on it."""
    rng = np.random.default_rng(3)
    for cam in broadcast_cameras()[:10]:
        kp = project_keypoints(cam)
        vis = np.flatnonzero(np.isfinite(kp[:, 0]))
        if len(vis) < 6:
            continue
        res = calibrate(few_points(kp, rng.choice(vis, min(len(vis), 8), False)), image_size=WH)
        assert res.camera is not None
        assert "recheck" not in res.timings and "rechecked_from" not in res.diagnostics


def test_pair_angles_are_those_of_the_summed_dot_products_bit_for_bit() -> None:
    """The grid search's ray angles, summed coordinate by coordinate, equal NumPy's sum over the coordinates
    (the search's ranking of table positions must not move with it), from every table position to real points."""
    world = SOCCERNET_PITCH.keypoints[[0, 3, 9, 14, 20, 27, 31, 40, 44, 52]]
    rays = world[None] - prior_positions()[:, None]
    dirs = rays / np.linalg.norm(rays, axis=2, keepdims=True)
    i, j = np.triu_indices(len(world), 1)
    expected = np.arccos(np.clip(np.sum(dirs[:, i] * dirs[:, j], axis=2), -1.0, 1.0))
    got = _pair_angles(dirs, i, j)
    assert got.shape == (len(dirs), len(i))
    assert np.array_equal(got, expected)
    assert 0 < got.min() and got.max() < np.pi
