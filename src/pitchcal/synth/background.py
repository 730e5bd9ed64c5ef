"""What the synthetic camera sees beyond the floor: advertising boards, stand walls, stands, facades and sky.

Rays that miss the floor (pitch plus surround up to the advertising boards) are intersected with the stadium's
surfaces on the four sides, nearest first; each hit is coloured from its texture (boards, crowd) or a flat
colour, the sky by a gradient with elevation. All of it is smooth, so :func:`background_image` evaluates it at
half resolution and upsamples.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from pitchcal.camera import Camera
from pitchcal.pitch import Pitch
from pitchcal.synth import _textures as tex
from pitchcal.synth.raster import FloatArray, sample_texture, world_rays, wrap_coord
from pitchcal.synth.scene import Scene

_SKY, _BOARD, _WALL, _STAND, _FACADE, _SURROUND = range(6)


def _nearest_surface(
    scene: Scene,
    camera: Camera,
    d: tuple[FloatArray, FloatArray, FloatArray],
    t_ground: FloatArray,
    hit_ground: FloatArray,
    bx: float,
    by: float,
) -> tuple[np.ndarray, FloatArray, FloatArray]:
    """What each ray meets first beyond the floor (boards, walls, stands, facades on the four sides; the
    surround; else the sky) -> ``(kind (N,) int8, u, v)``, ``u, v`` the surface coordinates (m) of the hit."""
    dx, dy, dz = d
    n = dx.shape[0]
    c = camera.position.astype(np.float64)
    z0 = float(c[2])
    best = np.full(n, np.inf, np.float32)
    kind = np.full(n, _SKY, np.int8)
    cu = np.zeros(n, np.float32)
    cv = np.zeros(n, np.float32)

    def take(t: FloatArray, valid: FloatArray, k: int, u: FloatArray | float, v: FloatArray | float) -> None:
        nonlocal best, kind, cu, cv
        better = valid & (t < best) & (t > 0)
        best = np.where(better, t, best)
        kind = np.where(better, np.int8(k), kind)
        cu = np.where(better, u, cu).astype(np.float32, copy=False)
        cv = np.where(better, v, cv).astype(np.float32, copy=False)

    take(t_ground, hit_ground, _SURROUND, 0.0, 0.0)
    ta = math.tan(math.radians(scene.stand_angle_deg))
    ca = math.cos(math.radians(scene.stand_angle_deg))
    gap, front, top = scene.stand_gap_m, scene.stand_front_m, scene.stand_top_m
    q_back_rel = gap + (top - front) / ta
    dirs = (dx, dy)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for axis, sign, b, other in (
            (0, -1.0, bx, by),
            (0, 1.0, bx, by),
            (1, -1.0, by, bx),
            (1, 1.0, by, bx),
        ):
            qc = sign * float(c[axis])
            if qc >= b:  # the camera is beyond this side: its stand is behind or below the camera
                continue
            qd = sign * dirs[axis]
            latc, latd = float(c[1 - axis]), dirs[1 - axis]
            read = sign if axis == 0 else -sign  # text reads left to right as seen from the pitch
            side_off = 50.0 * (2 * axis + (sign > 0))
            pos = qd > 1e-6
            # advertising boards: vertical plane q = b, 0 <= height <= board height
            t = (b - qc) / qd
            hgt = -(z0 + t * dz)
            lat = latc + t * latd
            take(
                t,
                pos & (hgt >= 0) & (hgt <= scene.board_height_m) & (np.abs(lat) <= other),
                _BOARD,
                read * lat + side_off,
                hgt,
            )
            # stand front wall: q = b + gap
            t = (b + gap - qc) / qd
            hgt = -(z0 + t * dz)
            lat = latc + t * latd
            take(t, pos & (hgt >= 0) & (hgt <= front) & (np.abs(lat) <= other + gap), _WALL, lat, hgt)
            # stands: height = front + (q - b - gap) tan(angle)
            t = (-z0 - front - (qc - b - gap) * ta) / (dz + qd * ta)
            q = qc + t * qd
            hgt = -(z0 + t * dz)
            lat = latc + t * latd
            ok = (q >= b + gap) & (hgt <= top) & (np.abs(lat) - other <= q - b)
            take(t, ok, _STAND, read * lat + side_off, (q - b - gap) / ca)
            # facade above the stands
            t = (b + q_back_rel - qc) / qd
            hgt = -(z0 + t * dz)
            lat = latc + t * latd
            ok = pos & (hgt >= top) & (hgt <= top + scene.facade_m) & (np.abs(lat) - other <= q_back_rel)
            take(t, ok, _FACADE, lat, hgt - top)
    return kind, cu, cv


def _surface_colours(
    scene: Scene,
    d: tuple[FloatArray, FloatArray, FloatArray],
    kind: np.ndarray,
    cu: FloatArray,
    cv: FloatArray,
) -> np.ndarray:
    """(N, 3) float32 colours of :func:`_nearest_surface`'s hits: the textures sampled at their coordinates."""
    dx, dy, dz = d
    top = scene.stand_top_m
    ca = math.cos(math.radians(scene.stand_angle_deg))
    out = np.empty((len(kind), 3), np.float32)
    # sky: gradient with elevation
    norm = np.sqrt(dx * dx + dy * dy + dz * dz)
    elev = np.clip(-dz / norm * 2.5, 0.0, 1.0)[:, None]
    sky = (
        np.asarray(scene.sky_horizon_bgr, np.float32) * (1 - elev)
        + np.asarray(scene.sky_zenith_bgr, np.float32) * elev
    )
    m = kind == _SKY
    out[m] = sky[m]
    m = kind == _BOARD
    if m.any():
        board = tex.boards()[scene.board_tile]
        bw, bh = board.shape[1], board.shape[0]
        mx = wrap_coord((cu[m] + scene.board_offset_m) * tex.BOARD_PX_PER_M, bw)
        my = np.clip((1.0 - cv[m] / scene.board_height_m) * (bh - 1), 0, bh - 1).astype(np.float32)
        out[m] = sample_texture(board, mx, my, wrap=True).astype(np.float32)
    m = kind == _STAND
    if m.any():
        crowd = tex.crowd()
        cw, chh = crowd.shape[1], crowd.shape[0]
        mx = wrap_coord((cu[m] + scene.crowd_offset[0]) * tex.CROWD_PX_PER_M, cw)
        my = wrap_coord((cv[m] + scene.crowd_offset[1]) * tex.CROWD_PX_PER_M, chh)
        col = sample_texture(crowd, mx, my, wrap=True).astype(np.float32)
        shade = (1.0 - 0.35 * np.clip(cv[m] * ca / max(top, 1.0), 0, 1))[:, None]
        out[m] = col * np.asarray(scene.crowd_tint, np.float32) * shade
    m = kind == _WALL
    out[m] = np.asarray(scene.wall_bgr, np.float32)
    m = kind == _FACADE
    if m.any():
        stripes = (1.0 + 0.15 * np.sign(np.sin(cu[m] * 0.8)))[:, None]
        out[m] = np.asarray(scene.facade_bgr, np.float32) * stripes
    m = kind == _SURROUND
    out[m] = np.asarray(scene.surround_bgr, np.float32)
    return out


