"""Forward-difference Jacobians of batched residuals, for scipy's public ``least_squares``.

The homography and conic refinements are small problems (8 parameters, tens of residuals) solved thousands of
times: the n + 1 residual vectors of a forward-difference Jacobian are computed in one batched call, and the
residuals scipy has just evaluated at ``x`` are reused for the Jacobian at the same ``x`` (scipy asks for
``fun(x)`` and then ``jac(x)``), so each accepted step costs one batch of n evaluations.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

FloatArray = np.ndarray

__all__ = [
    "FiniteDifferenceProblem",
    "cluster_robust_standard_error",
    "fd_jacobian",
    "fd_problem",
    "fd_residuals_jacobian",
    "scipy_steps",
]

_FD_REL_STEP = float(np.finfo(np.float64).eps) ** 0.5

Evaluate = Callable[[FloatArray, Any], tuple[FloatArray, Any]]
"""``(B, n) parameters, context -> ((B, R) residuals, the context at row 0)``: a batched residual. The context is
what the perturbed evaluations of a Jacobian take from its base point (None when the problem has none)."""


def scipy_steps(x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The forward steps of ``scipy.optimize.approx_derivative`` (``sqrt(eps) * sign(x) * max(1, |x|)``) and the
    steps actually represented (``(x + h) - x``), which divide the differences."""
    sign = (x >= 0).astype(float) * 2 - 1
    h = _FD_REL_STEP * sign * np.maximum(1.0, np.abs(x))
    return h, (x + h) - x


class FiniteDifferenceProblem:
    """``fun`` and ``jac`` for ``scipy.optimize.least_squares`` from one batched residual, forward differences.

    ``jac(x)`` right after ``fun(x)`` (scipy's order at every accepted step) reuses ``fun``'s residuals and
    context, so a Jacobian costs one batched evaluation of the n perturbed points. Otherwise: with
    ``uses_context`` the base point first (its context is needed), else all n + 1 points in one batch.

    Args:
        evaluate: the batched residual (:data:`Evaluate`).
        steps: x -> (forward steps, divisors) (:func:`scipy_steps`; the joint refinement has its own).
        uses_context: whether the perturbed evaluations need the base point's context.
    """

    def __init__(
        self,
        evaluate: Evaluate,
        steps: Callable[[FloatArray], tuple[FloatArray, FloatArray]] = scipy_steps,
        uses_context: bool = False,
    ) -> None:
        self.evaluate, self.steps, self.uses_context = evaluate, steps, uses_context
        self._last: tuple[FloatArray, FloatArray, Any] | None = None

    def fun(self, x: FloatArray) -> FloatArray:
        r, context = self.evaluate(np.asarray(x, dtype=np.float64)[None, :], None)
        self._last = (np.array(x, dtype=np.float64), r[0], context)
        return r[0]

    def jac(self, x: FloatArray) -> FloatArray:
        last = self._last
        if last is not None and np.array_equal(last[0], x):
            return self.residuals_jacobian(x, last[1], last[2])[1]
        return self.residuals_jacobian(x)[1]

    def residuals_jacobian(
        self, x: FloatArray, f0: FloatArray | None = None, context: Any = None
    ) -> tuple[FloatArray, FloatArray]:
        """(R,) residuals and (R, n) Jacobian at ``x``; ``f0`` (and ``context``): the residuals there when known."""
        x = np.asarray(x, dtype=np.float64)
        if f0 is None and self.uses_context:
            r, context = self.evaluate(x[None, :], None)
            f0 = r[0]
        h, dx = self.steps(x)
        idx = np.arange(len(x))
        if f0 is None:
            xs = np.repeat(x[None, :], len(x) + 1, axis=0)
            xs[idx + 1, idx] = x + h
            f = self.evaluate(xs, None)[0]
            f0, fp = f[0], f[1:]
        else:
            xs = np.repeat(x[None, :], len(x), axis=0)
            xs[idx, idx] = x + h
            fp = self.evaluate(xs, context)[0]
        return f0, ((fp - f0) / dx[:, None]).T


