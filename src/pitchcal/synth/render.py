"""Vectorised renderer of broadcast-like frames for a known camera (numpy + OpenCV, no torch).

Per pixel, the viewing ray of the full camera model (distortion included: the normalised coordinates of a coarse
pixel grid are undistorted exactly and interpolated) meets the ground plane; grass colour, mowing stripes, texture
and shadows are functions of that ground point, so they are fixed to the pitch, not to the image. Rays that miss
the floor (pitch plus surround up to the advertising boards) hit, nearest first, the boards, the stand front, the
stands (a crowd texture on a slope) or a facade, else the sky. Markings are 12 cm wide polygons of the pitch model
projected with the camera (dense pieces, so distortion bends them) and filled on a supersampled mask, which gives
exact anti-aliased coverage; paint wear comes from a texture in ground coordinates. Goals (12 cm cylinders and a
net), players and referees (upright, perspective-correct figures standing on their ground point, with cast
shadows), the ball and a score overlay are drawn far to near. Then colour grading, vignette, blur, motion blur,
sensor noise and JPEG artefacts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from pitchcal.camera import Camera
from pitchcal.pitch import SOCCERNET_PITCH, Pitch, Plane
from pitchcal.synth import _textures as tex
from pitchcal.synth.scene import Person, Scene

FloatArray = np.ndarray

__all__ = ["Rendered", "render_camera"]

_SHIFT = 4  # fixed-point bits of the polygon vertices given to OpenCV
_ONE = 1 << _SHIFT
_COORD_LIMIT = 1.0e5  # px; polygons reaching farther are dropped (they touch the camera's near field)
_POST_RADIUS_M = 0.06


@dataclass
class Rendered:
    """A rendered frame.

    Attributes:
        image: (H, W, 3) uint8 BGR.
        occlusion: (H, W) bool, True where a player, referee, the ball or a screen overlay hides the pitch.
    """

    image: np.ndarray
    occlusion: np.ndarray


# ---------------------------------------------------------------------------------------------- geometry
def _rays(camera: Camera, w: int, h: int) -> tuple[FloatArray, FloatArray, FloatArray]:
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


def _sample(texture: np.ndarray, mx: FloatArray, my: FloatArray, wrap: bool = True) -> np.ndarray:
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


def _wrap_coord(x: FloatArray, period: float) -> FloatArray:
    """Texture coordinates as float32 for a wrapping lookup.

    ``cv2.remap`` wraps by itself but stores integer texel positions in int16, so coordinates are reduced
    modulo the period only when they could leave [-32767, 32767] (never for the grass textures, whose ground
    coordinates stay within a few thousand texels).
    """
    x = np.asarray(x, dtype=np.float32)
    if x.size and float(np.max(np.abs(x))) > 30000.0:
        x = np.mod(x, np.float32(period)).astype(np.float32)
    return x


@lru_cache(maxsize=4)
def _marking_polygons(pitch: Pitch, half_width: float) -> tuple[np.ndarray, np.ndarray]:
    """Ground markings as world polygons: (Q, 4, 3) quads (<= 1 m pieces) and (D, 12, 3) discs (spots)."""
    quads: list[np.ndarray] = []
    for marking, (a, b) in pitch.segments.items():
        if pitch.marking_plane(marking) is not Plane.GROUND:
            continue
        length = float(np.linalg.norm(b - a))
        n = max(1, math.ceil(length / 1.0))
        d = (b - a) / length
        perp = np.array([-d[1], d[0], 0.0]) * half_width
        ts = np.linspace(0.0, 1.0, n + 1)
        # extend the ends by half a width so that corners are closed
        p = a[None, :] + (ts[:, None] * (length + 2 * half_width) - half_width) * d[None, :]
        for i in range(n):
            quads.append(np.stack([p[i] + perp, p[i + 1] + perp, p[i + 1] - perp, p[i] - perp]))
    for c in pitch.circles.values():
        span = c.to_angle - c.from_angle
        n = max(4, math.ceil(c.radius * span / 0.5))
        ang = np.linspace(c.from_angle, c.to_angle, n + 1)
        outer = np.stack(
            [
                c.centre[0] + (c.radius + half_width) * np.cos(ang),
                c.centre[1] + (c.radius + half_width) * np.sin(ang),
                np.zeros_like(ang),
            ],
            axis=-1,
        )
        inner = np.stack(
            [
                c.centre[0] + (c.radius - half_width) * np.cos(ang),
                c.centre[1] + (c.radius - half_width) * np.sin(ang),
                np.zeros_like(ang),
            ],
            axis=-1,
        )
        for i in range(n):
            quads.append(np.stack([outer[i], outer[i + 1], inner[i + 1], inner[i]]))
    hl = pitch.length / 2
    spots = [(0.0, 0.0), (-(hl - pitch.penalty_mark_distance), 0.0), (hl - pitch.penalty_mark_distance, 0.0)]
    ang = np.linspace(0, 2 * math.pi, 12, endpoint=False)
    discs = [
        np.stack([x + 0.11 * np.cos(ang), y + 0.11 * np.sin(ang), np.zeros(12)], axis=-1) for x, y in spots
    ]
    return np.asarray(quads), np.asarray(discs)


def _project_polys(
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
        ok &= np.all(np.abs(uv) < _COORD_LIMIT, axis=(1, 2))
        finite = np.nan_to_num(uv, nan=0.0, posinf=0.0, neginf=0.0)
        lo, hi = finite.min(axis=1), finite.max(axis=1)
        ok &= (hi[:, 0] >= -1) & (lo[:, 0] <= w) & (hi[:, 1] >= -1) & (lo[:, 1] <= h)
    fixed = np.round(uv[ok] * _ONE).astype(np.int32)
    return list(fixed)


# ---------------------------------------------------------------------------------------------- background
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
    scene: Scene, d: tuple[FloatArray, FloatArray, FloatArray], kind: np.ndarray, cu: FloatArray, cv: FloatArray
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
        mx = _wrap_coord((cu[m] + scene.board_offset_m) * tex.BOARD_PX_PER_M, bw)
        my = np.clip((1.0 - cv[m] / scene.board_height_m) * (bh - 1), 0, bh - 1).astype(np.float32)
        out[m] = _sample(board, mx, my, wrap=True).astype(np.float32)
    m = kind == _STAND
    if m.any():
        crowd = tex.crowd()
        cw, chh = crowd.shape[1], crowd.shape[0]
        mx = _wrap_coord((cu[m] + scene.crowd_offset[0]) * tex.CROWD_PX_PER_M, cw)
        my = _wrap_coord((cv[m] + scene.crowd_offset[1]) * tex.CROWD_PX_PER_M, chh)
        col = _sample(crowd, mx, my, wrap=True).astype(np.float32)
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


# ---------------------------------------------------------------------------------------------- objects
def _cylinder(camera: Camera, a: FloatArray, b: FloatArray, radius: float, n: int = 6) -> np.ndarray:
    """(2n, 3) world outline of a cylinder's silhouette from a to b as seen from the camera."""
    ts = np.linspace(0.0, 1.0, n)
    axis = b - a
    pts = a[None, :] + ts[:, None] * axis[None, :]
    view = pts - camera.position[None, :]
    side = np.cross(axis[None, :], view)
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    return np.concatenate([pts + radius * side, (pts - radius * side)[::-1]])


