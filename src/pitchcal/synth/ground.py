"""The pitch surface of a synthetic frame: grass luminance and the painted markings, in ground coordinates.

Grass colour, mowing stripes, texture, patchiness and a stand's shadow are functions of the ground point
a pixel's ray meets, so they stay fixed to the pitch as the camera moves. Markings are 12 cm wide polygons of the
pitch model projected with the camera (dense pieces, so lens distortion bends them), filled on a supersampled
mask for exact anti-aliased coverage, and worn by a ground texture.
"""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np

from pitchcal.camera import Camera
from pitchcal.pitch import Pitch, Plane
from pitchcal.synth import _textures as tex
from pitchcal.synth.raster import (
    FIXED_ONE,
    FIXED_SHIFT,
    FloatArray,
    project_polys,
    sample_texture,
    wrap_coord,
)
from pitchcal.synth.scene import Scene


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


def ground_luminance(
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
    fine = sample_texture(
        tex.grass_fine(),
        wrap_coord((hx + ox) * np.float32(1.0 / 0.03), tex.NOISE_SIZE),
        wrap_coord((hy + oy) * np.float32(1.0 / 0.03), tex.NOISE_SIZE),
    )
    # fade the fine texture where a pixel covers many texels (no mipmaps)
    footprint = np.ascontiguousarray(t[::2, ::2]) * np.float32(1.0 / (focal * 0.04))
    lum += np.float32(scene.grass_texture) * fine / (np.float32(1.0) + footprint)
    qx, qy = np.ascontiguousarray(gx[::4, ::4]), np.ascontiguousarray(gy[::4, ::4])
    coarse = sample_texture(
        tex.grass_coarse(),
        wrap_coord((qx + oy) * np.float32(2.5), tex.NOISE_SIZE),
        wrap_coord((qy + ox) * np.float32(2.5), tex.NOISE_SIZE),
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


def shadow_factor(scene: Scene, values: np.ndarray) -> FloatArray:
    """Brightness factor of shadow-mask values (255 per light's full shadow; crossing shadows add up)."""
    f = np.float32(1.0) - values.astype(np.float32) * np.float32(scene.shadow_strength / 255.0)
    return np.maximum(f, np.float32(0.3))


def marking_coverage(camera: Camera, scene: Scene, pitch: Pitch, w: int, h: int, ss: int) -> np.ndarray:
    """(H, W) uint8 coverage (0..255) of the 12 cm markings: filled at ``ss`` x resolution, area-averaged.

    Only the band of rows the projected markings span is rasterised.
    """
    quads, discs = _marking_polygons(pitch, scene.line_half_width_m)
    polys = project_polys(camera, quads, ss) + project_polys(camera, discs, ss)
    cov = np.zeros((h, w), np.uint8)
    if not polys:
        return cov
    ys = np.concatenate([p[:, 1] for p in polys]) >> FIXED_SHIFT
    r0 = int(np.clip(ys.min(), 0, h * ss - 1)) // ss
    r1 = int(np.clip(ys.max(), 0, h * ss - 1)) // ss + 1
    hi = np.zeros(((r1 - r0) * ss, w * ss), np.uint8)
    off = np.array([0, r0 * ss * FIXED_ONE], np.int32)
    cv2.fillPoly(hi, [p - off for p in polys], 255, lineType=cv2.LINE_8, shift=FIXED_SHIFT)
    cov[r0:r1] = cv2.resize(hi, (w, r1 - r0), interpolation=cv2.INTER_AREA) if ss > 1 else hi
    return cov


def paint_markings(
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
    worn = sample_texture(
        tex.wear(),
        wrap_coord((wx + oy) * 5.0, tex.NOISE_SIZE),
        wrap_coord((wy + ox) * 5.0, tex.NOISE_SIZE),
    )
    a *= 1.0 - np.float32(scene.line_wear) * worn
    light = _half_shadow(scene, wx, wy)
    light *= shadow_factor(scene, shadow.ravel()[idx])
    flat = img.reshape(-1, 3)
    line = np.asarray(scene.line_bgr, np.float32)[None, :] * light[:, None]
    flat[idx] += a[:, None] * (line - flat[idx])
