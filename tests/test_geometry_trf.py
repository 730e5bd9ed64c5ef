"""The lean trust-region solver behind the homography refinements: scipy's steps, and a public fallback."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

import pitchcal.geometry._trf as trf


def _problem(seed: int = 0) -> tuple[object, object, np.ndarray]:
    """A projective line fit with two gross outliers: y = (a x + b) / (c x + 1)."""
    rng = np.random.default_rng(seed)
    x = np.linspace(-2.0, 2.0, 40)
    a, b, c = 1.5, -0.3, 0.2
    y = (a * x + b) / (c * x + 1) + rng.normal(0, 0.01, x.size)
    y[[5, 30]] += 3.0

    def fun(p: np.ndarray) -> np.ndarray:
        return (p[0] * x + p[1]) / (p[2] * x + 1) - y

    def jac(p: np.ndarray) -> np.ndarray:
        d = p[2] * x + 1
        return np.stack([x / d, 1 / d, -x * (p[0] * x + p[1]) / d**2], axis=1)

    return fun, jac, np.array([1.0, 0.0, 0.0])


@pytest.mark.parametrize("loss", ["linear", "soft_l1", "huber"])
def test_same_solution_as_scipy(loss: str) -> None:
    fun, jac, x0 = _problem()
    ours = trf.trf_least_squares(fun, jac, x0, loss=loss, f_scale=0.05)
    ref = least_squares(fun, x0, jac=jac, method="trf", tr_solver="exact", loss=loss, f_scale=0.05)
    np.testing.assert_allclose(ours.x, ref.x, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(ours.jac, ref.jac, rtol=1e-8, atol=1e-10)
    if loss != "linear":  # the robust loss ignores the outliers
        np.testing.assert_allclose(ours.x, [1.5, -0.3, 0.2], atol=0.02)


def test_public_fallback_when_scipy_internals_move(monkeypatch: pytest.MonkeyPatch) -> None:
    fun, jac, x0 = _problem(1)
    fast = trf.trf_least_squares(fun, jac, x0, loss="soft_l1", f_scale=0.05)
    monkeypatch.setattr(trf, "HAVE_SCIPY_INTERNALS", False)
    slow = trf.trf_least_squares(fun, jac, x0, loss="soft_l1", f_scale=0.05)
    np.testing.assert_allclose(slow.x, fast.x, rtol=1e-9, atol=1e-12)
    assert slow.jac.shape == fast.jac.shape


def test_non_finite_start_is_rejected() -> None:
    fun, jac, _ = _problem()
    with pytest.raises(ValueError):
        trf.trf_least_squares(fun, jac, np.array([np.nan, 0.0, 0.0]))
