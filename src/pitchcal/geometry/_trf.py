"""Lean unbounded trust-region least squares: scipy's ``least_squares(method="trf")`` without its wrappers.

The homography refinements of the annotation pipeline are small problems (8 parameters, tens of residuals)
solved hundreds of times per second, where scipy's per-call machinery (``VectorFunction``, argument checks,
result assembly) costs as much as the arithmetic. This is the loop of ``scipy.optimize._lsq.trf.trf_no_bounds``
with the exact trust-region solver, built from scipy's own step, radius and termination helpers, so it takes
the same steps and returns the same ``x`` and (loss-scaled) Jacobian as ``least_squares`` with no bounds,
``tr_solver="exact"``, ``diff_step=None`` and a callable ``jac`` (checked bit for bit on the dev annotations).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.linalg import norm
from scipy.linalg import svd
from scipy.optimize import least_squares

try:  # scipy's private helpers: a scipy that moves them loses only speed (see _public_least_squares)
    from scipy.optimize._lsq.common import (
        check_termination,
        compute_grad,
        compute_jac_scale,
        evaluate_quadratic,
        scale_for_robust_loss_function,
        solve_lsq_trust_region,
        update_tr_radius,
    )
    from scipy.optimize._lsq.least_squares import construct_loss_function

    HAVE_SCIPY_INTERNALS = True
except ImportError:  # pragma: no cover - depends on the installed scipy
    HAVE_SCIPY_INTERNALS = False

FloatArray = np.ndarray

__all__ = ["TrfResult", "trf_least_squares"]


@dataclass
class TrfResult:
    """``x`` (n,) the solution; ``jac`` (m, n) the Jacobian there, scaled for the robust loss (as scipy's)."""

    x: FloatArray
    jac: FloatArray
    nfev: int
    status: int


def trf_least_squares(
    fun: Callable[[FloatArray], FloatArray],
    jac: Callable[[FloatArray], FloatArray],
    x0: FloatArray,
    *,
    loss: str = "linear",
    f_scale: float = 1.0,
    max_nfev: int | None = None,
    x_scale: str | float = 1.0,
    ftol: float = 1e-8,
    xtol: float = 1e-8,
    gtol: float = 1e-8,
    fun_jac: Callable[[FloatArray], tuple[FloatArray, FloatArray]] | None = None,
) -> TrfResult:
    """Minimise ``sum(loss(fun(x)**2))`` from ``x0`` (n,) as ``scipy.optimize.least_squares`` (trf, no bounds).

    ``fun_jac``, when given, returns ``(fun(x), jac(x))`` together: each trial point then costs one call (a
    batched forward-difference Jacobian computes the residuals at ``x`` anyway), and an accepted step needs no
    second call.

    Raises:
        ValueError: as ``least_squares``: a non-finite ``x0`` or non-finite residuals at ``x0``.
    """
    x0 = np.atleast_1d(np.asarray(x0)).astype(float)
    if not HAVE_SCIPY_INTERNALS:
        return _public_least_squares(fun, jac, x0, loss, f_scale, max_nfev, x_scale, ftol, xtol, gtol)
    if not np.all(np.isfinite(x0)):
        raise ValueError("Initial guess is outside of provided bounds")
    f0 = np.atleast_1d(fun(x0))
    if not np.all(np.isfinite(f0)):
        raise ValueError("Residuals are not finite in the initial point.")
    j0 = np.atleast_2d(jac(x0))
    m, n = j0.shape
    if f0.shape != (m,) or n != x0.size:
        raise ValueError("inconsistent shapes of the residuals and the Jacobian")
    loss_function = construct_loss_function(m, loss, f_scale)
    jac_scale = isinstance(x_scale, str) and x_scale == "jac"
    xs = np.ones_like(x0) if jac_scale else np.resize(np.asarray(x_scale, dtype=float), x0.shape)

    # --- from here on, scipy.optimize._lsq.trf.trf_no_bounds with tr_solver="exact"
    x = x0.copy()
    f = f0
    nfev = 1
    j = j0
    if loss_function is not None:
        rho = loss_function(f)
        cost = 0.5 * np.sum(rho[0])
        j, f = scale_for_robust_loss_function(j, f, rho)
    else:
        cost = 0.5 * np.dot(f, f)
    g = compute_grad(j, f)
    if jac_scale:
        scale, scale_inv = compute_jac_scale(j)
    else:
        scale, scale_inv = xs, 1 / xs
    delta: float = float(norm(x0 * scale_inv))
    if delta == 0:
        delta = 1.0
    if max_nfev is None:
        max_nfev = x0.size * 100
    alpha = 0.0
    termination_status = None
    while True:
        g_norm = norm(g, ord=np.inf)
        if g_norm < gtol:
            termination_status = 1
        if termination_status is not None or nfev == max_nfev:
            break
        d = scale
        g_h = d * g
        j_h = j * d
        u, s, v = svd(j_h, full_matrices=False)
        v = v.T
        uf = u.T.dot(f)
        actual_reduction = -1.0
        while actual_reduction <= 0 and nfev < max_nfev:
            step_h, alpha, _ = solve_lsq_trust_region(n, m, uf, s, v, delta, initial_alpha=alpha)
            predicted_reduction = -evaluate_quadratic(j_h, g_h, step_h)
            step = d * step_h
            x_new = x + step
            if fun_jac is not None:
                f_new, j_new = fun_jac(x_new)
            else:
                f_new, j_new = fun(x_new), None
            nfev += 1
            step_h_norm = norm(step_h)
            if not np.all(np.isfinite(f_new)):
                delta = 0.25 * step_h_norm
                continue
            if loss_function is not None:
                cost_new = loss_function(f_new, cost_only=True)
            else:
                cost_new = 0.5 * np.dot(f_new, f_new)
            actual_reduction = cost - cost_new
            delta_new, ratio = update_tr_radius(
                delta, actual_reduction, predicted_reduction, step_h_norm, step_h_norm > 0.95 * delta
            )
            step_norm = norm(step)
            termination_status = check_termination(
                actual_reduction, cost, step_norm, norm(x), ratio, ftol, xtol
            )
            if termination_status is not None:
                break
            alpha *= delta / delta_new
            delta = delta_new
        if actual_reduction > 0:
            x = x_new
            f = f_new
            cost = cost_new
            j = jac(x) if j_new is None else j_new
            if loss_function is not None:
                rho = loss_function(f)
                j, f = scale_for_robust_loss_function(j, f, rho)
            g = compute_grad(j, f)
            if jac_scale:
                scale, scale_inv = compute_jac_scale(j, scale_inv)
    return TrfResult(x=x, jac=j, nfev=nfev, status=0 if termination_status is None else termination_status)


def _public_least_squares(
    fun: Callable[[FloatArray], FloatArray],
    jac: Callable[[FloatArray], FloatArray],
    x0: FloatArray,
    loss: str,
    f_scale: float,
    max_nfev: int | None,
    x_scale: str | float,
    ftol: float,
    xtol: float,
    gtol: float,
) -> TrfResult:
    """The same problem through scipy's public ``least_squares`` (the fallback when its internals moved)."""
    r = least_squares(
        fun, x0, jac=jac, method="trf", tr_solver="exact", loss=loss, f_scale=f_scale, max_nfev=max_nfev,
        x_scale=x_scale, ftol=ftol, xtol=xtol, gtol=gtol,
    )  # fmt: skip
    return TrfResult(x=r.x, jac=np.atleast_2d(r.jac), nfev=int(r.nfev), status=int(r.status))
