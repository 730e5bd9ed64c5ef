"""Projected pitch markings exactly as the SoccerNet metric draws them (``get_polylines`` of the official kit).

Every consumer that must agree with the metric (the evaluator, the annotator simulation, the synthetic-frame
writer, overlays) uses this one function, so "a class is in view" means the same thing everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from pitchcal.camera import Camera
from pitchcal.pitch import SOCCERNET_PITCH, Marking, Pitch

FloatArray = np.ndarray  # float64; shapes are given in docstrings

METRIC_DIST_M = 0.9
"""Sample spacing of straight markings used by the metric (``sampling_factor=0.9``)."""
METRIC_DIST_CIRCLES_M = 0.2
"""Sample spacing of circles used by the metric (the default, never overridden)."""


@dataclass(frozen=True)
class SampledPitch:
    """All metric samples of a pitch concatenated, for one vectorised projection per camera."""

    markings: tuple[Marking, ...]
    points: FloatArray  # (P, 3)
    offsets: npt.NDArray[np.int64]  # (len(markings) + 1,)


@lru_cache(maxsize=8)
def sampled_pitch(
    pitch: Pitch = SOCCERNET_PITCH, dist: float = METRIC_DIST_M, dist_circles: float = METRIC_DIST_CIRCLES_M
) -> SampledPitch:
    polys = pitch.sample_polylines(dist, dist_circles)
    markings = tuple(polys)
    sizes = [len(polys[m]) for m in markings]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    pts = np.concatenate([polys[m] for m in markings])
    pts.setflags(write=False)
    return SampledPitch(markings, pts, offsets)


def project_polylines(
    camera: Camera,
    image_wh: tuple[int, int] = (960, 540),
    pitch: Pitch = SOCCERNET_PITCH,
    dist: float = METRIC_DIST_M,
    dist_circles: float = METRIC_DIST_CIRCLES_M,
) -> dict[Marking, FloatArray]:
    """The in-image polyline of every marking the camera sees, by the metric's rules.

    Rules (``../shared/docs/soccernet-metric.md`` §d.1): samples behind the camera are skipped without
    touching the walk's state; a sample is inside when ``0 <= u < W and 0 <= v < H``; entering or leaving
    the image adds the intersection of the infinite line through the two projected samples with the border
    lines ``x = 0, x = W−1, y = 0, y = H−1`` that lies in the image and is closest to the current sample;
    all pieces of a class are concatenated into one polyline. Normalised coordinates are rounded to float32
    as the official ``distort`` does.

    Args:
        camera: the camera, in pixels of ``image_wh``.
        image_wh: (W, H) of the evaluation.

    Returns:
        marking -> (N, 2) float64 pixels, only for markings with at least one sample inside the image.
    """
    sp = sampled_pitch(pitch, dist, dist_circles)
    uv_all, front_all = camera.project(sp.points, official_rounding=True)
    w, h = image_wh
    out: dict[Marking, FloatArray] = {}
    for k, marking in enumerate(sp.markings):
        a, b = sp.offsets[k], sp.offsets[k + 1]
        front = front_all[a:b]
        if not front.any():
            continue
        idx = np.flatnonzero(front)  # original sample indices of the points in front
        uv = uv_all[a:b][idx]
        inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        if not inside.any():
            continue
        prev_inside = np.concatenate([[False], inside[:-1]])
        has_prev = np.arange(len(idx)) > 0
        entry = inside & ~prev_inside & (idx > 0) & has_prev
        exits = ~inside & prev_inside
        if not entry.any() and not exits.any():
            out[marking] = uv[inside]
            continue
        pieces: list[FloatArray] = []
        trans = np.flatnonzero(entry | exits)
        borders = _border_points(uv[trans], uv[trans - 1], w, h)
        last: int = 0
        for t, bp in zip(trans, borders, strict=True):
            keep = np.flatnonzero(inside[last:t]) + last
            pieces.append(uv[keep])
            if bp is not None:
                pieces.append(bp[None])
            last = int(t)
        keep = np.flatnonzero(inside[last:]) + last
        pieces.append(uv[keep])
        out[marking] = np.concatenate(pieces)
    return out


def _border_points(ext: FloatArray, prev: FloatArray, w: int, h: int) -> list[FloatArray | None]:
    """For each (ext, prev) pair, the in-image border intersection closest to ext (or None), as the kit."""
    e = np.column_stack([ext, np.ones(len(ext))])
    p = np.column_stack([prev, np.ones(len(prev))])
    lines = np.cross(e, p)  # (T, 3)
    sides = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, -w + 1.0], [0.0, 1.0, 0.0], [0.0, 1.0, -h + 1.0]])
    inter = np.cross(lines[:, None, :], sides[None, :, :])  # (T, 4, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = inter[..., :2] / inter[..., 2:3]
    ok = (xy[..., 0] >= 0) & (xy[..., 0] < w) & (xy[..., 1] >= 0) & (xy[..., 1] < h)
    d = np.linalg.norm(xy - ext[:, None, :], axis=-1)
    d[~ok] = np.inf
    out: list[FloatArray | None] = []
    for i in range(len(ext)):
        if not ok[i].any():
            out.append(None)
        else:
            out.append(xy[i, int(np.argmin(d[i]))])
    return out
