"""Test-time augmentation: the mirrored image's heatmaps, flipped back and relabelled left <-> right.

The permutations are :mod:`pitchcal.pitch`'s (the pitch's own mirror maps, computed once there); the merge is
numpy (it runs after any backend: ONNX Runtime or torch).
"""

from __future__ import annotations

import numpy as np

from pitchcal.pitch import FLIP_KEYPOINTS, FLIP_LINES, NUM_KEYPOINTS, ROTATE_KEYPOINTS

__all__ = ["FLIP_ROTATE_KEYPOINTS", "flipped_batch", "merge_keypoint_flip", "merge_line_flip"]

FLIP_ROTATE_KEYPOINTS = FLIP_KEYPOINTS[ROTATE_KEYPOINTS]
"""(57,) the mirror's relabelling under the 180° remap (views along the pitch's long axis)."""
_FLIP_ALL = np.concatenate([FLIP_KEYPOINTS, [NUM_KEYPOINTS]])  # the background channel stays
_FLIP_ROTATE_ALL = np.concatenate([FLIP_ROTATE_KEYPOINTS, [NUM_KEYPOINTS]])


def flipped_batch(x: np.ndarray) -> np.ndarray:
    """(B, 3, H, W) model input -> (2B, 3, H, W): the images, then their mirrors (one model pass for both)."""
    return np.ascontiguousarray(np.concatenate([x, x[..., ::-1]]))


def merge_keypoint_flip(both: np.ndarray, n: int) -> np.ndarray:
    """The direct (first ``n``) and mirrored (last ``n``) keypoint maps (2n, 58, h, w) -> their average (n, 58, h, w),
    relabelled.

    Which relabelling (left <-> right, or the 180° remap on top) agrees better with the direct maps is read from
    the inner products of each direct map with the mirrored map it would be averaged with, summed over the points;
    the maps are then permuted once, by the chosen relabelling, so the two never split one point between two
    labels. (57 inner products per relabelling, not the full 57 x 57 Gram matrix: the same sums, 30x less work.)"""
    k = NUM_KEYPOINTS
    direct = np.ascontiguousarray(both[:n])
    back = np.ascontiguousarray(both[n:, :, :, ::-1])  # the mirrors' maps flipped back
    flat_d = direct.reshape(n, k + 1, -1)
    flat_b = back.reshape(n, k + 1, -1)
    merged = np.empty_like(direct)
    for b in range(n):
        agree_f = sum(float(np.dot(flat_d[b, i], flat_b[b, j])) for i, j in enumerate(FLIP_KEYPOINTS))
        agree_r = sum(float(np.dot(flat_d[b, i], flat_b[b, j])) for i, j in enumerate(FLIP_ROTATE_KEYPOINTS))
        np.add(direct[b], back[b, _FLIP_ROTATE_ALL if agree_r > agree_f else _FLIP_ALL], out=merged[b])
    merged *= np.float32(0.5)
    return merged


def merge_line_flip(heat: np.ndarray, presence: np.ndarray | None, n: int) -> tuple[np.ndarray, np.ndarray | None]:
    """The direct and mirrored line maps (2n, 23, h, w) and presence logits (2n, 23) -> their averages, relabelled."""
    merged = 0.5 * (heat[:n] + heat[n:, :, :, ::-1][:, FLIP_LINES])
    pres = None if presence is None else 0.5 * (presence[:n] + presence[n:][:, FLIP_LINES])
    return merged.astype(np.float32), None if pres is None else pres.astype(np.float32)
