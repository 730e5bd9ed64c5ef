"""The generic seeded RANSAC: samples, selection and refits, on a 2D line model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pitchcal.geometry.ransac import minimal_samples, ransac, weighted_samples


def _line_data(seed: int = 0) -> np.ndarray:
    """(40, 2) points of y = 0.5 x + 2 with small noise, and 8 gross outliers."""
    rng = np.random.default_rng(seed)
    x = np.linspace(-10, 10, 40)
    y = 0.5 * x + 2.0 + rng.normal(0, 0.05, x.size)
    y[::5] += rng.uniform(5, 20, 8)
    return np.column_stack([x, y])


def _fit_line(p: np.ndarray) -> np.ndarray:
    """(a, b) of y = a x + b by least squares."""
    return np.linalg.lstsq(np.column_stack([p[:, 0], np.ones(len(p))]), p[:, 1], rcond=None)[0]


def _run(p: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray] | None:
    def fit_samples(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a, b = p[samples[:, 0]], p[samples[:, 1]]
        dx = b[:, 0] - a[:, 0]
        ok = np.abs(dx) > 1e-9
        slope = (b[:, 1] - a[:, 1]) / np.where(ok, dx, 1.0)
        return np.column_stack([slope, a[:, 1] - slope * a[:, 0]]), ok

    def errors(models: np.ndarray) -> np.ndarray:
        return np.abs(p[None, :, 1] - (models[:, :1] * p[None, :, 0] + models[:, 1:]))

    return ransac(
        minimal_samples(len(p), 2, 60, seed),
        fit_samples,
        errors,
        0.3,
        lambda mask: _fit_line(p[mask]),
        lambda m: errors(m[None])[0],
    )


def test_finds_the_line_and_its_inliers() -> None:
    p = _line_data()
    out = _run(p, seed=3)
    assert out is not None
    model, inliers = out
    np.testing.assert_allclose(model, [0.5, 2.0], atol=0.05)
    expected = np.ones(40, dtype=bool)
    expected[::5] = False
    np.testing.assert_array_equal(inliers, expected)


def test_seeded_same_result_twice() -> None:
    p = _line_data(1)
    a, b = _run(p, seed=5), _run(p, seed=5)
    assert a is not None and b is not None
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])


def test_samples_exhaustive_when_few_else_seeded() -> None:
    s = minimal_samples(6, 4, 300, 0)
    assert len(s) == math.comb(6, 4) and len({tuple(r) for r in s}) == len(s)
    r1, r2 = minimal_samples(30, 4, 100, 1), minimal_samples(30, 4, 100, 2)
    assert r1.shape == (100, 4) and not np.array_equal(r1, r2)
    assert all(len(set(row)) == 4 for row in r1)
    np.testing.assert_array_equal(r1, np.argsort(np.random.default_rng(1).random((100, 30)), axis=1)[:, :4])


def test_no_model_when_too_few_inliers() -> None:
    def fit_samples(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros((len(samples), 2)), np.zeros(len(samples), dtype=bool)  # every sample degenerate

    out = ransac(minimal_samples(6, 2, 50, 0), fit_samples, lambda m: np.zeros((len(m), 6)), 1.0,
                 lambda mask: np.zeros(2), lambda m: np.zeros(6))  # fmt: skip
    assert out is None


def _choice_stream(p: np.ndarray, size: int, iterations: int, seed: int) -> list[tuple[int, ...]]:
    """What ``weighted_samples`` stands for: one weighted ``rng.choice`` per iteration, sorted, repeats left out."""
    rng = np.random.default_rng(seed)
    expected: list[tuple[int, ...]] = []
    for _ in range(iterations):
        pick = tuple(int(i) for i in sorted(rng.choice(len(p), size, replace=False, p=p)))
        if pick not in expected:
            expected.append(pick)
    return expected


def test_weighted_samples_follow_one_choice_per_draw_without_repeats() -> None:
    """The camera rescue's stream: one weighted ``rng.choice`` per iteration, sorted, the first of repeats kept."""
    p = np.array([0.5, 0.2, 0.1, 0.1, 0.05, 0.05])
    s = weighted_samples(p, 4, 40, 3)
    assert [tuple(r) for r in s.tolist()] == _choice_stream(p, 4, 40, 3)


@settings(max_examples=60, deadline=None)
@given(
    weights=st.lists(st.floats(1e-3, 1.0), min_size=4, max_size=40),
    size=st.integers(1, 5),
    iterations=st.integers(1, 300),
    seed=st.integers(0, 2**32 - 1),
)
def test_weighted_samples_equal_numpy_choice_bit_for_bit(
    weights: list[float], size: int, iterations: int, seed: int
) -> None:
    """The replayed ``Generator.choice`` draws the same samples as NumPy's, whatever the weights: skewed ones
    (repeats within a draw, so extra rounds of uniforms) and uniform ones, few points and many."""
    w = np.array(weights)
    p = w / w.sum()
    size = min(size, len(p))
    s = weighted_samples(p, size, iterations, seed)
    assert [tuple(r) for r in s.tolist()] == _choice_stream(p, size, iterations, seed)


def test_weighted_samples_refuse_fewer_weighted_points_than_a_sample() -> None:
    with pytest.raises(ValueError, match="non-zero"):
        weighted_samples(np.array([0.5, 0.5, 0.0, 0.0]), 3, 10, 0)


def test_rounds_zero_keeps_the_best_samples_model_ranked_by_mean_error() -> None:
    p = _line_data(2)

    def fit_samples(samples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        a, b = p[samples[:, 0]], p[samples[:, 1]]
        slope = (b[:, 1] - a[:, 1]) / (b[:, 0] - a[:, 0])
        return np.column_stack([slope, a[:, 1] - slope * a[:, 0]]), np.ones(len(samples), dtype=bool)

    def errors(models: np.ndarray) -> np.ndarray:
        return np.abs(p[None, :, 1] - (models[:, :1] * p[None, :, 0] + models[:, 1:]))

    samples = minimal_samples(len(p), 2, 60, 4)
    out = ransac(samples, fit_samples, errors, 0.3, lambda m: None, lambda m: np.zeros(0), rounds=0,
                 min_inliers=0, mean_error=True)  # fmt: skip
    assert out is not None
    models, _ = fit_samples(samples)
    err = errors(models)
    inl = err < 0.3
    mean = [float(np.mean(e[i])) if i.any() else np.inf for e, i in zip(err, inl, strict=True)]
    best = min((-int(inl[k].sum()), mean[k], k) for k in range(len(samples)))[2]
    np.testing.assert_array_equal(out[0], models[best])
    np.testing.assert_array_equal(out[1], inl[best])