def _goal_parts(pitch: Pitch, s: float) -> tuple[list[tuple[FloatArray, FloatArray]], float, float]:
    hl, gy, gh = pitch.length / 2, pitch.goal_width / 2, pitch.goal_height
    x = s * hl
    bars = [
        (np.array([x, -gy, 0.0]), np.array([x, -gy, -gh - _POST_RADIUS_M])),
        (np.array([x, gy, 0.0]), np.array([x, gy, -gh - _POST_RADIUS_M])),
        (np.array([x, -gy - _POST_RADIUS_M, -gh]), np.array([x, gy + _POST_RADIUS_M, -gh])),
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


def _light_shadow(points: FloatArray, light: tuple[float, float, float]) -> FloatArray:
    """(N, 3) world points -> (N, 3) their shadows on the ground along the light's direction of travel."""
    lz = max(light[2], 0.15)
    hgt = -points[:, 2:3]
    out = points + hgt / lz * np.asarray(light)[None, :]
    out[:, 2] = 0.0
    return out


@dataclass(frozen=True)
class _Figure:
    """A figure's polygons in its own upright plane: (V, 2) (lateral u, height h) metres, split by offsets."""

    uh: np.ndarray
    offsets: tuple[int, ...]
    colours: tuple[tuple[int, int, int], ...]
    body: tuple[bool, ...]  # parts that cast a shadow and hide the pitch


def _scaled(c: tuple[int, int, int], k: float) -> tuple[int, int, int]:
    return (int(c[0] * k), int(c[1] * k), int(c[2] * k))


@lru_cache(maxsize=4096)
def _figure(
    p: Person,
    kit_shirt: tuple[int, int, int],
    kit_shorts: tuple[int, int, int],
    kit_socks: tuple[int, int, int],
) -> _Figure:
    hgt = p.height
    parts: list[tuple[list[tuple[float, float]], tuple[int, int, int], bool]] = []
    hip_h, ankle_h = 0.52 * hgt, 0.05 * hgt
    for side, fx in ((-1.0, -p.stride / 2), (1.0, p.stride / 2)):
        hip_u = side * 0.09

        def leg(t: float, wd: float, hip_u: float = hip_u, fx: float = fx) -> list[tuple[float, float]]:
            cu, ch = hip_u + t * (fx - hip_u), hip_h + t * (ankle_h - hip_h)
            return [(cu - wd, ch), (cu + wd, ch)]

        l0, l1 = leg(0.0, 0.08), leg(1.0, 0.045)
        parts.append(([l0[0], l0[1], l1[1], l1[0]], p.skin, True))
        s0, s1 = leg(0.55, 0.06), leg(1.0, 0.048)
        parts.append(([s0[0], s0[1], s1[1], s1[0]], kit_socks, False))
        parts.append(
            (
                [
                    (fx - 0.06, 0.0),
                    (fx + 0.09, 0.0),
                    (fx + 0.07, ankle_h + 0.02),
                    (fx - 0.05, ankle_h + 0.02),
                ],
                (25, 25, 25),
                True,
            )
        )
    parts.append(
        ([(-0.19, 0.57 * hgt), (0.19, 0.57 * hgt), (0.21, 0.42 * hgt), (-0.21, 0.42 * hgt)], kit_shorts, True)
    )
    for side, sw in ((-1.0, p.arm_swing[0]), (1.0, p.arm_swing[1])):
        sh = (side * 0.2, 0.8 * hgt)
        ln = 0.38 * hgt
        hand = (sh[0] + side * 0.05 + ln * math.sin(sw), sh[1] - ln * math.cos(sw))

        def arm(
            t: float, wd: float, sh: tuple[float, float] = sh, hand: tuple[float, float] = hand
        ) -> list[tuple[float, float]]:
            cu, ch = sh[0] + t * (hand[0] - sh[0]), sh[1] + t * (hand[1] - sh[1])
            return [(cu - wd, ch), (cu + wd, ch)]

        a0, a1, a2 = arm(0.0, 0.05), arm(0.4, 0.045), arm(1.0, 0.035)
        parts.append(([a1[0], a1[1], a2[1], a2[0]], p.skin, True))
        parts.append(([a0[0], a0[1], a1[1], a1[0]], kit_shirt, True))
    torso = [
        (-0.16, 0.83 * hgt),
        (0.16, 0.83 * hgt),
        (0.21, 0.8 * hgt),
        (0.17, 0.55 * hgt),
        (-0.17, 0.55 * hgt),
        (-0.21, 0.8 * hgt),
    ]
    parts.append((torso, kit_shirt, True))
    parts.append(
        (
            [(0.0, 0.83 * hgt), (0.16, 0.83 * hgt), (0.21, 0.8 * hgt), (0.17, 0.55 * hgt), (0.0, 0.55 * hgt)],
            _scaled(kit_shirt, 0.72),
            False,
        )
    )
    parts.append(
        (
            [(-0.045, 0.81 * hgt), (0.045, 0.81 * hgt), (0.045, 0.88 * hgt), (-0.045, 0.88 * hgt)],
            p.skin,
            False,
        )
    )
    ang = np.linspace(0, 2 * math.pi, 12, endpoint=False)
    parts.append(([(0.095 * math.cos(a), 0.93 * hgt + 0.115 * math.sin(a)) for a in ang], p.skin, True))
    hair_ang = np.linspace(0.15, math.pi - 0.15, 8)
    parts.append(([(0.1 * math.cos(a), 0.935 * hgt + 0.125 * math.sin(a)) for a in hair_ang], p.hair, False))
    uh = np.array([v for poly, _, _ in parts for v in poly], dtype=np.float64)
    uh[:, 0] += p.lean * uh[:, 1]
    offsets = tuple(int(x) for x in np.cumsum([0] + [len(poly) for poly, _, _ in parts]))
    return _Figure(uh, offsets, tuple(c for _, c, _ in parts), tuple(b for _, _, b in parts))


def _figures_world(camera: Camera, scene: Scene) -> list[tuple[Person, _Figure, np.ndarray]]:
    """People likely in view with their figure and (V, 3) world vertices (facing the camera)."""
    if not scene.people:
        return []
    feet = np.array([[*p.xy, 0.0] for p in scene.people])
    heads = feet + np.array([0.0, 0.0, -2.0])
    uvf, okf = camera.project(feet)
    uvh, okh = camera.project(heads)
    w, h = 2 * camera.cx, 2 * camera.cy
    out = []
    light = np.asarray(scene.lights[0])
    for i, p in enumerate(scene.people):
        if not (okf[i] and okh[i]):
            continue
        lo = np.minimum(uvf[i], uvh[i])
        hi = np.maximum(uvf[i], uvh[i])
        size = hi[1] - lo[1] + 1.0
        if hi[0] + size < 0 or lo[0] - size > w or hi[1] + size < 0 or lo[1] - size > h:
            continue
        kit = scene.kits[p.kit]
        fig = _figure(p, kit.shirt, kit.shorts, kit.socks)
        foot = feet[i]
        v = foot - camera.position
        e = np.array([-v[1], v[0], 0.0])
        e /= max(float(np.linalg.norm(e)), 1e-9)
        if float(e @ light) > 0:  # darken the half away from the light: mirror the lateral axis
            e = -e
        world = foot[None, :] + fig.uh[:, :1] * e[None, :] + np.outer(-fig.uh[:, 1], [0.0, 0.0, 1.0])
        out.append((p, fig, world))
    return out


def _fill(img: np.ndarray, polys: list[np.ndarray], colour: tuple[int, ...] | int, aa: bool = True) -> None:
    if polys:
        cv2.fillPoly(img, polys, colour, lineType=cv2.LINE_AA if aa else cv2.LINE_8, shift=_SHIFT)


def _depth_sorted(camera: Camera, scene: Scene, pitch: Pitch) -> list[tuple[float, str, object]]:
    """Goals, people and the ball as (distance, kind, object), far to near (the painter's order)."""
    items: list[tuple[float, str, object]] = []
    for s in (-1.0, 1.0):
        centre = np.array([s * pitch.length / 2, 0.0, -1.2])
        items.append((float(np.linalg.norm(centre - camera.position)), "goal", s))
    for p in scene.people:
        items.append((float(np.linalg.norm(np.array([*p.xy, -0.9]) - camera.position)), "person", p))
    if scene.ball is not None:
        items.append(
            (float(np.linalg.norm(np.array([*scene.ball, -0.11]) - camera.position)), "ball", scene.ball)
        )
    items.sort(key=lambda it: -it[0])
    return items


def _ball_outline(camera: Camera, xy: tuple[float, float], radius: float = 0.11) -> np.ndarray:
    """(12, 3) world outline of the ball (a disc facing the camera)."""
    c = np.array([xy[0], xy[1], -radius])
    v = c - camera.position
    e1 = np.array([-v[1], v[0], 0.0])
    e1 /= max(np.linalg.norm(e1), 1e-9)
    e2 = np.cross(v / np.linalg.norm(v), e1)
    ang = np.linspace(0, 2 * math.pi, 12, endpoint=False)
    return c + radius * (np.cos(ang)[:, None] * e1 + np.sin(ang)[:, None] * e2)


def _split_project(
    camera: Camera, world: np.ndarray, offsets: tuple[int, ...], min_depth: float = 0.5
) -> list[np.ndarray | None]:
    """Project (V, 3) world vertices once and split them into fixed-point polygons (None when unusable)."""
    depth = camera.world_to_camera(world)[:, 2]
    uv, _ = camera.project(world)
    out: list[np.ndarray | None] = []
    fixed = np.round(np.nan_to_num(uv, nan=0.0, posinf=0.0, neginf=0.0) * _ONE).astype(np.int64)
    good = (depth > min_depth) & np.all(np.abs(np.nan_to_num(uv, nan=np.inf)) < _COORD_LIMIT, axis=1)
    for a, b in zip(offsets[:-1], offsets[1:], strict=True):
        out.append(fixed[a:b].astype(np.int32) if good[a:b].all() else None)
    return out


def _draw_shadows(
    masks: list[np.ndarray],
    camera: Camera,
    scene: Scene,
    pitch: Pitch,
    figures: list[tuple[Person, _Figure, np.ndarray]],
) -> None:
    """Cast shadows of people, goal frames and the ball on the ground, one (H, W) uint8 mask per light."""
    for light, mask in zip(scene.lights, masks, strict=True):
        polys: list[np.ndarray] = []
        for _, fig, world in figures:
            sh = _light_shadow(world, light)
            polys += [
                sh[a:b]
                for a, b, body in zip(fig.offsets[:-1], fig.offsets[1:], fig.body, strict=True)
                if body
            ]
        for s in (-1.0, 1.0):
            bars, _, _ = _goal_parts(pitch, s)
            for a, b in bars:
                sa, sb = _light_shadow(np.stack([a, b]), light)
                d = sb - sa
                nrm = np.array([-d[1], d[0], 0.0])
                nrm = nrm / max(float(np.linalg.norm(nrm)), 1e-9) * _POST_RADIUS_M
                polys.append(np.stack([sa + nrm, sb + nrm, sb - nrm, sa - nrm]))
        if scene.ball is not None:
            polys.append(_light_shadow(_ball_outline(camera, scene.ball), light))
        _fill(mask, _project_polys(camera, _pad_polys(polys), 1.0), 255)


def _draw_objects(
    img: np.ndarray,
    occ: np.ndarray,
    camera: Camera,
    scene: Scene,
    pitch: Pitch,
    figures: list[tuple[Person, _Figure, np.ndarray]],
) -> None:
    """Goals, people and the ball far to near on ``img``; people and the ball also into ``occ`` (1 = hidden)."""
    by_person = {id(p): (fig, world) for p, fig, world in figures}
    for dist, kind, obj in _depth_sorted(camera, scene, pitch):
        if kind == "goal":
            _draw_goal(img, camera, scene, pitch, float(obj), dist, camera.fx)  # type: ignore[arg-type]
        elif kind == "person":
            if id(obj) not in by_person:
                continue
            fig, world = by_person[id(obj)]
            polys = _split_project(camera, world, fig.offsets)
            for poly, colour, body in zip(polys, fig.colours, fig.body, strict=True):
                if poly is None:
                    continue
                cv2.fillPoly(img, [poly], colour, lineType=cv2.LINE_AA, shift=_SHIFT)
                if body:
                    cv2.fillPoly(occ, [poly], 1, lineType=cv2.LINE_8, shift=_SHIFT)
        else:
            proj = _project_polys(camera, _ball_outline(camera, obj)[None], 1.0, min_depth=0.5)  # type: ignore[arg-type]
            _fill(img, proj, (240, 240, 240))
            _fill(occ, proj, 1, aa=False)


def _pad_polys(polys: list[np.ndarray]) -> np.ndarray:
    """Polygons of different vertex counts -> one (P, Vmax, 3) array (the last vertex repeated)."""
    if not polys:
        return np.zeros((0, 4, 3))
    vmax = max(len(p) for p in polys)
    return np.stack([np.concatenate([p, np.repeat(p[-1:], vmax - len(p), axis=0)]) for p in polys])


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


def _draw_goal(
    img: np.ndarray, camera: Camera, scene: Scene, pitch: Pitch, s: float, dist: float, f: float
) -> None:
    h, w = img.shape[:2]
    if not _goal_in_view(camera, pitch, s, scene.net_depth_bottom_m, w, h):
        return
    px_per_m = f / max(dist, 1e-3)
    # net threads at least ~3.5 px apart (a far net reads as a haze); quantised so the geometry is cached
    spacing = 0.12 * 1.25 ** max(0, math.ceil(math.log(max(3.5 / px_per_m, 0.12) / 0.12, 1.25)))
    allp, offsets = _net_points(pitch, s, scene.net_depth_top_m, scene.net_depth_bottom_m, round(spacing, 6))
    depth = camera.world_to_camera(allp)[:, 2]
    uv, _ = camera.project(allp)
    good = (depth > 0.5) & np.all(np.abs(np.nan_to_num(uv, nan=np.inf)) < _COORD_LIMIT, axis=1)
    fixed = np.round(np.where(good[:, None], uv, 0.0) * _ONE).astype(np.int32)
    polys = [fixed[a:b] for a, b in zip(offsets[:-1], offsets[1:], strict=True) if good[a:b].all()]
    if polys and good.any():
        lo = np.floor(np.maximum(uv[good].min(axis=0) - 2, 0)).astype(int)
        hi = np.ceil(np.minimum(uv[good].max(axis=0) + 2, [w - 1, h - 1])).astype(int)
        if np.all(hi > lo):
            x0, y0, x1, y1 = lo[0], lo[1], hi[0] + 1, hi[1] + 1
            layer = np.zeros((y1 - y0, x1 - x0), np.uint8)
            off = np.array([x0, y0], np.int32) * _ONE
            cv2.polylines(layer, [p - off for p in polys], False, 255, 1, cv2.LINE_AA, _SHIFT)
            a = layer.astype(np.float32)[..., None] * (scene.net_alpha / 255.0)
            roi = img[y0:y1, x0:x1].astype(np.float32)
            img[y0:y1, x0:x1] = (roi + a * (np.asarray(scene.net_bgr, np.float32) - roi)).astype(np.uint8)
    bars, _, _ = _goal_parts(pitch, s)
    outlines = [_cylinder(camera, a, b, _POST_RADIUS_M) for a, b in bars]
    cores = [_cylinder(camera, a, b, _POST_RADIUS_M * 0.45) for a, b in bars]
    _fill(img, _project_polys(camera, np.stack(outlines), 1.0, min_depth=0.5), (200, 200, 200))
    _fill(img, _project_polys(camera, np.stack(cores), 1.0, min_depth=0.5), (250, 250, 250))


def _draw_overlay(img: np.ndarray, occ: np.ndarray, overlay: tuple[int, int]) -> None:
    """A broadcast score bug in a top corner (an occluder like on TV)."""
    h, w = img.shape[:2]
    corner, style = overlay
    rng = np.random.default_rng(style)
    bw, bh = int(w * rng.uniform(0.16, 0.26)), int(h * rng.uniform(0.045, 0.07))
    x0 = int(w * 0.03) if corner == 0 else w - int(w * 0.03) - bw
    y0 = int(h * rng.uniform(0.03, 0.06))
    col = tuple(int(v) for v in rng.integers(10, 90, 3))
    cv2.rectangle(img, (x0, y0), (x0 + bw, y0 + bh), col, -1)
    cv2.rectangle(
        img, (x0 + bw // 3, y0), (x0 + 2 * bw // 3, y0 + bh), tuple(min(255, c + 60) for c in col), -1
    )
    letters = "ABCDEFGHIJKLMNOPRSTUVWZ"
    t1 = "".join(letters[int(i)] for i in rng.integers(len(letters), size=3))
    t2 = "".join(letters[int(i)] for i in rng.integers(len(letters), size=3))
    text = f"{t1} {int(rng.integers(4))}-{int(rng.integers(4))} {t2}"
    scale = bh / 40.0
    cv2.putText(
        img,
        text,
        (x0 + 4, y0 + int(bh * 0.72)),
        cv2.FONT_HERSHEY_SIMPLEX,
        scale,
        (245, 245, 245),
        max(1, int(round(scale * 1.5))),
        cv2.LINE_AA,
    )
    occ[y0 : y0 + bh + 1, x0 : x0 + bw + 1] = 1


def _grade(img: np.ndarray, scene: Scene) -> np.ndarray:
    x = np.arange(256, dtype=np.float64) / 255.0
    lut = np.empty((256, 1, 3), np.uint8)
    for ch in range(3):
        y = (x**scene.gamma) * scene.gain_bgr[ch]
        y = (y - 0.5) * scene.contrast + 0.5
        lut[:, 0, ch] = np.clip(np.round(y * 255), 0, 255).astype(np.uint8)
    return cv2.LUT(img, lut)


def _effects(image: np.ndarray, scene: Scene, rng: np.random.Generator) -> np.ndarray:
    h, w = image.shape[:2]
    img: np.ndarray = image
    img = _grade(img, scene)
    if scene.vignette > 0:
        img = cv2.multiply(img, tex.vignette(w, h, scene.vignette), scale=1.0 / 255.0)
    if scene.blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), scene.blur_sigma * w / 960.0)
    if scene.motion_blur is not None:
        length = max(2, int(round(scene.motion_blur[0] * w / 960.0)))
        k: np.ndarray = np.zeros((length, length), np.float32)
        k[length // 2, :] = 1.0
        rot = cv2.getRotationMatrix2D(((length - 1) / 2, (length - 1) / 2), scene.motion_blur[1], 1.0)
        k = cv2.warpAffine(k, rot, (length, length))
        k = (k / max(float(k.sum()), 1e-6)).astype(np.float32)
        img = cv2.filter2D(img, -1, k)
    ox, oy = int(rng.integers(64)), int(rng.integers(64))
    if scene.noise_sigma > 0.3:
        noise = tex.sensor_noise(w, h)[oy : oy + h, ox : ox + w]
        gain = float(scene.noise_sigma / tex.NOISE_U8_SIGMA)
        img = cv2.addWeighted(img, 1.0, noise, gain, -128.0 * gain)
    if scene.jpeg_quality is not None:
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, scene.jpeg_quality])
        dec = cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else None
        if dec is not None:
            img = dec
    return img


