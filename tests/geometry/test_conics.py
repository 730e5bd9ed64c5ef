"""Halir-Flusser ellipses, conic-line intersections, tangents: exact on known geometry, reasons on bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pitchcal.geometry.conics import (
    EllipseFit,
    FitFailure,
    circle_conic,
    fit_ellipse,
    image_conic,
    intersect_conic_line,
    sampson_distances,
    tangent_points,
)
from pitchcal.geometry.homography import apply


def ellipse(cx: float, cy: float, a: float, b: float, theta: float, t: np.ndarray) -> np.ndarray:
    x, y = a * np.cos(t), b * np.sin(t)
    c, s = math.cos(theta), math.sin(theta)
    return np.column_stack([cx + c * x - s * y, cy + s * x + c * y])


@pytest.mark.parametrize(
    ("cx", "cy", "a", "b", "theta", "t0", "t1"),
    [
        (480, 270, 300, 80, 0.1, 0, 2 * math.pi),  # full centre circle seen at an angle
        (200, 400, 150, 40, -0.3, 0.2, 1.6),  # a partial arc (a quarter)
        (5000, -3000, 60, 20, 1.0, 0, 1.0),  # far from the origin: needs the normalisation
    ],
)
def test_fit_is_exact_on_noise_free_arcs(cx, cy, a, b, theta, t0, t1) -> None:
    pts = ellipse(cx, cy, a, b, theta, np.linspace(t0, t1, 9)[np.random.default_rng(0).permutation(9)])
    fit = fit_ellipse(pts)
    assert isinstance(fit, EllipseFit), fit
    np.testing.assert_allclose(fit.centre, [cx, cy], atol=1e-5 * max(abs(cx), abs(cy), 1))
    np.testing.assert_allclose(fit.axes, [a, b], rtol=1e-6)
    assert fit.rms < 1e-6
    assert fit.contains(np.array([cx, cy]))
    assert np.max(sampson_distances(fit.conic, pts)) < 1e-6


def test_fit_failures_have_reasons() -> None:
    f = fit_ellipse(np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0], [4.0, 4.0], [5.0, 5.0]]))
    assert isinstance(f, FitFailure) and "collinear" in f.reason and not f
    f = fit_ellipse(np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0], [1.0, -1.0]]))
    assert isinstance(f, FitFailure) and "4 distinct points" in f.reason
    f = fit_ellipse(np.array([[1.0, 2.0]] * 6))
    assert isinstance(f, FitFailure)
    t = np.linspace(-1.5, 1.5, 8)
    hyperbola = np.column_stack([np.cosh(t) * 50, np.sinh(t) * 50])
    f = fit_ellipse(hyperbola)
    # the fit is ellipse-specific: hyperbola points get the best ellipse, whose residual shows it does not fit
    assert isinstance(f, EllipseFit) and f.rms > 1.0


def test_conic_line_intersections_are_analytic_and_checked() -> None:
    c = circle_conic(np.array([0.0, 0.0]), 1.0)
    r = intersect_conic_line(c, np.array([0.0, 1.0, 0.0]))  # y = 0
    assert not isinstance(r, str)
    np.testing.assert_allclose(sorted(r.points[:, 0]), [-1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(r.crossing, [1.0, 1.0], atol=1e-12)
    r = intersect_conic_line(c, np.array([1.0, 0.0, -0.5]))  # vertical x = 0.5
    assert not isinstance(r, str)
    np.testing.assert_allclose(np.sort(r.points[:, 1]), [-math.sqrt(0.75), math.sqrt(0.75)], atol=1e-12)
    assert "complex" in str(intersect_conic_line(c, np.array([0.0, 1.0, -2.0])))  # y = 2 misses
    big = circle_conic(np.array([0.0, 0.0]), 100.0)
    assert "tangent" in str(intersect_conic_line(big, np.array([0.0, 1.0, -99.99999])))


def test_tangent_points_via_the_polar() -> None:
    c = circle_conic(np.array([0.0, 0.0]), 1.0)
    tp = tangent_points(c, np.array([2.0, 0.0]))
    assert not isinstance(tp, str)
    np.testing.assert_allclose(tp[np.argsort(tp[:, 1])], [[0.5, -math.sqrt(3) / 2], [0.5, math.sqrt(3) / 2]])
    assert "inside" in str(tangent_points(c, np.array([0.2, 0.1])))


def test_tangency_survives_a_homography() -> None:
    h = np.array([[12.0, 2.0, 480.0], [0.5, 6.0, 300.0], [0.001, 0.01, 1.0]])
    wc = circle_conic(np.array([3.0, 4.0]), 9.15)
    ic = image_conic(h, wc)
    assert ic is not None
    ext_world = np.array([[3.0, -30.0]])
    ext_img, _ = apply(h, ext_world)
    tp = tangent_points(ic, ext_img[0])
    assert not isinstance(tp, str)
    # the world tangent points, mapped
    d = ext_world[0] - [3.0, 4.0]
    base, half = math.atan2(d[1], d[0]), math.acos(9.15 / np.linalg.norm(d))
    wt = np.array(
        [[3 + 9.15 * math.cos(base + s * half), 4 + 9.15 * math.sin(base + s * half)] for s in (-1, 1)]
    )
    it, _ = apply(h, wt)
    dist = np.linalg.norm(tp[:, None] - it[None], axis=-1)
    assert dist.min(axis=1).max() < 1e-6
