"""Batched forward-difference Jacobians for scipy's public least_squares (the replacement of the vendored TRF)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from pitchcal.geometry.least_squares import fd_problem, fd_residuals_jacobian

X = np.linspace(-2.0, 2.0, 40)


def _data() -> np.ndarray:
    """A projective curve y = (a x + b) / (c x + 1) with noise and two gross outliers."""
    y = (1.5 * X - 0.3) / (0.2 * X + 1) + np.random.default_rng(0).normal(0, 0.01, X.size)
    y[[5, 30]] += 3.0
    return y


def _batch(y: np.ndarray, calls: list[int]) -> object:
    def resid_batch(p: np.ndarray) -> np.ndarray:
        calls.append(len(p))
        return (p[:, :1] * X + p[:, 1:2]) / (p[:, 2:3] * X + 1) - y

    return resid_batch


@pytest.mark.parametrize("loss", ["linear", "soft_l1"])
def test_matches_scipy_2_point(loss: str) -> None:
    y = _data()
    x0 = np.array([1.0, 0.0, 0.0])
    fun, jac = fd_problem(_batch(y, []))  # type: ignore[arg-type]
    ours = least_squares(fun, x0, jac=jac, method="trf", loss=loss, f_scale=0.05, x_scale="jac")
    ref = least_squares(lambda p: fun(p), x0, jac="2-point", method="trf", loss=loss, f_scale=0.05, x_scale="jac")
    np.testing.assert_allclose(ours.x, ref.x, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(ours.jac, ref.jac, rtol=1e-6, atol=1e-9)
    if loss == "soft_l1":  # the robust loss ignores the outliers
        np.testing.assert_allclose(ours.x, [1.5, -0.3, 0.2], atol=0.02)


def test_jacobian_reuses_the_residuals_just_computed() -> None:
    y = _data()
    calls: list[int] = []
    fun, jac = fd_problem(_batch(y, calls))  # type: ignore[arg-type]
    x = np.array([1.2, 0.1, 0.05])
    f = fun(x)
    j = jac(x)
    assert calls == [1, 3]  # the n perturbed points only
    f2, j2 = fd_residuals_jacobian(_batch(y, calls), x)  # type: ignore[arg-type]
    np.testing.assert_array_equal(f, f2)
    np.testing.assert_array_equal(j, j2)
    jac(x + 1e-3)  # another point: all n + 1
    assert calls[-1] == 4


def test_a_context_from_the_base_point_reaches_the_perturbed_evaluations() -> None:
    """The refinement's use: the perturbed rows take the base point's context (its nearest segments), the steps
    and divisors are the caller's, and a Jacobian away from the last residuals evaluates the base point first."""
    from pitchcal.geometry.least_squares import FiniteDifferenceProblem

    y = _data()
    seen: list[tuple[int, object]] = []

    def evaluate(p: np.ndarray, context: object) -> tuple[np.ndarray, object]:
        seen.append((len(p), context))
        r = (p[:, :1] * X + p[:, 1:2]) / (p[:, 2:3] * X + 1) - y
        return r, ("ctx", float(p[0, 0]))

    steps = np.array([1e-6, 1e-6, 1e-7])
    fd = FiniteDifferenceProblem(evaluate, lambda x: (steps, steps), uses_context=True)
    x = np.array([1.2, 0.1, 0.05])
    f = fd.fun(x)
    j = fd.jac(x)
    assert seen == [(1, None), (3, ("ctx", 1.2))]
    np.testing.assert_array_equal(j, ((evaluate(x[None] + np.diag(steps), None)[0] - f) / steps[:, None]).T)
    seen.clear()
    x2 = x + 1e-3
    fd.jac(x2)
    assert seen == [(1, None), (3, ("ctx", float(x2[0])))]


def test_cluster_robust_standard_error_counts_a_cluster_once() -> None:
    # nine copies of every row (a marking's samples sharing one error) carry no more information than one copy
    # when each row's copies form a cluster; taken as independent rows they would look 3x better determined
    from pitchcal.geometry.least_squares import cluster_robust_standard_error

    rng = np.random.default_rng(1)
    j = np.column_stack([np.ones(60), rng.normal(size=60)])
    r = rng.normal(size=60)
    one = cluster_robust_standard_error(j, r, np.ones(60), np.arange(60), 1)
    jj, rr = np.repeat(j, 9, axis=0), np.repeat(r, 9)
    clustered = cluster_robust_standard_error(jj, rr, np.ones(540), np.repeat(np.arange(60), 9), 1)
    independent = cluster_robust_standard_error(jj, rr, np.ones(540), np.arange(540), 1)
    assert clustered == pytest.approx(one, rel=1e-9)
    assert independent == pytest.approx(one / 3.0, rel=0.02)
    assert cluster_robust_standard_error(j, r, np.ones(60), np.zeros(60, int), 1) == float("inf")