# ---------------------------------------------------------------------------------------------- main
def _background_image(
    scene: Scene, camera: Camera, w: int, h: int, bx: float, by: float, pitch: Pitch
) -> np.ndarray:
    """(H, W, 3) float32 colours of what lies beyond the floor, computed at half resolution and upsampled."""
    wl, hl_ = max(2, (w + 1) // 2), max(2, (h + 1) // 2)
    low = camera.rescaled((wl, hl_), from_wh=(w, h))
    dx, dy, dz = (np.ascontiguousarray(a).ravel() for a in _rays(low, wl, hl_))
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


def _ground_luminance(
    scene: Scene, gx: FloatArray, gy: FloatArray, t: FloatArray, focal: float, pitch: Pitch
) -> FloatArray:
    """(H, W) float32 grass luminance factor: mowing stripes, fine texture, patchiness and a stand's shadow.

    All are smooth at a two-pixel scale, and texture lookups (``cv2.remap``) are the renderer's most expensive
    per-pixel operation, so they are evaluated on every second ground point (patchiness on every fourth) and
    upsampled bilinearly once.
    """
    h, w = gx.shape
    ox, oy = scene.texture_offset
    hx = np.ascontiguousarray(gx[::2, ::2])
    hy = np.ascontiguousarray(gy[::2, ::2])
    k = np.float32(math.pi / scene.stripe_width_m)
    if scene.stripe_axis == 0:
        s = np.sin((hx + np.float32(pitch.length / 2)) * k)
    elif scene.stripe_axis == 1:
        s = np.sin((hy + np.float32(pitch.width / 2)) * k)
    elif scene.stripe_axis == 2:
        s = np.sin((hx + np.float32(pitch.length / 2)) * k) * np.sin((hy + np.float32(pitch.width / 2)) * k)
    elif scene.stripe_axis == 3:  # rings around the centre spot
        s = np.sin(np.sqrt(hx * hx + hy * hy) * k)
    else:  # diagonal bands
        s = np.sin((hx + hy) * (k * np.float32(math.sqrt(0.5))))
    np.clip(s * np.float32(4.0), -1.0, 1.0, out=s)
    lum = np.float32(1.0) + np.float32(scene.stripe_contrast) * s
    if scene.light_falloff > 0:  # floodlights: brightest in the middle, dimmer towards the corners
        r2 = (hx * np.float32(1.0 / (pitch.length / 2 + 10))) ** 2 + (
            hy * np.float32(1.0 / (pitch.width / 2 + 10))
        ) ** 2
        lum *= np.float32(1.0) - np.float32(scene.light_falloff / 2) * np.minimum(r2, np.float32(3.0))
    fine = _sample(
        tex.grass_fine(),
        _wrap_coord((hx + ox) * np.float32(1.0 / 0.03), tex.NOISE_SIZE),
        _wrap_coord((hy + oy) * np.float32(1.0 / 0.03), tex.NOISE_SIZE),
    )
    # fade the fine texture where a pixel covers many texels (no mipmaps)
    footprint = np.ascontiguousarray(t[::2, ::2]) * np.float32(1.0 / (focal * 0.04))
    lum += np.float32(scene.grass_texture) * fine / (np.float32(1.0) + footprint)
    qx, qy = np.ascontiguousarray(gx[::4, ::4]), np.ascontiguousarray(gy[::4, ::4])
    coarse = _sample(
        tex.grass_coarse(),
        _wrap_coord((qx + oy) * np.float32(2.5), tex.NOISE_SIZE),
        _wrap_coord((qy + ox) * np.float32(2.5), tex.NOISE_SIZE),
    )
    lum += cv2.resize(
        coarse * np.float32(scene.grass_patchiness),
        (lum.shape[1], lum.shape[0]),
        interpolation=cv2.INTER_LINEAR,
    )
    if scene.half_shadow is not None:
        lum *= _half_shadow(scene, hx, hy)
    return cv2.resize(lum, (w, h), interpolation=cv2.INTER_LINEAR)


def _half_shadow(scene: Scene, x: FloatArray, y: FloatArray) -> FloatArray:
    """Brightness factor (same shape as x) of a stand's shadow over part of the pitch (1 = unshaded)."""
    if scene.half_shadow is None:
        return np.ones_like(x)
    a_, b_, c_ = scene.half_shadow
    val = x * np.float32(a_) + y * np.float32(b_) + np.float32(c_)
    return np.float32(1.0) - np.float32(scene.half_shadow_strength) * np.clip(val * 2.0 + 0.5, 0.0, 1.0)


def _shadow_factor(scene: Scene, values: np.ndarray) -> FloatArray:
    """Brightness factor of shadow-mask values (255 per light's full shadow; crossing shadows add up)."""
    f = np.float32(1.0) - values.astype(np.float32) * np.float32(scene.shadow_strength / 255.0)
    return np.maximum(f, np.float32(0.3))


def _add_blob(img: np.ndarray, u: float, v: float, radius: float, colour: FloatArray) -> None:
    """Add a soft Gaussian blob (``colour`` at its centre, BGR) to ``img`` in place, clipped to the image."""
    h, w = img.shape[:2]
    x0, x1 = max(0, int(u - 3 * radius)), min(w, int(u + 3 * radius) + 1)
    y0, y1 = max(0, int(v - 3 * radius)), min(h, int(v + 3 * radius) + 1)
    if x1 <= x0 or y1 <= y0:
        return
    gx = np.exp(-(((np.arange(x0, x1, dtype=np.float32) - u) / radius) ** 2) / 2)
    gy = np.exp(-(((np.arange(y0, y1, dtype=np.float32) - v) / radius) ** 2) / 2)
    g = gy[:, None, None] * gx[None, :, None] * colour.astype(np.float32)[None, None, :]
    roi = img[y0:y1, x0:x1]
    img[y0:y1, x0:x1] = cv2.convertScaleAbs(roi.astype(np.float32) + g)


def _draw_flares(img: np.ndarray, camera: Camera, scene: Scene) -> None:
    """Bloom around the floodlights in view and faint lens-flare ghosts mirrored through the image centre."""
    h, w = img.shape[:2]
    pts = np.asarray(scene.floodlights, np.float64)
    depth = camera.world_to_camera(pts)[:, 2]
    uv, _ = camera.project(pts)
    k = w / 960.0
    cx, cy = w / 2, h / 2
    for (u, v), d in zip(uv, depth, strict=True):
        if not (d > 1.0 and np.isfinite(u) and np.isfinite(v)):
            continue
        if not (-0.05 * w <= u <= 1.05 * w and -0.1 * h <= v <= 1.05 * h):
            continue
        a = scene.flare_strength
        _add_blob(img, float(u), float(v), 22.0 * k, np.array([210.0, 225.0, 235.0]) * a)  # halo
        _add_blob(img, float(u), float(v), 5.0 * k, np.array([255.0, 255.0, 255.0]) * a)  # lamp core
        for t, r, col in ((0.5, 10.0, (60.0, 90.0, 40.0)), (1.3, 16.0, (90.0, 40.0, 60.0))):
            gu, gv = cx + (cx - u) * t, cy + (cy - v) * t
            _add_blob(img, float(gu), float(gv), r * k, np.asarray(col) * a)


def _marking_coverage(camera: Camera, scene: Scene, pitch: Pitch, w: int, h: int, ss: int) -> np.ndarray:
    """(H, W) uint8 coverage (0..255) of the 12 cm markings: filled at ``ss`` x resolution, area-averaged.

    Only the band of rows the projected markings span is rasterised.
    """
    quads, discs = _marking_polygons(pitch, scene.line_half_width_m)
    polys = _project_polys(camera, quads, ss) + _project_polys(camera, discs, ss)
    cov = np.zeros((h, w), np.uint8)
    if not polys:
        return cov
    ys = np.concatenate([p[:, 1] for p in polys]) >> _SHIFT
    r0 = int(np.clip(ys.min(), 0, h * ss - 1)) // ss
    r1 = int(np.clip(ys.max(), 0, h * ss - 1)) // ss + 1
    hi = np.zeros(((r1 - r0) * ss, w * ss), np.uint8)
    off = np.array([0, r0 * ss * _ONE], np.int32)
    cv2.fillPoly(hi, [p - off for p in polys], 255, lineType=cv2.LINE_8, shift=_SHIFT)
    cov[r0:r1] = cv2.resize(hi, (w, r1 - r0), interpolation=cv2.INTER_AREA) if ss > 1 else hi
    return cov


def _shadow_mask(
    camera: Camera, scene: Scene, pitch: Pitch, figures: list[tuple[Person, _Figure, np.ndarray]], w: int, h: int
) -> np.ndarray:
    """(H, W) shadow mask of the figures, goal frames and ball: one per light, summed (uint16 for several lights),
    and blurred at night, where floodlights cast several soft shadows, darker where they cross."""
    masks = [np.zeros((h, w), np.uint8) for _ in scene.lights]
    _draw_shadows(masks, camera, scene, pitch, figures)
    shadow: np.ndarray = masks[0]
    if len(masks) > 1:
        shadow = masks[0].astype(np.uint16)
        for m in masks[1:]:
            shadow += m
    if scene.night and len(masks) > 1:
        shadow = cv2.GaussianBlur(shadow, (0, 0), 1.2 * w / 960.0)
    return shadow


def _paint_markings(
    img: np.ndarray,
    cov: np.ndarray,
    floor: np.ndarray,
    ground: tuple[FloatArray, FloatArray],
    shadow: np.ndarray,
    scene: Scene,
) -> None:
    """Blend the line colour into ``img`` (H, W, 3) in place by the markings' coverage ``cov`` on the floor, worn
    by a ground texture and shaded by the stand's shadow and the figures' shadows."""
    idx = np.flatnonzero(cov & floor.astype(np.uint8) * 255)
    if not idx.size:
        return
    gx, gy = ground
    a = cov.ravel()[idx].astype(np.float32) / 255.0
    wx, wy = gx.ravel()[idx], gy.ravel()[idx]
    ox, oy = scene.texture_offset
    worn = _sample(
        tex.wear(),
        _wrap_coord((wx + oy) * 5.0, tex.NOISE_SIZE),
        _wrap_coord((wy + ox) * 5.0, tex.NOISE_SIZE),
    )
    a *= 1.0 - np.float32(scene.line_wear) * worn
    light = _half_shadow(scene, wx, wy)
    light *= _shadow_factor(scene, shadow.ravel()[idx])
    flat = img.reshape(-1, 3)
    line = np.asarray(scene.line_bgr, np.float32)[None, :] * light[:, None]
    flat[idx] += a[:, None] * (line - flat[idx])


def render_camera(
    camera: Camera,
    scene: Scene,
    rng: np.random.Generator,
    image_wh: tuple[int, int] | None = None,
    supersample: int = 4,
    pitch: Pitch = SOCCERNET_PITCH,
) -> Rendered:
    """Render ``scene`` through ``camera``.

    Args:
        camera: the camera, in pixels of ``image_wh``.
        scene: stadium, people, light and effects (see :func:`pitchcal.synth.scene.sample_scene`).
        rng: random stream for per-frame noise (sensor-noise offsets).
        image_wh: (W, H); default the size implied by the principal point.
        supersample: marking coverage is rasterised at this factor and area-averaged (anti-aliasing).

    Returns:
        :class:`Rendered` with the (H, W, 3) uint8 BGR image and the (H, W) bool occlusion mask.
    """
    w, h = image_wh if image_wh is not None else camera.image_wh
    if w < 8 or h < 8:
        raise ValueError(f"image_wh must be at least 8 x 8, got {(w, h)}")
    dx, dy, dz = _rays(camera, w, h)
    x0, y0, z0 = (float(v) for v in camera.position)
    hl, hw = pitch.length / 2, pitch.width / 2
    bx, by = hl + scene.board_gap_ends_m, hw + scene.board_gap_sides_m
    down = dz > 1e-6
    t = np.float32(-z0) / np.maximum(dz, np.float32(1e-6))
    gx = x0 + t * dx
    gy = y0 + t * dy
    np.clip(gx, -600, 600, out=gx)  # beyond the floor only; keeps texture coordinates in remap's int16 range
    np.clip(gy, -600, 600, out=gy)
    floor = down & (np.abs(gx) < bx) & (np.abs(gy) < by)

    # ---- grass: stripes, texture, patchiness and a stand's shadow, in ground coordinates
    lum = _ground_luminance(scene, gx, gy, t, camera.fx, pitch)
    # cast shadows of the figures, goal frames and ball (one mask for all lights)
    figures = _figures_world(camera, scene)
    shadow = _shadow_mask(camera, scene, pitch, figures, w, h)
    sidx = np.flatnonzero(shadow)
    if sidx.size:
        lum_flat = lum.reshape(-1)
        lum_flat[sidx] *= _shadow_factor(scene, shadow.ravel()[sidx])
    img = lum[..., None] * np.asarray(scene.grass_bgr, np.float32)[None, None, :]

    # ---- markings: supersampled coverage of the projected 12 cm polygons, worn by a ground texture
    cov = _marking_coverage(camera, scene, pitch, w, h, max(1, int(supersample)))
    _paint_markings(img, cov, floor, (gx, gy), shadow, scene)

    # ---- rays missing the floor: boards, stands, facade, sky (at half resolution, upsampled)
    if not floor.all():
        bgimg = _background_image(scene, camera, w, h, bx, by, pitch)
        cv2.copyTo(bgimg, (~floor).astype(np.uint8), img)
    out = cv2.convertScaleAbs(img)  # saturating, rounding float -> uint8 (values are >= 0)

    # ---- goals, people, ball (far to near), screen overlay, then the camera's image effects
    occ = np.zeros((h, w), np.uint8)
    _draw_objects(out, occ, camera, scene, pitch, figures)
    if scene.floodlights:
        _draw_flares(out, camera, scene)
    if scene.overlay is not None:
        _draw_overlay(out, occ, scene.overlay)
    out = _effects(out, scene, rng)
    return Rendered(image=out, occlusion=occ.astype(bool))
