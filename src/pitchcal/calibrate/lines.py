"""The "+lines" strategy: keypoints from intersections of detected lines, also outside the image.

Lines are the homogeneous total-least-squares fits of :mod:`pitchcal.geometry.lines` (``a² + b² = 1``, no
slope/intercept special cases); intersections are cross products.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from pitchcal.geometry.lines import fit_line, intersect
from pitchcal.pitch import LINE_LINE_SOURCES, NUM_KEYPOINTS, SOCCERNET_PITCH, Marking, Plane

FloatArray = np.ndarray


def _fit(points: FloatArray) -> FloatArray | None:
    """(N, 2) pixels -> (3,) homogeneous TLS line, or None (NaN rows ignored)."""
    p = np.asarray(points, dtype=np.float64)
    fitted = fit_line(p[np.all(np.isfinite(p), axis=1)])
    return None if fitted is None else fitted.line


def line_intersection_keypoints(
    lines: Mapping[Marking, FloatArray],
    image_wh: tuple[int, int],
    min_angle_deg: float,
    max_distance_factor: float,
    max_corner_gap_px: float = np.inf,
) -> FloatArray:
    """The line-line keypoints implied by the given lines.

    Args:
        lines: straight class -> (N >= 2, 2) pixels on it.
        image_wh: (W, H). min_angle_deg: smallest accepted crossing angle.
        max_distance_factor: intersections farther from the image centre than this many image diagonals are
            dropped (a near-parallel pair far outside the image is ill-conditioned).
        max_corner_gap_px: an intersection inside the image must lie within this distance of a point of each
            of its lines (a marking visible near its corner ends there; otherwise the fits are extrapolated
            wrongly, e.g. short pieces bent by lens distortion).

    Returns:
        (57, 2) float64 pixels, NaN where the two source lines are not both given or the intersection is
        rejected.
    """
    out = np.full((NUM_KEYPOINTS, 2), np.nan)
    fitted = {m: _fit(p) for m, p in lines.items() if not m.is_conic}
    w, h = image_wh
    centre = np.array([w / 2, h / 2])
    max_d = max_distance_factor * float(np.hypot(w, h))
    for kp, (a, b) in LINE_LINE_SOURCES.items():
        la, lb = fitted.get(a), fitted.get(b)
        if la is None or lb is None:
            continue
        p = intersect(la, lb, math.radians(min_angle_deg))
        if p is None or not np.all(np.isfinite(p)) or np.linalg.norm(p - centre) > max_d:
            continue
        inside = 0 <= p[0] <= w and 0 <= p[1] <= h
        if inside and max(_nearest(lines[a], p), _nearest(lines[b], p)) > max_corner_gap_px:
            continue
        out[kp] = p
    return out


def _nearest(points: FloatArray, p: FloatArray) -> float:
    return float(np.min(np.linalg.norm(points - p, axis=1)))


def ground_line_correspondences(lines: Mapping[Marking, FloatArray]) -> tuple[FloatArray, FloatArray]:
    """Per straight ground marking given: its pitch line and its fitted image line.

    Returns:
        ``(pitch_lines (L, 3), image_lines (L, 3))`` homogeneous, pitch lines in metres (x, y).
    """
    src, dst = [], []
    for m in sorted(lines, key=lambda m: m.value):
        if m.is_conic or SOCCERNET_PITCH.marking_plane(m) is not Plane.GROUND:
            continue
        fitted = _fit(lines[m])
        if fitted is None:
            continue
        a, b = SOCCERNET_PITCH.segments[m]
        src.append(np.cross([a[0], a[1], 1.0], [b[0], b[1], 1.0]))
        dst.append(fitted)
    return np.array(src).reshape(-1, 3), np.array(dst).reshape(-1, 3)
