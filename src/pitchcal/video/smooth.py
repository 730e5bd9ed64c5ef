"""Smoothing and filling a track over a shot's frames: rotation vectors, log-focal and (free poses) the centre.

:func:`smooth_series` is a robust local-quadratic fixed-lag smoother (tricube kernel over ``±window`` frames);
:func:`interp_fill` interpolates between the nearest measured frames (slerp / log-linear); past a shot's first /
last inlier the track goes on with its end velocity, damped (:func:`extrapolate_ends`).
"""

from __future__ import annotations

import numpy as np

from pitchcal.geometry.rotations import slerp
from pitchcal.video.records import FloatArray

__all__ = ["extrapolate_ends", "interp_fill", "smooth_series"]


def smooth_series(
    t: FloatArray, y: FloatArray, w: FloatArray, t_out: FloatArray, window: int
) -> tuple[FloatArray, FloatArray]:
    """Local-quadratic weighted regression (tricube kernel, half-width ``window``) of (N, D) y at t_out.

    Returns:
        ((T, D) values, (T,) support: the kernel weight sum; 0 where too few samples for a fit).
    """
    out = np.full((len(t_out), y.shape[1]), np.nan)
    support = np.zeros(len(t_out))
    hw = float(window) + 1.0
    for k, t0 in enumerate(t_out):
        sel = np.flatnonzero((np.abs(t - t0) < hw) & (w > 0))
        if len(sel) == 0:
            continue
        u = (t[sel] - t0) / hw
        kw = w[sel] * (1 - np.abs(u) ** 3) ** 3
        if kw.sum() <= 0:
            continue
        span_l, span_r = (t[sel] < t0).any(), (t[sel] > t0).any()
        deg = 2 if len(sel) >= 5 and span_l and span_r else (1 if len(sel) >= 3 else 0)
        if deg == 2 and not ((t[sel] <= t0).sum() >= 2 and (t[sel] >= t0).sum() >= 2):
            deg = 1
        a = np.vander(u, deg + 1, increasing=True)
        sw = np.sqrt(kw)
        coef, *_ = np.linalg.lstsq(a * sw[:, None], y[sel] * sw[:, None], rcond=None)
        out[k] = coef[0]
        support[k] = kw.sum()
    return out, support


_VELOCITY_FRAMES = 3  # the end velocity: smoothed track difference over this many frames


def extrapolate_ends(
    ys: FloatArray, support: FloatArray, t_good: FloatArray, tau: float, rotation_only: int
) -> None:
    """Frames before the first / after the last inlier of a shot: continue the smoothed track with its end
    velocity, damped (``x_end + v tau (1 - exp(-k / tau))`` at ``k`` frames out), in place.

    The smoother's one-sided fits near an end are noisy and stop at its window; a constant beyond it lags a
    pan or zoom that goes on (on the default model's sequences the missed frames at a shot's end were mostly
    zooms in). Only the first ``rotation_only`` columns (rotation vector, log-focal) move; a free centre stays.

    Args:
        ys: (T, D) smoothed values at every frame of the shot (NaN where no fit), modified.
        support: (T,) the smoother's support, set > 0 where a value is written. t_good: inlier frame times.
        tau: damping in frames (0: constant at the end value).
    """
    if len(t_good) == 0:
        return
    n = len(ys)
    for end, step in ((int(t_good.max()), 1), (int(t_good.min()), -1)):
        if not np.all(np.isfinite(ys[end])):
            continue
        back = end - step * min(_VELOCITY_FRAMES, int(t_good.max() - t_good.min()))
        v = np.zeros(ys.shape[1])
        if back != end and np.all(np.isfinite(ys[back])):
            v[:rotation_only] = (ys[end, :rotation_only] - ys[back, :rotation_only]) / abs(end - back)
        k = np.arange(1, (n - end) if step > 0 else end + 1)  # every frame past the end, the last one too
        if len(k) == 0:
            continue
        gain = tau * (1.0 - np.exp(-k / tau)) if tau > 0 else np.zeros(len(k))
        idx = end + step * k
        ys[idx] = ys[end] + gain[:, None] * v[None, :]
        support[idx] = np.maximum(support[idx], 1e-6)


def interp_fill(
    t: FloatArray, rvecs: FloatArray, lf: FloatArray, t_out: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Slerp of (N, 3) rotation vectors / linear log-focal between the nearest samples; constant beyond the
    ends -> ((T, 3) rotation vectors, (T,) log-focals)."""
    if len(t) == 1:
        return slerp(t, rvecs, t_out), np.full(len(t_out), lf[0])
    return slerp(t, rvecs, t_out), np.interp(np.clip(t_out, t[0], t[-1]), t, lf)
