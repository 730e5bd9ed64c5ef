"""Augmentations real broadcast footage needs and the paper lacks: geometry (scale, crop, aspect, rotation,
perspective), blur, JPEG, hue / saturation / white balance, occluding cut-outs and broadcast overlays.

Pure numpy/OpenCV functions of an image and its labels; :func:`pitchcal.train.data.augment` applies them with
the probabilities of :class:`pitchcal.train.data.AugmentConfig`. The geometric warp moves keypoints with the
image and clips line segments to the new frame (a plane homography maps segments to segments); points leaving
the frame stop being visible exactly as points outside a synthetic frame are. Occluders never change the labels:
a human labeller clicks a corner hidden by a player too, so the model must learn to infer it.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

__all__ = [
    "add_overlay",
    "apply_homography",
    "blur",
    "clip_segments",
    "cutouts",
    "hsv_jitter",
    "jpeg",
    "random_warp",
    "warp_image",
]


def random_warp(
    image_wh: tuple[int, int],
    rng: np.random.Generator,
    scale_range: tuple[float, float],
    aspect_jitter: float,
    rotation_deg: float,
    perspective: float,
) -> np.ndarray:
    """(3, 3) float64 homography from source to output pixels (same size): zoom ``s`` in ``scale_range``
    (``s`` > 1 crops), x/y aspect change ``exp(±aspect_jitter)``, rotation ``±rotation_deg`` about the centre,
    a crop centre anywhere the zoom allows, and each corner moved up to ``perspective`` of the frame size."""
    w, h = image_wh
    s = rng.uniform(*scale_range)
    a = math.exp(rng.uniform(-aspect_jitter, aspect_jitter))
    sx, sy = s * a, s / a
    th = math.radians(rng.uniform(-rotation_deg, rotation_deg))
    mx, my = max(0.0, w / 2 - w / (2 * sx)), max(0.0, h / 2 - h / (2 * sy))
    cx, cy = w / 2 + rng.uniform(-mx, mx), h / 2 + rng.uniform(-my, my)
    c, sn = math.cos(th), math.sin(th)
    to_origin = np.array([[1, 0, -cx], [0, 1, -cy], [0, 0, 1]], dtype=np.float64)
    rs = np.array([[c * sx, -sn * sy, 0], [sn * sx, c * sy, 0], [0, 0, 1]], dtype=np.float64)
    back = np.array([[1, 0, w / 2], [0, 1, h / 2], [0, 0, 1]], dtype=np.float64)
    affine = back @ rs @ to_origin
    if perspective <= 0:
        return affine
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], dtype=np.float32)
    moved = corners + (rng.uniform(-perspective, perspective, (4, 2)) * (w, h)).astype(np.float32)
    return cv2.getPerspectiveTransform(corners, moved).astype(np.float64) @ affine


def apply_homography(h: np.ndarray, points: np.ndarray) -> np.ndarray:
    """(..., 2) points through a homography; NaN stays NaN, points mapped to infinity become NaN."""
    p = np.asarray(points, dtype=np.float64)
    flat = p.reshape(-1, 2)
    hom = flat @ h[:, :2].T + h[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        out = hom[:, :2] / hom[:, 2:3]
    out[~(hom[:, 2] > 1e-9)] = np.nan
    return out.reshape(p.shape)


def clip_segments(segments: np.ndarray, image_wh: tuple[int, int]) -> np.ndarray:
    """(N, 2, 2) segments clipped to ``[0, W−1] x [0, H−1]`` (Liang–Barsky); NaN where nothing is inside."""
    w, h = image_wh
    out = np.full_like(segments, np.nan, dtype=np.float64)
    for i, (p, q) in enumerate(np.asarray(segments, dtype=np.float64)):
        if not (np.isfinite(p).all() and np.isfinite(q).all()):
            continue
        d = q - p
        t0, t1 = 0.0, 1.0
        ok = True
        for num, den in ((p[0], -d[0]), (w - 1 - p[0], d[0]), (p[1], -d[1]), (h - 1 - p[1], d[1])):
            if den == 0:
                if num < 0:
                    ok = False
                    break
                continue
            t = num / den
            if den < 0:
                t0 = max(t0, t)
            else:
                t1 = min(t1, t)
        if ok and t0 < t1:
            out[i] = (p + t0 * d, p + t1 * d)
    return out


def warp_image(image: np.ndarray, h: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """The image through ``h`` (same size); the uncovered border filled with one random dark colour."""
    fill = tuple(int(v) for v in rng.integers(0, 80, size=3))
    return cv2.warpPerspective(
        image, h, (image.shape[1], image.shape[0]), flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT, borderValue=fill,
    )  # fmt: skip


def blur(image: np.ndarray, rng: np.random.Generator, sigma_max: float) -> np.ndarray:
    """Gaussian defocus or a horizontal/diagonal motion blur (a fast pan), chosen at random."""
    if rng.random() < 0.5:
        return cv2.GaussianBlur(image, (0, 0), float(rng.uniform(0.4, max(sigma_max, 0.41))))
    n = int(rng.integers(3, max(4, int(3 * sigma_max) + 3)))
    k = np.zeros((n, n), dtype=np.float32)
    k[n // 2] = 1.0
    rot = cv2.getRotationMatrix2D(((n - 1) / 2, (n - 1) / 2), float(rng.uniform(-25, 25)), 1.0)
    k = cv2.warpAffine(k, rot, (n, n))
    return cv2.filter2D(image, -1, k / max(float(k.sum()), 1e-6))


def jpeg(image: np.ndarray, rng: np.random.Generator, quality: tuple[int, int]) -> np.ndarray:
    """Re-encode as JPEG at a random quality (compression artefacts of streamed broadcasts)."""
    q = int(rng.integers(quality[0], quality[1] + 1))
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, q])
    return cv2.imdecode(buf, cv2.IMREAD_COLOR) if ok else image


def hsv_jitter(
    image: np.ndarray, rng: np.random.Generator, hue_deg: float, saturation: float, white_balance: float
) -> np.ndarray:
    """Hue shift, saturation scale and a per-channel white-balance gain (grass of every broadcaster)."""
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV).astype(np.float32)
    hsv[..., 0] = (hsv[..., 0] + rng.uniform(-hue_deg, hue_deg) / 2.0) % 180.0
    hsv[..., 1] *= rng.uniform(1 - saturation, 1 + saturation)
    out = cv2.cvtColor(np.clip(hsv, 0, 255).astype(np.uint8), cv2.COLOR_HSV2BGR).astype(np.float32)
    out *= rng.uniform(1 - white_balance, 1 + white_balance, size=3).astype(np.float32)
    return np.clip(out, 0, 255).astype(np.uint8)


def cutouts(image: np.ndarray, rng: np.random.Generator, max_count: int) -> np.ndarray:
    """1..max_count occluding rectangles (players, referees, a camera operator) of flat colour or noise."""
    out = image.copy()
    hh, ww = out.shape[:2]
    for _ in range(int(rng.integers(1, max_count + 1))):
        bw = int(rng.uniform(0.02, 0.12) * ww)
        bh = int(rng.uniform(0.04, 0.25) * hh)
        x0, y0 = int(rng.integers(0, max(1, ww - bw))), int(rng.integers(0, max(1, hh - bh)))
        region = out[y0 : y0 + bh, x0 : x0 + bw]
        if rng.random() < 0.5:
            region[:] = rng.integers(0, 256, size=3, dtype=np.uint8)
        else:
            region[:] = rng.integers(0, 256, size=region.shape, dtype=np.uint8)
    return out


def add_overlay(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A broadcast graphic: a score bug (dark panel, white glyph bars, a team-colour strip) in a top corner, or a
    translucent channel logo in a corner, or a lower-third banner."""
    out = image.copy()
    hh, ww = out.shape[:2]
    kind = rng.integers(0, 3)
    if kind == 0:  # score bug
        bw, bh = int(rng.uniform(0.15, 0.35) * ww), int(rng.uniform(0.04, 0.08) * hh)
        x0 = int(rng.uniform(0.02, 0.06) * ww) if rng.random() < 0.7 else ww - bw - int(0.04 * ww)
        y0 = int(rng.uniform(0.02, 0.07) * hh)
        panel = out[y0 : y0 + bh, x0 : x0 + bw].astype(np.float32)
        colour = rng.integers(0, 90, size=3).astype(np.float32)
        out[y0 : y0 + bh, x0 : x0 + bw] = (0.2 * panel + 0.8 * colour).astype(np.uint8)
        strip = int(max(2, 0.12 * bw))
        out[y0 : y0 + bh, x0 : x0 + strip] = rng.integers(0, 256, size=3, dtype=np.uint8)
        x = x0 + strip + 3
        while x < x0 + bw - 4:  # glyph-like white bars
            gw = int(rng.integers(2, max(3, bh // 2)))
            out[y0 + bh // 4 : y0 + 3 * bh // 4, x : x + gw] = 235
            x += gw + int(rng.integers(2, max(3, bh // 2)))
    elif kind == 1:  # translucent logo
        r = int(rng.uniform(0.03, 0.07) * hh)
        cx = int(rng.choice([r + 0.03 * ww, ww - r - 0.03 * ww]))
        cy = int(rng.choice([r + 0.04 * hh, hh - r - 0.04 * hh]))
        mask = np.zeros((hh, ww), dtype=np.uint8)
        cv2.circle(mask, (cx, cy), r, 255, -1)
        alpha = rng.uniform(0.4, 0.8)
        m = mask > 0
        out[m] = ((1 - alpha) * out[m] + alpha * 230).astype(np.uint8)
    else:  # lower-third banner
        bh = int(rng.uniform(0.06, 0.12) * hh)
        y0 = hh - bh - int(rng.uniform(0.03, 0.1) * hh)
        x0, x1 = int(rng.uniform(0.05, 0.2) * ww), int(rng.uniform(0.6, 0.95) * ww)
        colour = rng.integers(0, 256, size=3).astype(np.float32)
        region = out[y0 : y0 + bh, x0:x1].astype(np.float32)
        out[y0 : y0 + bh, x0:x1] = (0.25 * region + 0.75 * colour).astype(np.uint8)
    return out