def _without_context(resid_batch: Callable[[FloatArray], FloatArray]) -> Evaluate:
    return lambda xb, _context: (resid_batch(xb), None)


def fd_residuals_jacobian(
    resid_batch: Callable[[FloatArray], FloatArray], x: FloatArray, f0: FloatArray | None = None
) -> tuple[FloatArray, FloatArray]:
    """(R,) residuals and (R, n) forward-difference Jacobian of a batched residual ``(B, n) -> (B, R)`` at
    ``x`` (n,), as scipy's ``jac='2-point'`` (:func:`scipy_steps`), the residual vectors computed in one batched
    call instead of n + 1 Python calls. ``f0``: the residuals at ``x`` when already known (then only the n
    perturbed points are evaluated)."""
    return FiniteDifferenceProblem(_without_context(resid_batch)).residuals_jacobian(x, f0)


def fd_jacobian(resid_batch: Callable[[FloatArray], FloatArray], x: FloatArray) -> FloatArray:
    """(R, n) forward-difference Jacobian (see :func:`fd_residuals_jacobian`)."""
    return fd_residuals_jacobian(resid_batch, x)[1]


def fd_problem(
    resid_batch: Callable[[FloatArray], FloatArray],
) -> tuple[Callable[[FloatArray], FloatArray], Callable[[FloatArray], FloatArray]]:
    """``(fun, jac)`` for ``scipy.optimize.least_squares`` from one batched residual ``(B, n) -> (B, R)``
    (:class:`FiniteDifferenceProblem` with scipy's steps)."""
    problem = FiniteDifferenceProblem(_without_context(resid_batch))
    return problem.fun, problem.jac


def cluster_robust_standard_error(
    jac: FloatArray, residuals: FloatArray, weights: FloatArray, clusters: np.ndarray, index: int
) -> float:
    """Standard error of parameter ``index`` at a (robust) least-squares solution, from the data alone, with the
    residuals' correlation inside each cluster allowed (the sandwich ``A^-1 B A^-1``, ``A = J^T W J``,
    ``B = sum_c s_c s_c^T C / (C - 1)`` over the clusters' scores ``s_c = J_c^T W_c r_c``). Dense samples along
    one marking share their error (a bent line, a mismatched stretch), so treating them as independent would
    make a parameter look far better determined than it is.

    Args:
        jac: (M, D) residual derivatives. residuals: (M,). weights: (M,) IRLS weights of the robust loss.
        clusters: (M,) int cluster id of each row.
        index: the parameter.

    Returns:
        The standard error; inf when fewer than 3 clusters or ``A`` is singular.

    >>> rng = np.random.default_rng(0)
    >>> j = np.column_stack([np.ones(400), rng.normal(size=400)])
    >>> se = cluster_robust_standard_error(j, rng.normal(size=400), np.ones(400), np.arange(400), 1)
    >>> bool(0.04 < se < 0.06)  # about 1 / sqrt(400)
    True
    """
    ids, inv = np.unique(clusters, return_inverse=True)
    n_c = len(ids)
    if n_c < 3:
        return float("inf")
    jw = jac * weights[:, None]
    a = jw.T @ jac
    scores = np.zeros((n_c, jac.shape[1]))
    np.add.at(scores, inv, jw * residuals[:, None])
    meat = scores.T @ scores * (n_c / (n_c - 1))
    try:
        a_inv = np.linalg.inv(a + 1e-12 * np.eye(len(a)) * max(1.0, float(np.trace(a))))
    except np.linalg.LinAlgError:
        return float("inf")
    var = float((a_inv @ meat @ a_inv)[index, index])
    return float(np.sqrt(var)) if np.isfinite(var) and var >= 0 else float("inf")
