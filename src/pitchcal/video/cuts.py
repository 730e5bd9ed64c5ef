"""Shot cuts: a per-frame image signature (colour histogram + thumbnail) and a camera-jump test between frames.

:func:`detect_cuts` tests the signature distance between consecutive frames against an absolute threshold and
against its local median, and a camera jump (:func:`view_displacement_px`: the pitch seen by one frame moves by
more than a threshold in the next, consistently on both sides of the boundary).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import numpy.typing as npt

from pitchcal.camera import Camera
from pitchcal.geometry.rotations import rotation_angle
from pitchcal.video.config import VideoConfig
from pitchcal.video.records import FloatArray

__all__ = [
    "SIGNATURE_HIST",
    "SIGNATURE_THUMB",
    "detect_cuts",
    "frame_signature",
    "signature_distance",
    "view_displacement_px",
]


SIGNATURE_HIST = (16, 4)
SIGNATURE_THUMB = (16, 9)


def frame_signature(image: np.ndarray) -> npt.NDArray[np.float32]:
    """A compact description of a frame for cut detection.

    Returns:
        (80 + 144,) float32: a 16x4 hue-saturation histogram (sums to 1; 16 extra bins of value) and a 16x9
        grey thumbnail in [0, 1].
    """
    small = cv2.resize(image, (64, 36), interpolation=cv2.INTER_AREA)
    hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
    hs = cv2.calcHist([hsv], [0, 1], None, list(SIGNATURE_HIST), [0, 180, 0, 256]).ravel()
    v = cv2.calcHist([hsv], [2], None, [16], [0, 256]).ravel()
    hist = np.concatenate([hs / max(hs.sum(), 1.0), v / max(v.sum(), 1.0)])
    grey = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
    thumb = cv2.resize(grey, SIGNATURE_THUMB, interpolation=cv2.INTER_AREA).ravel() / 255.0
    return np.concatenate([hist, thumb]).astype(np.float32)


def signature_distance(a: npt.ArrayLike, b: npt.ArrayLike) -> float:
    """Distance in [0, ~2] between two signatures: half the L1 histogram distance plus the thumbnail's mean
    absolute difference (x2), averaged with the value histogram."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    nh = SIGNATURE_HIST[0] * SIGNATURE_HIST[1]
    d_hs = 0.5 * np.abs(a[:nh] - b[:nh]).sum()
    d_v = 0.5 * np.abs(a[nh : nh + 16] - b[nh : nh + 16]).sum()
    d_t = 2.0 * np.abs(a[nh + 16 :] - b[nh + 16 :]).mean()
    return float(0.5 * (d_hs + d_v) + d_t)


def view_displacement_px(
    a: Camera, b: Camera, image_wh: tuple[int, int], grid: tuple[int, int] = (7, 5)
) -> float:
    """Median image motion (px) of the ground seen by ``a`` when viewed by ``b`` (a camera-jump measure).

    Ground points are the back-projection of a pixel grid of ``a`` (those within 150 m of the camera); when fewer
    than 4 exist, the rotation angle times the focal length and the centre distance stand in.
    """
    w, h = image_wh
    gx, gy = np.meshgrid(np.linspace(0.1, 0.9, grid[0]) * w, np.linspace(0.1, 0.9, grid[1]) * h)
    px = np.column_stack([gx.ravel(), gy.ravel()])
    g = a.image_to_pitch(px)
    ok = np.all(np.isfinite(g), axis=1) & (np.linalg.norm(g - a.position, axis=1) < 150.0)
    if ok.sum() >= 4:
        uv, front = b.project(g[ok])
        d = np.linalg.norm(uv - px[ok], axis=1)
        d[~front | ~np.isfinite(d)] = 10.0 * w
        return float(np.median(d))
    ang = rotation_angle(a.rotation @ b.rotation.T)
    return float(ang * 0.5 * (a.fx + b.fx) + 20.0 * np.linalg.norm(a.position - b.position))


