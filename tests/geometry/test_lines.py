"""Homogeneous total-least-squares lines: exact fits in every orientation, intersections, the two-step scheme."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pitchcal.geometry.lines import (
    fit_line,
    intersect,
    intersection_angle,
    refined_intersection,
    segment_extremities,
    signed_distance,
    unique_points,
)


@pytest.mark.parametrize("angle_deg", [0.0, 30.0, 89.999, 90.0, 135.0])
def test_fit_is_exact_in_every_orientation(angle_deg: float) -> None:
    a = math.radians(angle_deg)
    d = np.array([math.cos(a), math.sin(a)])
    pts = np.array([100.0, 50.0]) + np.linspace(-200, 300, 7)[:, None] * d
    f = fit_line(pts)
    assert f is not None
    assert f.rms < 1e-9
    np.testing.assert_allclose(signed_distance(f.line, pts), 0.0, atol=1e-9)
    assert abs(abs(f.direction @ d) - 1.0) < 1e-12
    assert math.isclose(f.extent, 500.0)


def test_vertical_line_has_no_special_case() -> None:
    f = fit_line(np.array([[10.0, 0.0], [10.0, 100.0], [10.0, 540.0]]))
    assert f is not None
    np.testing.assert_allclose(np.abs(f.line), [1.0, 0.0, 10.0], atol=1e-12)


def test_degenerate_inputs_give_none() -> None:
    assert fit_line(np.array([[1.0, 2.0]])) is None
    assert fit_line(np.array([[1.0, 2.0], [1.0, 2.0], [1.0, 2.0]])) is None  # duplicates
    assert fit_line(np.array([[np.nan, 2.0], [3.0, 4.0]])) is None
    assert fit_line(np.zeros((0, 2))) is None
    assert len(unique_points(np.array([[1.0, 1.0], [1.0, 1.0], [2.0, 2.0], [np.inf, 0.0]]))) == 2


def test_intersection_and_parallel_lines() -> None:
    l1 = fit_line(np.array([[0.0, 0.0], [10.0, 10.0]]))
    l2 = fit_line(np.array([[0.0, 10.0], [10.0, 0.0]]))
    assert l1 is not None and l2 is not None
    np.testing.assert_allclose(intersect(l1.line, l2.line), [5.0, 5.0], atol=1e-12)
    assert math.isclose(intersection_angle(l1.line, l2.line), math.pi / 2)
    l3 = fit_line(np.array([[0.0, 1.0], [10.0, 11.0]]))
    assert l3 is not None
    assert intersect(l1.line, l3.line) is None


def test_two_step_refinement_follows_a_curved_polyline() -> None:
    # a slightly curved (barrel-distorted) line meeting a vertical one at x = 0: the refit on the points
    # nearest the corner lands closer to the true local corner than the global fit
    x = np.linspace(0.0, 600.0, 7)
    curved = np.column_stack([x, 100.0 + 1e-4 * (x - 300.0) ** 2])
    vertical = np.array([[0.0, 0.0], [0.0, 300.0]])
    true = np.array([0.0, 100.0 + 1e-4 * 300.0**2])
    res = refined_intersection(curved, vertical)
    assert res is not None
    coarse = fit_line(curved)
    assert coarse is not None
    p_coarse = intersect(coarse.line, fit_line(vertical).line)  # type: ignore[union-attr]
    assert p_coarse is not None
    assert np.linalg.norm(res[0] - true) < 0.5 * np.linalg.norm(p_coarse - true)


def test_refined_intersection_degenerate() -> None:
    assert refined_intersection(np.array([[0.0, 0.0]]), np.array([[0.0, 1.0], [1.0, 1.0]])) is None
    assert (
        refined_intersection(np.array([[0.0, 0.0], [1.0, 0.0]]), np.array([[0.0, 1.0], [1.0, 1.0]])) is None
    )


def test_segment_extremities_are_orderless_projections() -> None:
    pts = np.array([[5.0, 1.0], [0.0, -1.0], [10.0, 0.5], [2.0, 0.0]])
    f = fit_line(pts)
    assert f is not None
    ends = segment_extremities(f, pts)
    assert ends.shape == (2, 2)
    assert sorted(np.round(ends[:, 0]).tolist()) == [0.0, 10.0]
    np.testing.assert_allclose(signed_distance(f.line, ends), 0.0, atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(
    st.floats(0, 2 * math.pi),
    st.floats(-1000, 1000),
    st.floats(-1000, 1000),
    st.integers(2, 12),
)
def test_fit_recovers_any_line(angle: float, x0: float, y0: float, n: int) -> None:
    d = np.array([math.cos(angle), math.sin(angle)])
    pts = np.array([x0, y0]) + np.linspace(-50, 50, n)[:, None] * d
    f = fit_line(pts)
    assert f is not None
    assert np.max(np.abs(signed_distance(f.line, pts))) < 1e-7
