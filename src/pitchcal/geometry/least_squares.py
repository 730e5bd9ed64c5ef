"""Forward-difference Jacobians of batched residuals, for scipy's public ``least_squares``.

The homography and conic refinements are small problems (8 parameters, tens of residuals) solved thousands of
times: the n + 1 residual vectors of a forward-difference Jacobian are computed in one batched call, and the
residuals scipy has just evaluated at ``x`` are reused for the Jacobian at the same ``x`` (scipy asks for
``fun(x)`` and then ``jac(x)``), so each accepted step costs one batch of n evaluations.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

FloatArray = np.ndarray

__all__ = ["fd_jacobian", "fd_problem", "fd_residuals_jacobian"]

_FD_REL_STEP = float(np.finfo(np.float64).eps) ** 0.5


def fd_residuals_jacobian(
    resid_batch: Callable[[FloatArray], FloatArray], x: FloatArray, f0: FloatArray | None = None
) -> tuple[FloatArray, FloatArray]:
    """(R,) residuals and (R, n) forward-difference Jacobian of a batched residual ``(B, n) -> (B, R)`` at
    ``x`` (n,), as scipy's ``jac='2-point'``.

    The same steps as ``scipy.optimize.approx_derivative`` (``sqrt(eps) * sign(x) * max(1, |x|)``, the step
    actually represented), but the residual vectors are computed in one batched call instead of n + 1 Python
    calls. ``f0``: the residuals at ``x`` when already known (then only the n perturbed points are evaluated).
    """
    x = np.asarray(x, dtype=np.float64)
    sign = (x >= 0).astype(float) * 2 - 1
    h = _FD_REL_STEP * sign * np.maximum(1.0, np.abs(x))
    idx = np.arange(len(x))
    if f0 is None:
        xs = np.repeat(x[None, :], len(x) + 1, axis=0)
        xs[idx + 1, idx] = x + h
        f = resid_batch(xs)
        f0, fp = f[0], f[1:]
    else:
        xs = np.repeat(x[None, :], len(x), axis=0)
        xs[idx, idx] = x + h
        fp = resid_batch(xs)
    dx = (x + h) - x
    return f0, ((fp - f0) / dx[:, None]).T


def fd_jacobian(resid_batch: Callable[[FloatArray], FloatArray], x: FloatArray) -> FloatArray:
    """(R, n) forward-difference Jacobian (see :func:`fd_residuals_jacobian`)."""
    return fd_residuals_jacobian(resid_batch, x)[1]


def fd_problem(
    resid_batch: Callable[[FloatArray], FloatArray],
) -> tuple[Callable[[FloatArray], FloatArray], Callable[[FloatArray], FloatArray]]:
    """``(fun, jac)`` for ``scipy.optimize.least_squares`` from one batched residual ``(B, n) -> (B, R)``.

    ``jac(x)`` right after ``fun(x)`` (scipy's order at every accepted step) reuses ``fun``'s residuals.
    """
    last: list[tuple[FloatArray, FloatArray]] = []

    def fun(x: FloatArray) -> FloatArray:
        f = resid_batch(np.asarray(x, dtype=np.float64)[None, :])[0]
        last[:] = [(np.array(x, dtype=np.float64), f)]
        return f

    def jac(x: FloatArray) -> FloatArray:
        known = last[0][1] if last and np.array_equal(last[0][0], x) else None
        return fd_residuals_jacobian(resid_batch, x, known)[1]

    return fun, jac
