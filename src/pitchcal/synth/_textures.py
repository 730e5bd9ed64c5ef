"""Procedural textures of the renderer, made once per process from fixed seeds (so every worker has the same).

Each frame varies them by colour, scale and offsets drawn from its own random stream; nothing here depends on
the frame, which keeps rendering reproducible from ``(seed, index)`` alone.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

NOISE_SIZE = 512
CROWD_PX_PER_M = 10.0
CROWD_TILE_WH = (2048, 512)
BOARD_PX_PER_M = 40.0
BOARD_TILE_W = 8192
BOARD_TILE_H = 36
N_BOARD_TILES = 4


def periodic_noise(n: int, sigma_px: float, seed: int) -> np.ndarray:
    """(n, n) float32 zero-mean unit-variance noise that tiles seamlessly (white noise low-passed by FFT)."""
    rng = np.random.default_rng(seed)
    w = rng.standard_normal((n, n))
    f = np.fft.fftfreq(n)
    g = np.exp(-2.0 * (np.pi * sigma_px) ** 2 * (f[:, None] ** 2 + f[None, :] ** 2))
    out = np.fft.ifft2(np.fft.fft2(w) * g).real
    out = (out - out.mean()) / out.std()
    return out.astype(np.float32)


@lru_cache(maxsize=1)
def grass_fine() -> np.ndarray:
    """(512, 512) float32 fine grass texture (blades and clumps), zero mean, unit variance."""
    a = periodic_noise(NOISE_SIZE, 0.6, 11)
    b = periodic_noise(NOISE_SIZE, 3.0, 12)
    # short streaks along one axis (the mowing direction) mixed with isotropic clumps
    streak = np.roll(a, 1, axis=1) + a + np.roll(a, -1, axis=1)
    out = 0.6 * streak / streak.std() + 0.8 * b
    return ((out - out.mean()) / out.std()).astype(np.float32)


@lru_cache(maxsize=1)
def grass_coarse() -> np.ndarray:
    """(512, 512) float32 low-frequency patchiness (worn areas, uneven colour), zero mean, unit variance."""
    a = periodic_noise(NOISE_SIZE, 6.0, 21)
    b = periodic_noise(NOISE_SIZE, 20.0, 22)
    out = 0.5 * a + b
    return ((out - out.mean()) / out.std()).astype(np.float32)


@lru_cache(maxsize=1)
def wear() -> np.ndarray:
    """(512, 512) float32 in [0, 1]: how worn a marking is (1 = paint mostly gone), sparse blotches."""
    a = periodic_noise(NOISE_SIZE, 2.0, 31)
    b = periodic_noise(NOISE_SIZE, 0.7, 32)
    out = np.clip(0.55 * a + 0.35 * b - 0.6, 0.0, None)
    return np.clip(out / 1.2, 0.0, 1.0).astype(np.float32)


@lru_cache(maxsize=1)
def crowd() -> np.ndarray:
    """(512, 2048, 3) uint8 BGR crowd on stands: rows of seats every 0.8 m, a spectator every 0.5 m."""
    rng = np.random.default_rng(41)
    w, h = CROWD_TILE_WH
    cw, ch = 5, 8
    nx, ny = w // cw, h // ch
    shirts = np.array(
        [[40, 40, 200], [200, 60, 30], [240, 240, 240], [30, 30, 30], [30, 180, 240], [120, 60, 20],
         [90, 90, 90], [20, 120, 20], [160, 40, 120], [200, 200, 60], [60, 60, 140], [180, 150, 120]],
        dtype=np.uint8,
    )  # fmt: skip
    skins = np.array([[150, 180, 225], [110, 140, 190], [70, 95, 140], [45, 60, 95]], dtype=np.uint8)
    # blocks of different occupancy and a dominant colour per block, like sections of supporters
    block = (np.arange(nx)[None, :] // 40 + 7 * (np.arange(ny)[:, None] // 16)) % 9
    occupancy = np.array([0.95, 0.9, 0.8, 0.6, 0.97, 0.85, 0.4, 0.92, 0.75])[block]
    dominant = rng.integers(len(shirts), size=9)[block]
    present = rng.random((ny, nx)) < occupancy
    shirt_idx = np.where(rng.random((ny, nx)) < 0.45, dominant, rng.integers(len(shirts), size=(ny, nx)))
    shirt = shirts[shirt_idx]
    skin = skins[rng.integers(len(skins), size=(ny, nx))]
    seat_cols = np.array([[70, 70, 70], [120, 40, 30], [40, 40, 150], [150, 150, 150]], dtype=np.uint8)
    seat = seat_cols[(np.arange(nx)[None, :] // 60 + np.arange(ny)[:, None] // 20) % 4]
    # per-pixel pattern inside a cell: 0 seat, 1 head, 2 body, 3 gap between rows
    pat = np.zeros((ch, cw), dtype=np.uint8)
    pat[1:3, 1:4] = 1
    pat[3:7, 0:5] = 2
    pat[7, :] = 3
    pat_full = np.tile(pat, (ny, nx))
    rep = lambda a: np.repeat(np.repeat(a, ch, axis=0), cw, axis=1)  # noqa: E731
    present_f = rep(present)
    img = rep(seat).copy()
    jitter = rng.integers(-1, 2, size=(ny, nx))
    # shift people a pixel left/right so the grid is less regular
    img = np.where((present_f & (pat_full == 2))[..., None], np.roll(rep(shirt), 0, axis=1), img)
    img = np.where((present_f & (pat_full == 1))[..., None], rep(skin), img)
    img[pat_full == 3] = (25, 25, 25)
    img = np.roll(img, int(jitter[0, 0]), axis=1)
    img = cv2.GaussianBlur(img, (3, 3), 0.7).astype(np.float32)
    # real crowds read as dark, muted texture with colourful specks: desaturate and darken
    grey = img.mean(axis=2, keepdims=True)
    img = 0.8 * (0.5 * img + 0.5 * grey)
    return np.ascontiguousarray(np.clip(img, 0, 255).astype(np.uint8))


@lru_cache(maxsize=1)
def boards() -> tuple[np.ndarray, ...]:
    """``N_BOARD_TILES`` (36, 8192, 3) uint8 BGR advertising-board strips (0.9 m high, 204.8 m long)."""
    out = []
    letters = np.array(list("ABCDEFGHIJKLMNOPRSTUVWXYZ0123456789"))
    for k in range(N_BOARD_TILES):
        rng = np.random.default_rng(51 + k)
        img = np.zeros((BOARD_TILE_H, BOARD_TILE_W, 3), dtype=np.uint8)
        x = 0
        while x < BOARD_TILE_W:
            pw = int(rng.integers(200, 520))
            bg = rng.integers(0, 256, size=3)
            if rng.random() < 0.3:
                bg = np.array([20, 20, 20]) if rng.random() < 0.5 else np.array([235, 235, 235])
            img[:, x : x + pw] = bg
            if rng.random() < 0.25:  # LED gradient
                ramp = np.linspace(0.6, 1.2, min(pw, BOARD_TILE_W - x))[None, :, None]
                img[:, x : x + pw] = np.clip(img[:, x : x + pw] * ramp, 0, 255)
            lum = float(bg @ np.array([0.114, 0.587, 0.299]))
            fg = (20, 20, 20) if lum > 140 else (245, 245, 245)
            if rng.random() < 0.3:
                r, g, b = (int(v) for v in rng.integers(0, 256, size=3))
                fg = (r, g, b)
            text = "".join(rng.choice(letters, size=int(rng.integers(3, 9))))
            scale = 0.9
            (tw, _), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_DUPLEX, scale, 2)
            tx = x + max(4, (pw - tw) // 2)
            cv2.putText(img, text, (tx, 28), cv2.FONT_HERSHEY_DUPLEX, scale, fg, 2, cv2.LINE_AA)
            x += pw
        out.append(img)
    return tuple(out)


NOISE_U8_SIGMA = 20.0


@lru_cache(maxsize=4)
def sensor_noise(w: int, h: int) -> np.ndarray:
    """(h + 64, w + 64, 3) uint8 Gaussian noise ``128 + 20 N(0, 1)``; frames crop it at a random offset."""
    rng = np.random.default_rng(61)
    n = 128.0 + NOISE_U8_SIGMA * rng.standard_normal((h + 64, w + 64, 3), dtype=np.float32)
    return np.clip(np.round(n), 0, 255).astype(np.uint8)


@lru_cache(maxsize=8)
def vignette(w: int, h: int, level: int) -> np.ndarray:
    """(h, w, 3) uint8 multiplicative vignette (255 = none); ``level`` 0..4 from none to strong."""
    y = (np.arange(h, dtype=np.float32) - h / 2) / (h / 2)
    x = (np.arange(w, dtype=np.float32) - w / 2) / (w / 2)
    r2 = (x[None, :] ** 2) * 0.75 + y[:, None] ** 2 * 0.45
    v = 1.0 - 0.07 * level * r2
    return np.repeat((np.clip(v, 0, 1) * 255).astype(np.uint8)[..., None], 3, axis=2)
