"""Trusted homographies: exact DLT, seeded RANSAC, and every trust check failing for its reason."""

from __future__ import annotations

import numpy as np
import pytest

from factories import broadcast_cameras
from pitchcal.geometry.homography import (
    apply,
    dlt,
    dlt_points_lines,
    dlt_samples,
    fit_trusted_homography,
    orientation_sign,
    orientation_signs,
    ransac_homography,
    triangle_orientation_vote,
)
from pitchcal.geometry.homography_refine import prediction_std
from pitchcal.geometry.ransac import minimal_samples
from pitchcal.pitch import SOCCERNET_PITCH

CAM = broadcast_cameras(1)[0]
H_TRUE = CAM.homography()
GROUND = SOCCERNET_PITCH.keypoints[[4, 5, 8, 9, 16, 17, 20, 21, 14, 15, 12, 13], :2]


def visible_ground(n: int = 12) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-30, 30, 200), rng.uniform(-30, 30, 200)])
    img, w = apply(H_TRUE, pts)
    ok = (w > 0) & (img[:, 0] > 0) & (img[:, 0] < 960) & (img[:, 1] > 0) & (img[:, 1] < 540)
    return pts[ok][:n], img[ok][:n]


def test_dlt_is_exact() -> None:
    src, dst = visible_ground()
    res = dlt(src, dst)
    assert res is not None
    h, gap = res
    m, _ = apply(h, src)
    np.testing.assert_allclose(m, dst, atol=1e-6)
    assert gap > 1e-4
    assert dlt(src[:3], dst[:3]) is None


def test_real_camera_orientation_is_positive_and_mirror_is_negative() -> None:
    src, _ = visible_ground()
    assert np.all(orientation_signs(H_TRUE, src) > 0)
    mirror = H_TRUE @ np.diag([1.0, -1.0, 1.0])
    assert np.all(orientation_signs(mirror, src * [1, -1]) < 0)
    _, dst = visible_ground()
    agree, disagree = triangle_orientation_vote(src, dst)
    assert agree > 10 and disagree == 0
    agree, disagree = triangle_orientation_vote(src * [1, -1], dst)
    assert agree == 0 and disagree > 10


def test_ransac_rejects_outliers_deterministically() -> None:
    src, dst = visible_ground(12)
    bad = dst.copy()
    bad[[2, 7]] += [[40.0, -25.0], [-30.0, 60.0]]
    r1 = ransac_homography(src, bad, threshold=3.0)
    r2 = ransac_homography(src, bad, threshold=3.0)
    assert r1 is not None and r2 is not None
    np.testing.assert_array_equal(r1[1], r2[1])
    assert r1[1].sum() == 10 and not r1[1][2] and not r1[1][7]
    m, _ = apply(r1[0], src)
    np.testing.assert_allclose(m[r1[1]], dst[r1[1]], atol=1e-5)


def test_trusted_on_good_data() -> None:
    src, dst = visible_ground(8)
    noisy = dst + np.random.default_rng(3).normal(0, 0.7, dst.shape)
    fit = fit_trusted_homography(src, noisy)
    assert fit is not None and fit.trusted, fit.reasons
    assert fit.mean_residual < 1.5


def test_each_check_fails_for_its_reason() -> None:
    src, dst = visible_ground(8)
    # all but one point on a line: does not determine a homography
    line_src = np.column_stack([np.linspace(-20, 20, 7), np.full(7, 3.0)])
    line_src = np.vstack([line_src, [[0.0, 15.0]]])
    line_dst, _ = apply(H_TRUE, line_src)
    assert fit_trusted_homography(line_src, line_dst) is None  # no homography is made at all
    # reflected labelling: world y mirrored
    fit = fit_trusted_homography(src * [1, -1], dst)
    assert fit is not None and not fit.trusted and any("reflected" in r for r in fit.reasons)
    # too few inliers
    fit = fit_trusted_homography(src[:4], dst[:4])
    assert fit is not None and not fit.trusted and any("inliers" in r for r in fit.reasons)
    # high residual
    noisy = dst + np.random.default_rng(0).normal(0, 6.0, dst.shape)
    fit = fit_trusted_homography(src, noisy, threshold=40.0)
    assert fit is not None and not fit.trusted and any("residual" in r for r in fit.reasons)
    assert fit_trusted_homography(src[:3], dst[:3]) is None


