"""The goals of a synthetic frame: 12 cm posts and crossbar drawn as cylinders, and the net behind them.

The frame's bars are also the source of the goals' cast shadows (:func:`goal_parts`, used by
:mod:`pitchcal.synth.figures`); the net is a cached set of world polylines whose thread spacing is quantised
by the goal's distance, so a far net reads as a haze.
"""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np

from pitchcal.camera import Camera
from pitchcal.pitch import Pitch
from pitchcal.synth.raster import COORD_LIMIT, FIXED_ONE, FIXED_SHIFT, FloatArray, fill_polys, project_polys
from pitchcal.synth.scene import Scene

POST_RADIUS_M = 0.06


def _cylinder(camera: Camera, a: FloatArray, b: FloatArray, radius: float, n: int = 6) -> np.ndarray:
    """(2n, 3) world outline of a cylinder's silhouette from a to b as seen from the camera."""
    ts = np.linspace(0.0, 1.0, n)
    axis = b - a
    pts = a[None, :] + ts[:, None] * axis[None, :]
    view = pts - camera.position[None, :]
    side = np.cross(axis[None, :], view)
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    return np.concatenate([pts + radius * side, (pts - radius * side)[::-1]])


def goal_parts(pitch: Pitch, s: float) -> tuple[list[tuple[FloatArray, FloatArray]], float, float]:
    """The goal frame on side ``s``: (posts and crossbar as (start, end) world points, half width, height)."""
    hl, gy, gh = pitch.length / 2, pitch.goal_width / 2, pitch.goal_height
    x = s * hl
    bars = [
        (np.array([x, -gy, 0.0]), np.array([x, -gy, -gh - POST_RADIUS_M])),
        (np.array([x, gy, 0.0]), np.array([x, gy, -gh - POST_RADIUS_M])),
        (np.array([x, -gy - POST_RADIUS_M, -gh]), np.array([x, gy + POST_RADIUS_M, -gh])),
    ]
    return bars, gy, gh


def _net_lines(dt: float, db: float, pitch: Pitch, s: float, spacing: float) -> list[np.ndarray]:
    """World polylines (each (K, 3)) of the goal net behind goal side ``s`` (-1 left, +1 right).

    ``dt``, ``db``: how far the net reaches behind the goal line at the crossbar and on the ground (metres).
    """
    hl, gy, gh = pitch.length / 2, pitch.goal_width / 2, pitch.goal_height
    lines: list[np.ndarray] = []
    ys = np.arange(-gy, gy + 1e-6, spacing)
    # top: from the crossbar back to depth dt at the crossbar height
    for xd in np.arange(0.0, dt + 1e-6, spacing):
        lines.append(np.array([[s * (hl + xd), -gy, -gh], [s * (hl + xd), gy, -gh]]))
    for y in ys:
        lines.append(np.array([[s * hl, y, -gh], [s * (hl + dt), y, -gh], [s * (hl + db), y, 0.0]]))
    # back: from (dt, -gh) to (db, 0)
    back_len = math.hypot(db - dt, gh)
    for tau in np.arange(0.0, 1.0 + 1e-6, spacing / back_len):
        xx, zz = s * (hl + dt + tau * (db - dt)), -gh * (1 - tau)
        lines.append(np.array([[xx, -gy, zz], [xx, gy, zz]]))
    # sides: vertical and horizontal threads of the quad (0,-gh) (dt,-gh) (db,0) (0,0)
    for y in (-gy, gy):
        for xd in np.arange(spacing, db + 1e-6, spacing):
            z_top = -gh if xd <= dt else -gh * (1 - (xd - dt) / max(db - dt, 1e-6))
            lines.append(np.array([[s * (hl + xd), y, z_top], [s * (hl + xd), y, 0.0]]))
        for zz in np.arange(-gh + spacing, 0.0, spacing):
            tau = 1 + zz / gh
            lines.append(np.array([[s * hl, y, zz], [s * (hl + dt + tau * (db - dt)), y, zz]]))
    return lines


