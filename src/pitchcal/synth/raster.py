"""Rasterisation primitives shared by every layer of the synthetic renderer (numpy + OpenCV).

Per-pixel world viewing rays of the full camera model (distortion included), bilinear texture lookups at float
coordinates, and world polygons projected to the fixed-point image polygons that ``cv2.fillPoly`` takes. The
ground (:mod:`pitchcal.synth.ground`), the background (:mod:`pitchcal.synth.background`) and the objects
(:mod:`pitchcal.synth.goals`, :mod:`pitchcal.synth.figures`) are all built on these, so they live apart from
any one of them.
"""

from __future__ import annotations

import cv2
import numpy as np

from pitchcal.camera import Camera

FloatArray = np.ndarray

FIXED_SHIFT = 4  # fixed-point bits of the polygon vertices given to OpenCV
FIXED_ONE = 1 << FIXED_SHIFT
COORD_LIMIT = 1.0e5  # px; polygons reaching farther are dropped (they touch the camera's near field)


def world_rays(camera: Camera, w: int, h: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(H, W) float32 world ray directions (not normalised; the camera-frame z component is 1)."""
    u = np.arange(w, dtype=np.float64)
    v = np.arange(h, dtype=np.float64)
    r = camera.rotation.astype(np.float32)
    xn: np.ndarray
    yn: np.ndarray
    if not camera.has_distortion:
        xn = ((u - camera.cx) / camera.fx).astype(np.float32)[None, :]
        yn = ((v - camera.cy) / camera.fy).astype(np.float32)[:, None]
    else:
        step = 8
        gu = np.arange(0, w - 1 + step, step, dtype=np.float64)
        gv = np.arange(0, h - 1 + step, step, dtype=np.float64)
        uu, vv = np.meshgrid(gu, gv)
        xy_d = np.column_stack([(uu.ravel() - camera.cx) / camera.fx, (vv.ravel() - camera.cy) / camera.fy])
        xy = camera.undistort_normalised(xy_d).astype(np.float32).reshape(len(gv), len(gu), 2)
        mx = np.broadcast_to((u / step).astype(np.float32)[None, :], (h, w))
        my = np.broadcast_to((v / step).astype(np.float32)[:, None], (h, w))
        full = cv2.remap(
            xy,
            np.ascontiguousarray(mx),
            np.ascontiguousarray(my),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        xn, yn = full[..., 0], full[..., 1]
    dx = r[0, 0] * xn + r[1, 0] * yn + r[2, 0]
    dy = r[0, 1] * xn + r[1, 1] * yn + r[2, 1]
    dz = r[0, 2] * xn + r[1, 2] * yn + r[2, 2]
    return (np.broadcast_to(dx, (h, w)), np.broadcast_to(dy, (h, w)), np.broadcast_to(dz, (h, w)))


def sample_texture(texture: np.ndarray, mx: FloatArray, my: FloatArray, wrap: bool = True) -> np.ndarray:
    """Bilinear texture lookup at arbitrary-shaped float32 coordinates (1-D inputs allowed)."""
    shape = mx.shape
    if mx.ndim != 2:
        n = mx.size
        cols = 1024
        rows = max(1, -(-n // cols))
        pad = rows * cols - n
        mx = np.concatenate([mx.ravel(), np.zeros(pad, np.float32)]).reshape(rows, cols)
        my = np.concatenate([my.ravel(), np.zeros(pad, np.float32)]).reshape(rows, cols)
        out = cv2.remap(
            texture, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP if wrap else cv2.BORDER_REPLICATE
        )
        out = out.reshape(rows * cols, *texture.shape[2:])[:n]
        return out.reshape(*shape, *texture.shape[2:])
    return cv2.remap(
        texture, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP if wrap else cv2.BORDER_REPLICATE
    )


def wrap_coord(x: FloatArray, period: float) -> FloatArray:
    """Texture coordinates as float32 for a wrapping lookup.

    ``cv2.remap`` wraps by itself but stores integer texel positions in int16, so coordinates are reduced
    modulo the period only when they could leave [-32767, 32767] (never for the grass textures, whose ground
    coordinates stay within a few thousand texels).
    """
    x = np.asarray(x, dtype=np.float32)
    if x.size and float(np.max(np.abs(x))) > 30000.0:
        x = np.mod(x, np.float32(period)).astype(np.float32)
    return x


def project_polys(
    camera: Camera, polys: np.ndarray, scale: float = 1.0, min_depth: float = 0.05
) -> list[np.ndarray]:
    """(P, V, 3) world polygons -> fixed-point int32 (V, 2) image polygons at ``scale`` x resolution.

    Polygons with a vertex behind (or at less than ``min_depth`` from) the camera, or too far off the image,
    are dropped; so are polygons entirely outside the image.
    """
    if len(polys) == 0:
        return []
    p, v = polys.shape[:2]
    flat = polys.reshape(-1, 3)
    depth = camera.world_to_camera(flat)[:, 2].reshape(p, v)
    uv, _ = camera.project(flat)
    uv = ((uv + 0.5) * scale - 0.5).reshape(p, v, 2)
    w, h = 2 * camera.cx * scale, 2 * camera.cy * scale
    with np.errstate(invalid="ignore"):
        ok = np.all(depth > min_depth, axis=1) & np.all(np.isfinite(uv), axis=(1, 2))
        ok &= np.all(np.abs(uv) < COORD_LIMIT, axis=(1, 2))
        finite = np.nan_to_num(uv, nan=0.0, posinf=0.0, neginf=0.0)
        lo, hi = finite.min(axis=1), finite.max(axis=1)
        ok &= (hi[:, 0] >= -1) & (lo[:, 0] <= w) & (hi[:, 1] >= -1) & (lo[:, 1] <= h)
    fixed = np.round(uv[ok] * FIXED_ONE).astype(np.int32)
    return list(fixed)


def split_project(
    camera: Camera, world: np.ndarray, offsets: tuple[int, ...], min_depth: float = 0.5
) -> list[np.ndarray | None]:
    """Project (V, 3) world vertices once and split them into fixed-point polygons (None when unusable)."""
    depth = camera.world_to_camera(world)[:, 2]
    uv, _ = camera.project(world)
    out: list[np.ndarray | None] = []
    fixed = np.round(np.nan_to_num(uv, nan=0.0, posinf=0.0, neginf=0.0) * FIXED_ONE).astype(np.int64)
    good = (depth > min_depth) & np.all(np.abs(np.nan_to_num(uv, nan=np.inf)) < COORD_LIMIT, axis=1)
    for a, b in zip(offsets[:-1], offsets[1:], strict=True):
        out.append(fixed[a:b].astype(np.int32) if good[a:b].all() else None)
    return out


def pad_polys(polys: list[np.ndarray]) -> np.ndarray:
    """Polygons of different vertex counts -> one (P, Vmax, 3) array (the last vertex repeated)."""
    if not polys:
        return np.zeros((0, 4, 3))
    vmax = max(len(p) for p in polys)
    return np.stack([np.concatenate([p, np.repeat(p[-1:], vmax - len(p), axis=0)]) for p in polys])


def fill_polys(
    img: np.ndarray, polys: list[np.ndarray], colour: tuple[int, ...] | int, aa: bool = True
) -> None:
    """Fill fixed-point polygons into ``img`` in place (anti-aliased unless ``aa`` is False)."""
    if polys:
        cv2.fillPoly(img, polys, colour, lineType=cv2.LINE_AA if aa else cv2.LINE_8, shift=FIXED_SHIFT)