def detect_cuts(
    signatures: npt.ArrayLike | None,
    cameras: Sequence[Camera | None],
    image_wh: tuple[int, int],
    config: VideoConfig = VideoConfig(),
) -> list[int]:
    """Positions where a new shot starts (a boundary between position p-1 and p; 0 is never returned).

    Args:
        signatures: (N, D) from :func:`frame_signature`, or None (camera test only).
        cameras: N per-frame cameras (None where none).
        image_wh: (W, H) of the frames.

    Returns:
        Sorted positions p in 1..N-1.
    """
    n = len(cameras)
    if n < 2:
        return []
    d, score = _signature_scores(signatures, n, config)
    _score_camera_jumps(cameras, image_wh, d if signatures is not None else None, config, score)
    cuts = [p for p in range(1, n) if score[p] >= 1.0]
    # enforce a minimum shot length: keep the stronger of two close cuts
    out: list[int] = []
    for p in cuts:
        if out and p - out[-1] < config.min_shot_frames:
            if score[p] > score[out[-1]]:
                out[-1] = p
            continue
        out.append(p)
    return out


def _local_median(d: FloatArray, p: int, k: int) -> float:
    """Median of the distances of the ``k`` boundaries on each side of ``p`` (p itself and 0 left out)."""
    ctx = np.concatenate([d[max(1, p - k) : p], d[p + 1 : p + 1 + k]])
    return float(np.median(ctx)) if len(ctx) else 0.0


def _signature_scores(
    signatures: npt.ArrayLike | None, n: int, config: VideoConfig
) -> tuple[FloatArray, FloatArray]:
    """(signature distance of each boundary p-1 | p (N,), 0 at 0; how sure the images make a cut there (N,),
    >= 1: certain): the distance relative to ``cut_distance`` and to ``cut_ratio`` x its local median, the
    smaller of the two. Zeros without signatures."""
    score = np.zeros(n)
    if signatures is None:
        return np.zeros(n), score
    sig = np.asarray(signatures, dtype=np.float64)
    if len(sig) != n:
        raise ValueError(f"signatures has {len(sig)} rows, expected {n}")
    d = np.array([0.0] + [signature_distance(sig[i - 1], sig[i]) for i in range(1, n)])
    for p in range(1, n):
        base = _local_median(d, p, config.cut_context)
        rel = d[p] / max(base * config.cut_ratio, 1e-6)
        ab = d[p] / config.cut_distance
        score[p] = max(score[p], min(rel, ab))
    return d, score


def _score_camera_jumps(
    cameras: Sequence[Camera | None],
    image_wh: tuple[int, int],
    d: FloatArray | None,
    config: VideoConfig,
    score: FloatArray,
) -> None:
    """Mark certain cuts (score 1, in place) where the view jumps by more than ``cut_jump_px`` between the
    nearest cameras on each side of a boundary, consistently within each side (up to 2 cameras each), and, with
    signature distances ``d``, the image changes there too."""
    scale = image_wh[0] / 960.0
    valid = [i for i, c in enumerate(cameras) if c is not None]
    thr = config.cut_jump_px * scale
    for j in range(1, len(valid)):
        a_i, b_i = valid[j - 1], valid[j]
        ca, cb = cameras[a_i], cameras[b_i]
        assert ca is not None and cb is not None
        if b_i - a_i > 1 + 2 * config.window:
            continue  # too far apart to tell a pan from a cut
        jump = view_displacement_px(ca, cb, image_wh)
        if jump <= thr:
            continue
        left = [valid[x] for x in range(max(0, j - 2), j)]
        right = [valid[x] for x in range(j, min(len(valid), j + 2))]
        if len(left) < 2 or len(right) < 2:
            continue  # a single-frame excursion cannot be told from a cut; leave it to the histograms
        cl = [cameras[i] for i in left]
        cr = [cameras[i] for i in right]
        consistent = (
            view_displacement_px(cl[0], cl[1], image_wh) < thr  # type: ignore[arg-type]
            and view_displacement_px(cr[0], cr[1], image_wh) < thr  # type: ignore[arg-type]
            and all(view_displacement_px(x, y, image_wh) > thr for x in cl for y in cr)  # type: ignore[arg-type]
        )
        if not consistent:
            continue
        # put the cut at the boundary with the largest image change between the two cameras
        dd = d if d is not None else np.zeros(len(cameras))
        p = b_i if b_i - a_i == 1 else a_i + 1 + int(np.argmax(dd[a_i + 1 : b_i + 1]))
        if d is not None:
            # the image must change too: consistent pairs of wrong cameras (a detector failing on a view)
            # otherwise look like a jump
            if d[p] < max(config.cut_jump_distance, 3.0 * _local_median(d, p, config.cut_context)):
                continue
        score[p] = max(score[p], 1.0)
