"""The "+lines" strategy: keypoints from intersections of detected lines, also outside the image.

Lines are homogeneous total-least-squares fits ``(a, b, c)`` with ``a² + b² = 1`` (no slope/intercept, so
vertical lines need no special case); intersections are cross products.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from pitchcal.pitch import LINE_LINE_SOURCES, NUM_KEYPOINTS, SOCCERNET_PITCH, Marking, Plane

FloatArray = np.ndarray


def fit_line(points: FloatArray) -> FloatArray | None:
    """Total-least-squares homogeneous line through (N >= 2, 2) pixels, or None when they coincide.

    Returns:
        (3,) ``(a, b, c)`` with ``a x + b y + c = 0`` and ``a² + b² = 1``.

    >>> fit_line(np.array([[0.0, 1.0], [2.0, 1.0], [5.0, 1.0]])).round(6).tolist()
    [0.0, 1.0, -1.0]
    """
    p = np.asarray(points, dtype=np.float64)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 2:
        return None
    c = p.mean(axis=0)
    _, s, vt = np.linalg.svd(p - c)
    if s[0] < 1e-9:
        return None
    n = vt[-1]
    return np.array([n[0], n[1], -float(n @ c)])


def intersect_lines(l1: FloatArray, l2: FloatArray, min_angle_deg: float) -> FloatArray | None:
    """Pixel intersection of two homogeneous lines, or None when they meet at less than ``min_angle_deg``.

    Convention: parallel (or nearly parallel) lines have no intersection (a point at infinity is useless here).

    >>> intersect_lines(np.array([1.0, 0.0, -2.0]), np.array([0.0, 1.0, -3.0]), 1.0).tolist()
    [2.0, 3.0]
    """
    sin_angle = abs(l1[0] * l2[1] - l1[1] * l2[0])
    if sin_angle < np.sin(np.radians(min_angle_deg)):
        return None
    p = np.cross(l1, l2)
    return p[:2] / p[2]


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
    fitted = {m: fit_line(p) for m, p in lines.items() if not m.is_conic}
    w, h = image_wh
    centre = np.array([w / 2, h / 2])
    max_d = max_distance_factor * float(np.hypot(w, h))
    for kp, (a, b) in LINE_LINE_SOURCES.items():
        la, lb = fitted.get(a), fitted.get(b)
        if la is None or lb is None:
            continue
        p = intersect_lines(la, lb, min_angle_deg)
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
        fitted = fit_line(lines[m])
        if fitted is None:
            continue
        a, b = SOCCERNET_PITCH.segments[m]
        src.append(np.cross([a[0], a[1], 1.0], [b[0], b[1], 1.0]))
        dst.append(fitted)
    return np.array(src).reshape(-1, 3), np.array(dst).reshape(-1, 3)