def background_image(
    scene: Scene, camera: Camera, w: int, h: int, bx: float, by: float, pitch: Pitch
) -> np.ndarray:
    """(H, W, 3) float32 colours of what lies beyond the floor, computed at half resolution and upsampled."""
    wl, hl_ = max(2, (w + 1) // 2), max(2, (h + 1) // 2)
    low = camera.rescaled((wl, hl_), from_wh=(w, h))
    dx, dy, dz = (np.ascontiguousarray(a).ravel() for a in world_rays(low, wl, hl_))
    z0 = float(camera.position[2])
    down = dz > 1e-6
    t = np.float32(-z0) / np.maximum(dz, np.float32(1e-6))
    gx = camera.position[0] + t * dx
    gy = camera.position[1] + t * dy
    floor = down & (np.abs(gx) < bx) & (np.abs(gy) < by)
    # keep a one-pixel band of floor pixels so that the upsampled edge has colour on both sides
    fl = floor.reshape(hl_, wl).astype(np.uint8)
    need = np.flatnonzero(cv2.erode(fl, np.ones((3, 3), np.uint8)).ravel() == 0)
    out = np.zeros((hl_ * wl, 3), np.float32)
    if need.size:
        d = (dx[need], dy[need], dz[need])
        kind, cu, cv = _nearest_surface(scene, camera, d, t[need], down[need] & ~floor[need], bx, by)
        out[need] = _surface_colours(scene, d, kind, cu, cv)
    return cv2.resize(out.reshape(hl_, wl, 3), (w, h), interpolation=cv2.INTER_LINEAR)