def _goal_in_view(camera: Camera, pitch: Pitch, s: float, depth_m: float, w: int, h: int) -> bool:
    """Whether the goal box (frame and net) on side ``s`` can touch the image (a conservative test)."""
    hl, gy, gh = pitch.length / 2, pitch.goal_width / 2 + 0.2, pitch.goal_height + 0.2
    xs = (s * (hl - 0.2), s * (hl + depth_m + 0.2))
    corners = np.array([[x, y, z] for x in xs for y in (-gy, gy) for z in (0.2, -gh)])
    depth = camera.world_to_camera(corners)[:, 2]
    if np.all(depth <= 0.5):
        return False
    if np.any(depth <= 0.5):
        return True  # straddles the camera plane: let the per-polygon tests decide
    uv, _ = camera.project(corners)
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    return bool(hi[0] >= 0 and lo[0] <= w and hi[1] >= 0 and lo[1] <= h)


@lru_cache(maxsize=64)
def _net_points(
    pitch: Pitch, s: float, depth_top: float, depth_bottom: float, spacing: float
) -> tuple[np.ndarray, tuple[int, ...]]:
    """The net's polylines concatenated: (P, 3) world points and the offsets of each polyline."""
    lines = _net_lines(depth_top, depth_bottom, pitch, s, spacing)
    offsets = tuple(int(x) for x in np.cumsum([0] + [len(ln) for ln in lines]))
    pts = np.concatenate(lines)
    pts.setflags(write=False)
    return pts, offsets


def draw_goal(
    img: np.ndarray, camera: Camera, scene: Scene, pitch: Pitch, s: float, dist: float, f: float
) -> None:
    """Draw the net and the frame of the goal on side ``s`` onto ``img`` (``dist`` m away, focal ``f`` px)."""
    h, w = img.shape[:2]
    if not _goal_in_view(camera, pitch, s, scene.net_depth_bottom_m, w, h):
        return
    px_per_m = f / max(dist, 1e-3)
    # net threads at least ~3.5 px apart (a far net reads as a haze); quantised so the geometry is cached
    spacing = 0.12 * 1.25 ** max(0, math.ceil(math.log(max(3.5 / px_per_m, 0.12) / 0.12, 1.25)))
    allp, offsets = _net_points(pitch, s, scene.net_depth_top_m, scene.net_depth_bottom_m, round(spacing, 6))
    depth = camera.world_to_camera(allp)[:, 2]
    uv, _ = camera.project(allp)
    good = (depth > 0.5) & np.all(np.abs(np.nan_to_num(uv, nan=np.inf)) < COORD_LIMIT, axis=1)
    fixed = np.round(np.where(good[:, None], uv, 0.0) * FIXED_ONE).astype(np.int32)
    polys = [fixed[a:b] for a, b in zip(offsets[:-1], offsets[1:], strict=True) if good[a:b].all()]
    if polys and good.any():
        lo = np.floor(np.maximum(uv[good].min(axis=0) - 2, 0)).astype(int)
        hi = np.ceil(np.minimum(uv[good].max(axis=0) + 2, [w - 1, h - 1])).astype(int)
        if np.all(hi > lo):
            x0, y0, x1, y1 = lo[0], lo[1], hi[0] + 1, hi[1] + 1
            layer = np.zeros((y1 - y0, x1 - x0), np.uint8)
            off = np.array([x0, y0], np.int32) * FIXED_ONE
            cv2.polylines(layer, [p - off for p in polys], False, 255, 1, cv2.LINE_AA, FIXED_SHIFT)
            a = layer.astype(np.float32)[..., None] * (scene.net_alpha / 255.0)
            roi = img[y0:y1, x0:x1].astype(np.float32)
            img[y0:y1, x0:x1] = (roi + a * (np.asarray(scene.net_bgr, np.float32) - roi)).astype(np.uint8)
    bars, _, _ = goal_parts(pitch, s)
    outlines = [_cylinder(camera, a, b, POST_RADIUS_M) for a, b in bars]
    cores = [_cylinder(camera, a, b, POST_RADIUS_M * 0.45) for a, b in bars]
    fill_polys(img, project_polys(camera, np.stack(outlines), 1.0, min_depth=0.5), (200, 200, 200))
    fill_polys(img, project_polys(camera, np.stack(cores), 1.0, min_depth=0.5), (250, 250, 250))
