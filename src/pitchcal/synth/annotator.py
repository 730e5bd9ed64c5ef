"""Annotator simulation: what a SoccerNet annotator would click for a known camera.

Used by the tests of the annotation pipeline (exactness against the true projections) and by the synthetic
frames (their annotation targets). Which classes are present follows the metric's own
:func:`pitchcal.polylines.project_polylines`, so "visible" means the same everywhere; the clicked points are
taken from the metric's projected polyline (exact projections, or border intersections of the projected
marking), so on noise-free input every point lies on the projected marking.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pitchcal.camera import Camera
from pitchcal.pitch import LINE_MODEL_CLASSES, NUM_KEYPOINTS, NUM_LINES, SOCCERNET_PITCH, Marking, Pitch
from pitchcal.polylines import project_polylines

FloatArray = np.ndarray

__all__ = ["simulate_annotation", "true_keypoints", "true_lines"]


def _line_extremity_indices(poly: FloatArray) -> tuple[int, int]:
    """Indices of the two points of a (straight) polyline farthest apart along its main direction."""
    if len(poly) == 1:
        return 0, 0
    centred = poly - poly.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    t = centred @ vt[0]
    return int(np.argmin(t)), int(np.argmax(t))


def simulate_annotation(
    camera: Camera,
    image_wh: tuple[int, int] = (960, 540),
    rng: np.random.Generator | None = None,
    *,
    noise_px: float = 0.0,
    occluded: Callable[[np.ndarray], np.ndarray] | None = None,
    pitch: Pitch = SOCCERNET_PITCH,
) -> dict[str, list[dict[str, float]]]:
    """A SoccerNet-format annotation (normalised x/(W-1), y/(H-1)) of what an annotator would click.

    A class is present exactly when ``project_polylines(camera, image_wh)`` has it. Straight classes get their
    two visible extremities plus 0-3 points along the visible part; circles get 5-20 points along the visible
    arc (all of them when the arc has fewer samples), in random order.

    Args:
        camera: the camera, in pixels of ``image_wh``.
        rng: random source (default: a fixed seed, so a call is reproducible).
        noise_px: standard deviation of isotropic Gaussian click noise, pixels.
        occluded: ``uv (N, 2) -> (N,) bool``, True for points hidden (e.g. by players). Hidden points are dropped,
            but a class never loses its extremities (straight) or its last 2 points (circles).

    Returns:
        ``{class name: [{"x": ..., "y": ...}, ...]}``.
    """
    rng = np.random.default_rng(0) if rng is None else rng
    # a separate stream for the click noise, so the chosen points do not depend on the noise level
    noise_rng = np.random.default_rng(int(rng.integers(2**62)))
    w, h = image_wh
    polys = project_polylines(camera, image_wh, pitch)
    out: dict[str, list[dict[str, float]]] = {}
    for marking in Marking:
        poly = polys.get(marking)
        if poly is None or len(poly) == 0:
            continue
        if marking.is_conic:
            n = len(poly)
            k = min(n, int(rng.integers(5, 21)))
            idx = np.sort(rng.choice(n, size=k, replace=False))
            pts = poly[idx]
            keep = np.ones(len(pts), dtype=bool)
            if occluded is not None and len(pts) > 2:
                hidden = np.asarray(occluded(pts), dtype=bool)
                keep = ~hidden
                if keep.sum() < 2:  # keep the 2 most distant points of the arc
                    keep[:] = False
                    keep[[0, len(pts) - 1]] = True
            pts = pts[keep]
            pts = pts[rng.permutation(len(pts))]
        else:
            a, b = _line_extremity_indices(poly)
            if a == b:
                pts = poly[[a]]
            else:
                lo, hi = min(a, b), max(a, b)
                interior = np.arange(lo + 1, hi)
                k = min(len(interior), int(rng.integers(0, 4)))
                mid = np.sort(rng.choice(interior, size=k, replace=False)) if k else np.zeros(0, dtype=int)
                if occluded is not None and k:
                    mid = mid[~np.asarray(occluded(poly[mid]), dtype=bool)]
                order = np.concatenate([[a], mid, [b]]) if a < b else np.concatenate([[a], mid[::-1], [b]])
                pts = poly[order.astype(int)]
        if noise_px > 0:
            pts = pts + noise_rng.normal(0.0, noise_px, size=pts.shape)
        out[marking.value] = [{"x": float(x / (w - 1)), "y": float(y / (h - 1))} for x, y in pts]
    return out


def true_keypoints(
    camera: Camera,
    image_wh: tuple[int, int] = (960, 540),
    margin: float = 3.0,
    pitch: Pitch = SOCCERNET_PITCH,
) -> FloatArray:
    """(57, 2) exact projections of the keypoints; NaN when behind the camera or outside the image ± margin."""
    uv, front = camera.project(pitch.keypoints)
    w, h = image_wh
    inside = (
        front
        & (uv[:, 0] >= -margin)
        & (uv[:, 0] <= w - 1 + margin)
        & (uv[:, 1] >= -margin)
        & (uv[:, 1] <= h - 1 + margin)
    )
    out = np.full((NUM_KEYPOINTS, 2), np.nan)
    out[inside] = uv[inside]
    return out


def true_lines(
    camera: Camera, image_wh: tuple[int, int] = (960, 540), pitch: Pitch = SOCCERNET_PITCH
) -> FloatArray:
    """(23, 2, 2) visible segment extremities (pixels) per ``LINE_MODEL_CLASSES``; NaN when not visible.

    A line is visible when the metric's polyline has it with at least two distinct points; its extremities are
    the polyline points farthest apart along the line (the same points :func:`simulate_annotation` clicks).
    """
    polys = project_polylines(camera, image_wh, pitch)
    out = np.full((NUM_LINES, 2, 2), np.nan)
    for i, marking in enumerate(LINE_MODEL_CLASSES):
        poly = polys.get(marking)
        if poly is None or len(poly) < 2:
            continue
        a, b = _line_extremity_indices(poly)
        if a == b or np.allclose(poly[a], poly[b]):
            continue
        lo, hi = (a, b) if a < b else (b, a)
        out[i, 0], out[i, 1] = poly[lo], poly[hi]
    return out
