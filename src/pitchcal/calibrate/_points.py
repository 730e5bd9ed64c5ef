"""Keypoint correspondences: the 57 pitch keypoints, their pixels, confidences and which ones are in use."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pitchcal.pitch import (
    NUM_KEYPOINTS,
    SOCCERNET_PITCH,
    Keypoint,
    Plane,
    keypoint_group,
)

BoolArray = np.ndarray
FloatArray = np.ndarray

WORLD: FloatArray = SOCCERNET_PITCH.keypoints
"""(57, 3) world coordinates of the keypoints (metres)."""
PLANE_MASKS: dict[Plane, BoolArray] = {
    plane: np.array([plane in p for p in SOCCERNET_PITCH.keypoint_planes]) for plane in Plane
}
"""Per plane, (57,) bool: keypoints on it (goal-line ground points are on a goal plane too)."""
OFF_GROUND: BoolArray = ~PLANE_MASKS[Plane.GROUND]
"""(57,) bool: the four crossbar/post junctions."""
GROUP_OF: tuple[str, ...] = tuple(keypoint_group(k).value for k in Keypoint)
"""Per keypoint, its :class:`pitchcal.pitch.KeypointGroup` value."""
LINE_LINE_MASK: BoolArray = np.array([g == "line-line" for g in GROUP_OF])


@dataclass(frozen=True)
class PointSet:
    """A selection of keypoint correspondences.

    Attributes:
        pixels: (57, 2) float64 image pixels (NaN where missing).
        confidence: (57,) float64 in [0, 1] (0 where missing).
        mask: (57,) bool, the keypoints in use (always finite).
    """

    pixels: FloatArray
    confidence: FloatArray
    mask: BoolArray

    @classmethod
    def from_keypoints(cls, keypoints: FloatArray) -> PointSet:
        """(57, 3) x, y, confidence -> all finite points in use."""
        pix = np.array(keypoints[:, :2], dtype=np.float64)
        finite = np.all(np.isfinite(pix), axis=1)
        conf = np.where(finite, np.nan_to_num(keypoints[:, 2], nan=0.0), 0.0)
        pix[~finite] = np.nan
        return cls(pix, conf, finite)

    def with_mask(self, mask: BoolArray) -> PointSet:
        """The same points restricted to ``mask`` (intersected with the current one)."""
        return PointSet(self.pixels, self.confidence, self.mask & mask)

    @property
    def count(self) -> int:
        return int(self.mask.sum())

    @property
    def indices(self) -> np.ndarray:
        return np.flatnonzero(self.mask)

    @property
    def world(self) -> FloatArray:
        """(N, 3) world points of the keypoints in use."""
        return WORLD[self.mask]

    @property
    def image(self) -> FloatArray:
        """(N, 2) pixels of the keypoints in use."""
        return self.pixels[self.mask]

    def on_plane(self, plane: Plane) -> PointSet:
        return self.with_mask(PLANE_MASKS[plane])

    def key(self) -> bytes:
        """Identity of the selection (mask and pixels), for skipping repeated identical work."""
        return self.mask.tobytes() + np.where(self.mask[:, None], self.pixels, 0.0).tobytes()


def empty_mask() -> BoolArray:
    return np.zeros(NUM_KEYPOINTS, dtype=bool)


def ground_spread_m(points: PointSet) -> float:
    """RMS extent (metres) of the in-use ground points along their minor principal axis (0 if < 2)."""
    g = points.on_plane(Plane.GROUND).world[:, :2]
    if len(g) < 2:
        return 0.0
    s = np.linalg.svd(g - g.mean(axis=0), compute_uv=False)
    return float(s[-1] / np.sqrt(len(g)))
