"""Test-time augmentation: the mirrored image's heatmaps, flipped back and relabelled left <-> right.

The permutations are :mod:`pitchcal.pitch`'s (the pitch's own mirror maps, computed once there); the merge is
numpy (it runs after any backend: ONNX Runtime or torch).
"""

from __future__ import annotations

import numpy as np

from pitchcal.pitch import FLIP_KEYPOINTS, FLIP_LINES, NUM_KEYPOINTS, ROTATE_KEYPOINTS

__all__ = ["FLIP_ROTATE_KEYPOINTS", "flipped_batch", "merge_flipped", "merge_keypoint_flip", "merge_line_flip"]

FLIP_ROTATE_KEYPOINTS = FLIP_KEYPOINTS[ROTATE_KEYPOINTS]
"""(57,) the mirror's relabelling under the 180° remap (views along the pitch's long axis)."""
_FLIP_ALL = np.concatenate([FLIP_KEYPOINTS, [NUM_KEYPOINTS]])  # the background channel stays
_FLIP_ROTATE_ALL = np.concatenate([FLIP_ROTATE_KEYPOINTS, [NUM_KEYPOINTS]])


def flipped_batch(x: np.ndarray) -> np.ndarray:
    """(B, 3, H, W) model input -> (2B, 3, H, W): the images, then their mirrors (one model pass for both)."""
    return np.ascontiguousarray(np.concatenate([x, x[..., ::-1]]))


def merge_keypoint_flip(both: np.ndarray, n: int, *, in_place: bool = False) -> np.ndarray:
    """The direct (first ``n``) and mirrored (last ``n``) keypoint maps (2n, 58, h, w) -> their average (n, 58, h, w),
    relabelled (:func:`merge_flipped`); ``in_place``: written over ``both[:n]``, which is returned."""
    return merge_flipped(both[:n], both[n:], out=both[:n] if in_place else None)


def merge_flipped(direct: np.ndarray, mirrored: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """Direct keypoint maps (n, 58, h, w) and the maps of their mirrors (the mirrors' pass, not flipped back) ->
    their average, relabelled, in ``out`` (may be ``direct``; default a new array).

    Which relabelling (left <-> right, or the 180° remap on top) agrees better with the direct maps is read from
    the inner products of each direct map with the mirrored map it would be averaged with, summed over the points;
    the maps are then permuted once, by the chosen relabelling, so the two never split one point between two
    labels. (57 inner products per relabelling, not the full 57 x 57 Gram matrix: the same sums, 30x less work.)
    The inner products read each image's mirrored maps flipped back into one buffer that serves the whole batch,
    and the sum is made channel by channel from views: a copy of the whole maps per image (7.5 MB an image at
    480 x 270) would land in fresh memory, whose page faults cost more than the merge (in video, where most
    keyframes of a hard view get the flip test)."""
    k = NUM_KEYPOINTS
    merged = np.empty_like(direct) if out is None else out
    back = np.empty((k, *mirrored.shape[2:]), dtype=mirrored.dtype)  # one image's maps flipped back, reused
    flat_back = back.reshape(k, -1)
    for b in range(len(direct)):
        d = direct[b].reshape(k + 1, -1)
        np.copyto(back, mirrored[b, :k, :, ::-1])
        agree_f = sum(float(np.dot(d[i], flat_back[j])) for i, j in enumerate(FLIP_KEYPOINTS))
        agree_r = sum(float(np.dot(d[i], flat_back[j])) for i, j in enumerate(FLIP_ROTATE_KEYPOINTS))
        perm = _FLIP_ROTATE_ALL if agree_r > agree_f else _FLIP_ALL
        for i, j in enumerate(perm):
            np.add(direct[b, i], mirrored[b, j, :, ::-1], out=merged[b, i])
    merged *= np.float32(0.5)
    return merged


def merge_line_flip(heat: np.ndarray, presence: np.ndarray | None, n: int) -> tuple[np.ndarray, np.ndarray | None]:
    """The direct and mirrored line maps (2n, 23, h, w) and presence logits (2n, 23) -> their averages, relabelled."""
    merged = 0.5 * (heat[:n] + heat[n:, :, :, ::-1][:, FLIP_LINES])
    pres = None if presence is None else 0.5 * (presence[:n] + presence[n:][:, FLIP_LINES])
    return merged.astype(np.float32), None if pres is None else pres.astype(np.float32)
