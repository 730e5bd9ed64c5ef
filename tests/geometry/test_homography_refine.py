"""The one homography refinement: points, lines and conics in one residual vector, and the settings built on it."""

from __future__ import annotations

import numpy as np

from pitchcal.geometry.conics import FitFailure, circle_conic, sampson_distances
from pitchcal.geometry.homography import apply
from pitchcal.geometry.homography_refine import (
    HomographyRefinement,
    RefinementTerms,
    curve_residuals,
    fit_annotation_homography,
    fit_projected_circle,
    line_through,
    refine_homography,
    refine_points,
)

H = np.array([[12.0, 2.0, 480.0], [0.5, 6.0, 300.0], [0.001, 0.01, 1.0]])
H0 = H + np.array([[0.1, 0.0, 2.0], [0.0, 0.05, -1.0], [0.0, 0.0, 0.0]])
WORLD = np.array([[-10.0, -10.0], [10.0, -10.0], [10.0, 10.0], [-10.0, 10.0], [0.0, 12.0]])
IMAGE = apply(H, WORLD)[0]


def evidence() -> tuple[list, list]:
    """Four plane lines and one circle with exact image points under ``H``."""
    lines = []
    ends = (([-20.0, -5.0], [20.0, -5.0]), ([8.0, -20.0], [8.0, 20.0]), ([-20.0, 15.0], [20.0, 15.0]),
            ([-15.0, -20.0], [-15.0, 20.0]))  # fmt: skip
    for a, b in ends:
        t = np.linspace(0.1, 0.9, 6)[:, None]
        on = np.array(a) + t * (np.array(b) - np.array(a))
        lines.append((line_through(np.array(a), np.array(b)), apply(H, on)[0]))
    t = np.linspace(0.3, 2.0, 8)
    arc = apply(H, np.column_stack([3 + 9.15 * np.cos(t), 4 + 9.15 * np.sin(t)]))[0]
    return lines, [(circle_conic(np.array([3.0, 4.0]), 9.15), arc)]


def test_points_lines_and_conics_recover_the_homography_and_report_each_term() -> None:
    lines, conics = evidence()
    for points in ((WORLD, IMAGE), None):  # with the points, and from the lines and the arc alone
        fit = refine_homography(H0, points, lines, conics, loss="soft_l1", f_scale=2.0, x_scale="jac")
        assert isinstance(fit, HomographyRefinement) and fit.finite
        grid = np.array([[x, y] for x in (-30.0, 0.0, 30.0) for y in (-20.0, 0.0, 20.0)])
        np.testing.assert_allclose(apply(fit.h, grid)[0], apply(H, grid)[0], atol=1.0)  # px, from up to 6 px off
        n = 0 if points is None else len(WORLD)
        assert fit.point_residuals.shape == (n, 2) and fit.curve_residuals.shape == (4 * 6 + 8,)
        assert fit.line_residuals.shape == (4 * 6,) and fit.conic_residuals.shape == (8,)
        assert fit.jac.shape == (2 * n + 32, 8) and np.abs(fit.residuals).max() < 0.1


def test_curve_residuals_vanish_on_the_true_homography_and_are_inf_when_singular() -> None:
    lines, conics = evidence()
    assert np.abs(curve_residuals(H, lines, conics)).max() < 1e-8
    assert curve_residuals(H0, lines, conics).min() > 0
    assert np.all(np.isinf(curve_residuals(np.zeros((3, 3)), lines, conics)))


def test_a_singular_member_of_a_batch_leaves_the_others_alone() -> None:
    lines, conics = evidence()
    for normalise in (False, True):
        terms = RefinementTerms((WORLD, IMAGE), lines, conics, normalise_conics=normalise)
        one = terms.residuals(H0[None])
        both = terms.residuals(np.stack([H0, np.zeros((3, 3))]))
        np.testing.assert_array_equal(both[0], one[0])
        assert np.all(both[1, 2 * len(WORLD) :] == 1e3)


def test_the_two_sampson_arithmetics_agree_to_rounding() -> None:
    lines, conics = evidence()
    c = np.linalg.inv(H).T @ conics[0][0] @ np.linalg.inv(H)
    p = conics[0][1] + [[1.5, -0.5]]
    np.testing.assert_allclose(sampson_distances(c, p, "matmul"), sampson_distances(c, p), rtol=1e-9)


def test_point_refinement_is_levenberg_marquardt_and_falls_back_to_the_start() -> None:
    noisy = IMAGE + np.random.default_rng(0).normal(0, 0.3, IMAGE.shape)
    h = refine_points(H0, WORLD, noisy)
    fit = refine_homography(H0, (WORLD, noisy), method="lm", max_nfev=200)
    assert isinstance(fit, HomographyRefinement)
    np.testing.assert_array_equal(h, fit.h / np.linalg.norm(fit.h))
    assert np.abs(np.linalg.norm(apply(h, WORLD)[0] - noisy, axis=1)).mean() < 0.5
    assert isinstance(refine_homography(H0, (WORLD[:3], IMAGE[:3]), method="lm"), FitFailure)  # 6 < 8 residuals
    assert refine_points(H0, WORLD[:3], IMAGE[:3]) is H0


def test_annotation_fit_has_a_covariance_that_grows_away_from_the_evidence() -> None:
    lines, conics = evidence()
    ah = fit_annotation_homography(H0, WORLD, IMAGE, lines, conics)
    assert ah is not None and ah.point_mean < 0.1 and ah.curve_mean < 0.1 and ah.sigma == 1.0
    std = ah.std(np.array([[0.0, 0.0], [40.0, 0.0], [80.0, 0.0]]))
    assert std[0] < std[1] < std[2]


def test_projected_circle_fit_recovers_the_homography() -> None:
    t = np.linspace(0.3, 2.0, 8)
    arc, _ = apply(H, np.column_stack([3 + 9.15 * np.cos(t), 4 + 9.15 * np.sin(t)]))
    fit = fit_projected_circle(H0, WORLD, IMAGE, np.array([3.0, 4.0]), 9.15, arc)
    assert not isinstance(fit, FitFailure)
    assert fit.arc_rms < 0.05 and fit.point_rms < 0.1
