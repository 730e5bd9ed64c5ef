"""What the broadcast chain adds on top of the rendered scene: floodlight flares, the score overlay and the
camera's image effects (colour grading, vignette, blur, motion blur, sensor noise, JPEG artefacts).

They act on the finished uint8 image, not on the scene, so they are kept apart from the geometry. Only
:func:`camera_effects` draws from the frame's random stream (the sensor-noise offsets); the overlay's look
comes from its own style seed.
"""

from __future__ import annotations

import cv2
import numpy as np

from pitchcal.camera import Camera
from pitchcal.synth import _textures as tex
from pitchcal.synth.raster import FloatArray
from pitchcal.synth.scene import Scene


def draw_overlay(img: np.ndarray, occ: np.ndarray, overlay: tuple[int, int]) -> None:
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


def camera_effects(image: np.ndarray, scene: Scene, rng: np.random.Generator) -> np.ndarray:
    """The camera's image effects on the finished frame; the only user of ``rng`` (sensor-noise offsets)."""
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


def draw_flares(img: np.ndarray, camera: Camera, scene: Scene) -> None:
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
