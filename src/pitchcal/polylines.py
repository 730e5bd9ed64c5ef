"""Projected pitch markings exactly as the SoccerNet metric draws them (``get_polylines`` of the official kit).

Every consumer that must agree with the metric (the evaluator, the annotator simulation, the synthetic-frame
writer, overlays) uses this one function, so "a class is in view" means the same thing everywhere.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import numpy.typing as npt

from pitchcal.camera import Camera
from pitchcal.geometry.projection import BEHIND_EPS, camera_frame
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
    marking_index: npt.NDArray[np.int64]  # (P,) index into ``markings`` of each sample
    sample_index: npt.NDArray[np.int64]  # (P,) index of each sample within its marking
    hull: FloatArray  # (len(markings), 4, 3) points whose convex hull holds each marking (a segment's ends
    # twice, a circle's bounding square)


@lru_cache(maxsize=8)
def sampled_pitch(
    pitch: Pitch = SOCCERNET_PITCH, dist: float = METRIC_DIST_M, dist_circles: float = METRIC_DIST_CIRCLES_M
) -> SampledPitch:
    polys = pitch.sample_polylines(dist, dist_circles)
    markings = tuple(polys)
    sizes = [len(polys[m]) for m in markings]
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    pts = np.concatenate([polys[m] for m in markings])
    marking_index = np.repeat(np.arange(len(markings), dtype=np.int64), sizes)
    sample_index = np.arange(len(pts), dtype=np.int64) - offsets[marking_index]
    hull = np.empty((len(markings), 4, 3))
    for k, m in enumerate(markings):
        if m in pitch.segments:
            a, b = pitch.segments[m]
            hull[k] = (a, b, a, b)
        else:
            c = pitch.circles[m]
            (x, y), r = c.centre, c.radius
            hull[k] = ((x - r, y - r, 0), (x + r, y - r, 0), (x - r, y + r, 0), (x + r, y + r, 0))
    for a in (pts, offsets, marking_index, sample_index, hull):
        a.setflags(write=False)
    return SampledPitch(markings, pts, offsets, marking_index, sample_index, hull)


@dataclass(frozen=True)
class PackedPolylines:
    """The metric polylines of one camera, concatenated (what :func:`project_polylines` returns, packed).

    Attributes:
        markings: the visible markings, in sampling order (a subset of the pitch's markings).
        points: (V, 2) float64 pixels, the polylines one after the other.
        offsets: (len(markings) + 1,) int64; polyline ``k`` is ``points[offsets[k]:offsets[k + 1]]``.
        marking_index: (len(markings),) int64 index of each marking in the sampled pitch's ``markings``.
    """

    markings: tuple[Marking, ...]
    points: FloatArray
    offsets: npt.NDArray[np.int64]
    marking_index: npt.NDArray[np.int64]

    def as_dict(self) -> dict[Marking, FloatArray]:
        return {m: self.points[self.offsets[k] : self.offsets[k + 1]] for k, m in enumerate(self.markings)}


def metric_pixels(camera: Camera, points: FloatArray) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Project world points with the official ``project_point`` arithmetic.

    The distorted normalised coordinates are float32 (``distort`` returns ``np.float32``) and, under NumPy's
    promotion rules (NEP 50, NumPy >= 2), ``x * fx + cx`` of a float32 scalar and Python floats stays float32;
    the pixel values are therefore float32 numbers held in float64, as the official code computes them.

    Args:
        camera: the camera. points: (P, 3) world metres.

    Returns:
        ``(uv, in_front)``: (P, 2) float64 pixels (NaN behind the camera), (P,) bool depth > ``BEHIND_EPS``.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    pc, in_front = camera_frame(pts, camera.rotation, camera.position)
    uv = np.full((len(pc), 2), np.nan)
    uv[in_front] = _pixels(camera, pc[in_front])
    return uv, in_front


def _pixels(camera: Camera, pc: FloatArray) -> FloatArray:
    """(N, 3) camera-frame points in front of the camera -> (N, 2) pixels, official float32 arithmetic."""
    xy = pc[:, :2] / pc[:, 2:3]
    if camera.has_distortion:
        xy = camera.distort_normalised(xy)
    f = np.array([camera.fx, camera.fy], dtype=np.float32)
    c = np.array([camera.cx, camera.cy], dtype=np.float32)
    return (xy.astype(np.float32) * f + c).astype(np.float64)


def project_polylines_packed(
    camera: Camera,
    image_wh: tuple[int, int] = (960, 540),
    pitch: Pitch = SOCCERNET_PITCH,
    dist: float = METRIC_DIST_M,
    dist_circles: float = METRIC_DIST_CIRCLES_M,
) -> PackedPolylines:
    """:func:`project_polylines`, vectorised over all markings at once and returned packed."""
    return project_polylines_batch([camera], image_wh, pitch, dist, dist_circles)[0]


def project_polylines_batch(
    cameras: Sequence[Camera],
    image_wh: tuple[int, int] = (960, 540),
    pitch: Pitch = SOCCERNET_PITCH,
    dist: float = METRIC_DIST_M,
    dist_circles: float = METRIC_DIST_CIRCLES_M,
) -> list[PackedPolylines]:
    """:func:`project_polylines_packed` for many cameras in one vectorised pass (the same values per camera).

    The walk of every marking of every camera runs at once: a sample's "marking" is (camera, marking), so the
    walk's state never crosses from one camera or marking to the next.
    """
    sp = sampled_pitch(pitch, dist, dist_circles)
    n_cam, n_pts, n_mark = len(cameras), len(sp.points), len(sp.markings)
    if n_cam == 0:
        return []
    rot = np.stack([c.rotation for c in cameras])  # (B, 3, 3)
    pos = np.stack([c.position for c in cameras])  # (B, 3)
    pc, front = camera_frame(sp.points, rot, pos)  # (B, P, 3); the walk only ever looks at samples in front
    skip = _unseen_markings(cameras, sp, rot, pos, image_wh)
    if skip.any():
        front &= ~skip[:, sp.marking_index]
    fidx = np.flatnonzero(front.reshape(-1))
    cam_of = fidx // n_pts
    pcf = pc.reshape(-1, 3)[fidx]
    xy = pcf[:, :2] / pcf[:, 2:3]
    for b in [b for b, c in enumerate(cameras) if c.has_distortion]:
        sel = cam_of == b
        xy[sel] = cameras[b].distort_normalised(xy[sel])
    # the official float32 arithmetic (see metric_pixels), per camera
    f = np.array([[c.fx, c.fy] for c in cameras], dtype=np.float32)
    c0 = np.array([[c.cx, c.cy] for c in cameras], dtype=np.float32)
    uv = (xy.astype(np.float32) * f[cam_of] + c0[cam_of]).astype(np.float64)
    cls = cam_of * n_mark + sp.marking_index[fidx - cam_of * n_pts]  # (camera, marking), non-decreasing
    w, h = image_wh
    u, v = uv[:, 0], uv[:, 1]
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    n = len(fidx)
    same_prev = np.zeros(n, dtype=bool)  # a previous in-front sample of the same marking exists (`prev`)
    np.equal(cls[1:], cls[:-1], out=same_prev[1:])
    prev_inside = np.zeros(n, dtype=bool)  # the walk's `in_img` state
    np.logical_and(inside[:-1], same_prev[1:], out=prev_inside[1:])
    # entry needs `i > 0` and a real `prev` (with prev = (0,0,0) the official line is null: nothing added)
    trans = np.flatnonzero((inside & same_prev) != prev_inside)  # entries (in, not in_img) and exits
    if len(trans):
        # slot 2k: the border point added at sample k (if any); slot 2k + 1: sample k itself if inside
        keep = np.zeros((n, 2), dtype=bool)
        keep[:, 1] = inside
        slots = np.empty((n, 2, 2))
        slots[:, 1] = uv
        keep[trans, 0], slots[trans, 0] = _border_points(uv[trans], uv[trans - 1], w, h)[::-1]
        flat = keep.reshape(-1)
        points = slots.reshape(-1, 2)[flat]
        point_cls = np.repeat(cls, 2)[flat]
    else:
        points, point_cls = uv[inside], cls[inside]
    counts = np.bincount(point_cls, minlength=n_cam * n_mark).reshape(n_cam, n_mark)
    starts = np.zeros(n_cam + 1, dtype=np.int64)
    np.cumsum(counts.sum(axis=1), out=starts[1:])
    out = []
    for b in range(n_cam):
        seen = np.flatnonzero(counts[b])  # border points only come with inside samples of the same marking
        offsets = np.zeros(len(seen) + 1, dtype=np.int64)
        np.cumsum(counts[b, seen], out=offsets[1:])
        out.append(
            PackedPolylines(
                tuple(sp.markings[k] for k in seen.tolist()), points[starts[b] : starts[b + 1]], offsets, seen
            )
        )
    return out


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
    all pieces of a class are concatenated into one polyline. Pixels are computed with the official float32
    arithmetic (:func:`metric_pixels`).

    Args:
        camera: the camera, in pixels of ``image_wh``.
        image_wh: (W, H) of the evaluation.

    Returns:
        marking -> (N, 2) float64 pixels, only for markings with at least one sample inside the image.
    """
    return project_polylines_packed(camera, image_wh, pitch, dist, dist_circles).as_dict()


CULL_MARGIN_PX = 1.0
"""Slack of the cull test, far above the float32 rounding of pixels near the image (1e-4 px)."""


def _unseen_markings(
    cameras: Sequence[Camera],
    sp: SampledPitch,
    rot: FloatArray,
    pos: FloatArray,
    image_wh: tuple[int, int],
) -> npt.NDArray[np.bool_]:
    """(B, M) markings that provably have no sample in the image, so their walk can be skipped.

    Only for cameras without distortion: a marking whose hull (segment ends, circle's bounding square) lies
    wholly in front of the camera projects inside the projection of that hull, a convex polygon within the
    bounding box of the projected hull points; if that box misses the image (with a margin), no sample can be in
    the image and the marking is not predicted. Anything else is walked.
    """
    plain = np.array([not c.has_distortion for c in cameras])
    skip = np.zeros((len(cameras), len(sp.markings)), dtype=bool)
    if not plain.any():
        return skip
    hc, hull_front = camera_frame(sp.hull.reshape(-1, 3), rot, pos, min_depth=BEHIND_EPS + 1e-6)  # (B, 4M, 3)
    z = hc[:, :, 2]
    f = np.array([[c.fx, c.fy, c.cx, c.cy] for c in cameras])
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (f[:, 0:1] * hc[:, :, 0] / z + f[:, 2:3]).reshape(len(cameras), -1, 4)
        v = (f[:, 1:2] * hc[:, :, 1] / z + f[:, 3:4]).reshape(len(cameras), -1, 4)
    in_front = hull_front.reshape(len(cameras), -1, 4).all(axis=2)  # all four, as min(z) > the depth
    w, h = image_wh
    m = CULL_MARGIN_PX
    away = (u.max(axis=2) < -m) | (u.min(axis=2) > w + m) | (v.max(axis=2) < -m) | (v.min(axis=2) > h + m)
    skip[:] = plain[:, None] & in_front & away
    return skip


def _border_points(
    ext: FloatArray, prev: FloatArray, w: int, h: int
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Per (ext, prev) pair, the in-image border intersection closest to ext, as the kit computes it.

    The arithmetic is the official one operation for operation (``np.cross`` of homogeneous points, then of
    the line with the four border lines, then the division by the third coordinate), written out so that it
    runs vectorised without ``np.cross``'s per-call overhead; the results are bit-identical.

    Args:
        ext, prev: (T, 2) pixels of the current and the previous sample.

    Returns:
        ``(points, ok)``: (T, 2) pixels and (T,) bool, False where no intersection lies in the image.
    """
    u, v = ext[:, 0:1], ext[:, 1:2]
    pu, pv = prev[:, 0:1], prev[:, 1:2]
    # line = ext x prev with ext = (u, v, 1), prev = (pu, pv, 1)
    l0 = v * 1.0 - 1.0 * pv
    l1 = 1.0 * pu - u * 1.0
    l2 = u * pv - v * pu
    # intersection = line x side for the sides x = 0, x = W-1, y = 0, y = H-1
    s0, s1, s2 = _SIDES[0], _SIDES[1], _SIDES[2] - np.array([0.0, w, 0.0, h])
    i0 = l1 * s2 - l2 * s1
    i1 = l2 * s0 - l0 * s2
    i2 = l0 * s1 - l1 * s0
    with np.errstate(divide="ignore", invalid="ignore"):
        x, y = i0 / i2, i1 / i2
        ok = (x >= 0) & (x < w) & (y >= 0) & (y < h)
        d = np.sqrt((x - u) * (x - u) + (y - v) * (y - v))
    d[~ok] = np.inf
    best = np.argmin(d, axis=1)
    rows = np.arange(len(ext))
    return np.column_stack([x[rows, best], y[rows, best]]), ok.any(axis=1)


# the border lines (a, b, c) of a*x + b*y + c = 0 as (1, 0, 0), (1, 0, 1-W), (0, 1, 0), (0, 1, 1-H); the
# W, H parts of c are subtracted per call (the official `-width + 1` is an exact integer)
_SIDES = np.array([[1.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 1.0], [0.0, 1.0, 0.0, 1.0]])
