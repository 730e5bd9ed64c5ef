"""Stage 8: the outputs. The margin filter, a last guard against two keypoints on one pixel, and the 23 line
segments (TLS fit of each class, extreme projected points; degenerate ones dropped individually)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from pitchcal.annotations._fits import line_fit
from pitchcal.annotations.result import KeypointState
from pitchcal.geometry.lines import segment_extremities
from pitchcal.pitch import LINE_MODEL_CLASSES, NUM_LINES, Marking

FloatArray = np.ndarray

MIN_PIXEL_SEPARATION = 1.0
"""Two keypoints closer than this (px) are "on one pixel"."""


def finish_keypoints(
    state: KeypointState, world: FloatArray, image_wh: tuple[int, int], margin: float, warnings: list[str]
) -> FloatArray:
    """Apply the margin filter and the one-pixel guard to ``state``; returns (57, 2) the points before them."""
    raw = state.kp.copy()
    w, h = image_wh
    out = ~in_margin(state.kp, w, h, margin)
    state.kp[out] = np.nan
    state.quality[out] = np.nan
    for oi in np.flatnonzero(out):
        state.sources[int(oi)] = None
    _dedupe(state, world, warnings)
    return raw


def line_targets(classes: Mapping[Marking, FloatArray], warnings: list[str]) -> FloatArray:
    """(23, 2, 2) segment extremities per ``LINE_MODEL_CLASSES`` (orderless), NaN where not annotated or
    degenerate."""
    lines = np.full((NUM_LINES, 2, 2), np.nan)
    for li, m in enumerate(LINE_MODEL_CLASSES):
        lp = classes.get(m)
        if lp is None or len(lp) < 2:
            continue
        lf = line_fit(lp)
        if lf is None or lf.extent < 2.0:
            warnings.append(f"{m.value}: degenerate line target dropped")
            continue
        lines[li] = segment_extremities(lf, lp)
    return lines


def in_margin(kp: FloatArray, w: int, h: int, margin: float) -> np.ndarray:
    """(57,) bool: finite and within the image +- ``margin`` px."""
    with np.errstate(invalid="ignore"):
        inside = (
            (kp[:, 0] >= -margin)
            & (kp[:, 0] <= w - 1 + margin)
            & (kp[:, 1] >= -margin)
            & (kp[:, 1] <= h - 1 + margin)
        )
    return inside & np.isfinite(kp).all(axis=1)


def _dedupe(state: KeypointState, world: FloatArray, warnings: list[str]) -> None:
    """Never two keypoints on one pixel unless the pitch model says they coincide: drop the weaker one."""
    kp, quality = state.kp, state.quality
    idx = np.flatnonzero(np.isfinite(kp[:, 0]))
    if len(idx) < 2:
        return
    d = np.linalg.norm(kp[idx, None, :] - kp[None, idx, :], axis=-1)
    dw = np.linalg.norm(world[idx, None, :] - world[None, idx, :], axis=-1)
    close = (d < MIN_PIXEL_SEPARATION) & (dw > 1e-6)
    np.fill_diagonal(close, False)
    for a, b in zip(*np.nonzero(np.triu(close)), strict=True):
        i, j = int(idx[a]), int(idx[b])
        if not (np.isfinite(kp[i, 0]) and np.isfinite(kp[j, 0])):
            continue
        drop = (
            i
            if (quality[i] if np.isfinite(quality[i]) else 0) < (quality[j] if np.isfinite(quality[j]) else 0)
            else j
        )
        keep = j if drop == i else i
        warnings.append(f"kp {drop} on the same pixel as kp {keep}, dropped")
        state.drop(drop)
