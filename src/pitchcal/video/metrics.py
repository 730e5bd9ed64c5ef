"""Figures of a stabilised video: jitter against the ground truth, label-free jitter, cut precision / recall."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pitchcal.camera import Camera

__all__ = ["cut_precision_recall", "projected_jitter_px", "second_difference_px"]


def projected_jitter_px(
    estimated: Sequence[Camera | None],
    truth: Sequence[Camera],
    image_wh: tuple[int, int],
    shots: Sequence[int] | None = None,
) -> float:
    """Median frame-to-frame jitter (px) of projected pitch points, relative to the ground truth's own motion.

    For each pair of consecutive frames of the same shot with both estimates present: ground points seen by the
    true camera of the second frame (a grid over the image, back-projected) are projected by both estimated
    cameras and both true ones; the jitter of the pair is the median of ``|Δestimated − Δtrue|``. Returns the
    median over pairs (NaN when there are none).
    """
    w, h = image_wh
    gx, gy = np.meshgrid(np.linspace(0.05, 0.95, 9) * w, np.linspace(0.05, 0.95, 6) * h)
    px = np.column_stack([gx.ravel(), gy.ravel()])
    vals = []
    for i in range(1, len(truth)):
        if shots is not None and shots[i] != shots[i - 1]:
            continue
        ea, eb = estimated[i - 1], estimated[i]
        if ea is None or eb is None:
            continue
        g = truth[i].image_to_pitch(px)
        g = g[np.all(np.isfinite(g), axis=1) & (np.linalg.norm(g - truth[i].position, axis=1) < 150)]
        if len(g) < 3:
            continue
        d_est = eb.pitch_to_image(g) - ea.pitch_to_image(g)
        d_true = truth[i].pitch_to_image(g) - truth[i - 1].pitch_to_image(g)
        e = np.linalg.norm(d_est - d_true, axis=1)
        e = e[np.isfinite(e)]
        if len(e):
            vals.append(float(np.median(e)))
    return float(np.median(vals)) if vals else float("nan")


def cut_precision_recall(
    found: Sequence[int], truth: Sequence[int], tolerance: int = 1
) -> tuple[float, float]:
    """Precision and recall of detected cut positions against true ones (a match within ``tolerance`` frames)."""
    found, truth = sorted(found), sorted(truth)
    used: set[int] = set()
    tp = 0
    for f in found:
        best = next((t for t in truth if abs(t - f) <= tolerance and t not in used), None)
        if best is not None:
            used.add(best)
            tp += 1
    precision = tp / len(found) if found else 1.0
    recall = tp / len(truth) if truth else 1.0
    return precision, recall


def _pitch_grid(step_m: float) -> np.ndarray:
    x, y = np.meshgrid(np.arange(-55.0, 55.0 + 1e-9, step_m), np.arange(-35.0, 35.0 + 1e-9, step_m))
    return np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])


def second_difference_px(
    cameras: Sequence[Camera | None],
    shots: Sequence[int],
    image_wh: tuple[int, int],
    step_m: float = 5.0,
) -> np.ndarray:
    """Label-free jitter per frame (px): for frame t with cameras at t-1, t and t+1 of one shot, the median over
    the pitch grid points (every ``step_m``, z = 0) inside frame t of ``|p(t-1) - 2 p(t) + p(t+1)|``.

    A smooth pan or zoom has a small second difference; a camera that shakes from frame to frame a large one,
    so no ground truth is needed. Returns (T,) values, NaN where a frame has no such neighbours or no grid point
    in view.
    """
    g = _pitch_grid(step_m)
    w, h = image_wh
    out = np.full(len(cameras), np.nan)
    for t in range(1, len(cameras) - 1):
        a, b, c = cameras[t - 1], cameras[t], cameras[t + 1]
        if a is None or b is None or c is None or not (shots[t - 1] == shots[t] == shots[t + 1]):
            continue
        pb = b.pitch_to_image(g)
        vis = np.isfinite(pb).all(1) & (pb[:, 0] >= 0) & (pb[:, 0] < w) & (pb[:, 1] >= 0) & (pb[:, 1] < h)
        if not vis.any():
            continue
        d = np.linalg.norm(a.pitch_to_image(g[vis]) - 2 * pb[vis] + c.pitch_to_image(g[vis]), axis=1)
        d = d[np.isfinite(d)]
        if len(d):
            out[t] = float(np.median(d))
    return out