def test_prediction_uncertainty_grows_with_extrapolation() -> None:
    src = np.array([[-52.5, -9.16], [-47.0, -9.16], [-47.0, 9.16], [-52.5, 9.16], [-52.5, 3.66]])
    dst, _ = apply(H_TRUE, src)
    dst = dst + np.random.default_rng(0).normal(0, 0.5, dst.shape)
    d = dlt(src, dst)
    assert d is not None
    std = prediction_std(d[0], src, dst, np.array([[-50.0, 0.0], [-36.0, 0.0], [-20.0, 0.0]]))
    assert std[0] < std[1] < std[2]


def test_points_and_lines_recover_a_known_homography() -> None:
    src, dst = visible_ground(12)
    world_lines = np.array([[1.0, 0.0, -10.0], [0.0, 1.0, 5.0], [1.0, 1.0, -3.0], [1.0, -2.0, 7.0]])
    image_lines = world_lines @ np.linalg.inv(H_TRUE)  # lines map by H^-T
    for pts in (slice(0, 0), slice(0, 1), slice(0, 2), slice(0, 12)):  # 0, 1, 2 or 12 points beside the lines
        res = dlt_points_lines(src[pts], dst[pts], world_lines, image_lines)
        assert res is not None
        h, gap = res
        assert gap > 1e-6
        np.testing.assert_allclose(h / h[2, 2], H_TRUE / H_TRUE[2, 2], rtol=1e-7, atol=1e-9)
    assert dlt_points_lines(src[:1], dst[:1], world_lines[:2], image_lines[:2]) is None  # 6 equations < 8


def test_dlt_rejects_degenerate_points_by_gap() -> None:
    src = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0], [0.0, 1.0]])  # four collinear
    dst, _ = apply(H_TRUE, src)
    res = dlt(src, dst)
    assert res is not None and res[1] < 1e-10
    assert dlt(src, dst, min_gap=1e-10) is None


@pytest.mark.parametrize("spread", ["mean", "rms"])
def test_dlt_of_many_samples_equals_one_dlt_per_sample_bit_for_bit(spread: str) -> None:
    """The camera rescue's batched DLT gives what ``dlt`` gives on each sample: the same bits where it finds a
    homography (noisy points, the true one's neighbourhood), no homography where ``dlt`` finds none (a sample
    with three collinear points, below ``min_gap``; a sample with a NaN point)."""
    src, dst = visible_ground()
    dst = dst + np.random.default_rng(4).normal(0, 2.0, dst.shape)
    src = np.vstack([src, [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]], [[np.nan, 1.0]]])
    dst = np.vstack([dst, apply(H_TRUE, src[-4:-1])[0], [[5.0, 5.0]]])
    samples = minimal_samples(len(src), 4, 400, 7)
    hs, found = dlt_samples(src, dst, samples, min_gap=1e-6, spread=spread)  # type: ignore[arg-type]
    for h, ok, pick in zip(hs, found, samples, strict=True):
        one = dlt(src[pick], dst[pick], min_gap=1e-6, spread=spread)  # type: ignore[arg-type]
        assert ok == (one is not None)
        if one is not None:
            assert np.array_equal(h, one[0])
        else:
            assert np.all(np.isnan(h))
    assert 0 < found.sum() < len(samples)  # both kinds of sample were drawn
    degenerate = [i for i, p in enumerate(samples) if {len(src) - 4, len(src) - 3, len(src) - 2} <= set(p)]
    assert degenerate and not found[degenerate].any()


def test_orientation_sign_of_a_set() -> None:
    src, _ = visible_ground()
    assert orientation_sign(H_TRUE, src) == 1.0
    assert orientation_sign(H_TRUE @ np.diag([1.0, -1.0, 1.0]), src * [1, -1]) == -1.0
    assert orientation_sign(-H_TRUE, src) == 1.0  # a homography's sign is not its orientation


def test_solver_ransac_takes_all_points_when_they_all_fit() -> None:
    src, dst = visible_ground(12)
    fit = ransac_homography(src, dst, 1.0, 200, 0, solver=True)
    assert fit is not None and fit[1].all()
    np.testing.assert_allclose(apply(fit[0], src)[0], dst, atol=1e-6)
    bad = dst.copy()
    bad[4] += [80.0, 0.0]
    one = ransac_homography(src, bad, 3.0, 50, 7, solver=True)
    two = ransac_homography(src, bad, 3.0, 50, 7, solver=True)
    assert one is not None and two is not None
    np.testing.assert_array_equal(one[0], two[0])
    assert one[1].sum() == 11 and not one[1][4]
