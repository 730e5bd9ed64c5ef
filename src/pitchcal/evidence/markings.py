"""Marking pixels of an image, without a trained model.

Pitch markings are white, thin and on grass in every broadcast, whatever the renderer or the broadcaster, so
their pixels need no trained model: :func:`marking_evidence` is a white top-hat of the darkest channel
(``min(R, G, B)``: bright only where every channel is, so green grass and coloured kits stay dark) with a threshold
taken from the frame's own response statistics, and a structure-tensor direction per pixel."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from pitchcal.evidence.config import ImageRefineConfig
from pitchcal.evidence.frame import to_calibration_frame

__all__ = [
    "MarkingEvidence",
    "frame_evidence",
    "marking_evidence",
]


@dataclass(frozen=True)
class MarkingEvidence:
    """Per-pixel marking evidence of one image.

    Attributes:
        strength: (H, W) uint8 top-hat response (grey levels), 0 where below the threshold.
        threshold: the response threshold used for this frame.

    :meth:`direction` gives each pixel's ridge direction (structure tensor, computed on demand: the matching
    checks direction more cheaply, by the marking continuing along the sample's tangent).
    """

    strength: np.ndarray
    threshold: float

    @property
    def mask(self) -> np.ndarray:
        return self.strength > 0

    @cached_property
    def count(self) -> int:
        """The number of marking pixels."""
        return int(cv2.countNonZero(self.strength))

    def direction(self) -> np.ndarray:
        """(H, W) float32 ridge direction in radians (the line's tangent, modulo pi)."""
        gx = cv2.Sobel(self.strength, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(self.strength, cv2.CV_32F, 0, 1, ksize=3)  # float32 gradients of the uint8 response
        jxx = cv2.GaussianBlur(gx * gx, (0, 0), 1.5)
        jyy = cv2.GaussianBlur(gy * gy, (0, 0), 1.5)
        jxy = cv2.GaussianBlur(gx * gy, (0, 0), 1.5)
        return (0.5 * np.arctan2(2 * jxy, jxx - jyy) + np.pi / 2).astype(np.float32)


def marking_evidence(image_bgr: np.ndarray, config: ImageRefineConfig = ImageRefineConfig()) -> MarkingEvidence:
    """Marking pixels of an image: white top-hat of ``min(R, G, B)``, thresholded by the frame's own statistics.

    Args:
        image_bgr: (H, W, 3) uint8 BGR.

    Returns:
        :class:`MarkingEvidence` in the image's pixels.
    """
    if image_bgr.ndim != 3 or image_bgr.shape[2] != 3:
        raise ValueError(f"image must be (H, W, 3), got {image_bgr.shape}")
    b, g, r = (cv2.extractChannel(image_bgr, i) for i in range(3))  # cheaper than cv2.split here
    lo, hi = cv2.min(b, r), cv2.max(b, r)
    lum = cv2.min(lo, g)
    k = max(3, int(round(config.tophat_px * image_bgr.shape[1] / 960)) | 1)
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (k, k))
    tophat = cv2.morphologyEx(lum, cv2.MORPH_TOPHAT, kernel)
    if config.grass_only:
        # grass: green above red and blue; a marking pixel has grass within the kernel (stands, boards do not)
        greenness = cv2.subtract(g, hi)  # min(g - r, g - b), saturated at 0
        # the pitch fills most of a broadcast frame's lower part: half its typical greenness is this frame's
        # grass margin (pale, yellowish or bluish grass is less green than the default margin)
        typical = float(np.median(greenness[greenness.shape[0] // 3 :: 4, ::4]))
        margin = max(3.0, min(float(config.grass_margin), 0.5 * typical))
        # greenness > margin (uint8 against a float margin: above floor(margin))
        grass = cv2.threshold(greenness, float(np.floor(margin)), 255, cv2.THRESH_BINARY)[1]
        near_grass = cv2.dilate(grass, kernel)
        if cv2.countNonZero(near_grass) > 0.05 * near_grass.size:  # hardly any grass: keep the whole frame
            tophat = cv2.bitwise_and(tophat, tophat, mask=near_grass)
    sub = tophat[::8, ::8].astype(np.float32)
    med = float(np.median(sub))
    mad = float(np.median(np.abs(sub - med))) * 1.4826
    thr = max(config.min_response, med + config.relative * max(mad, 1.0))
    strength = cv2.threshold(tophat, int(thr), 0, cv2.THRESH_TOZERO)[1]
    return MarkingEvidence(strength, thr)


def frame_evidence(image_bgr: np.ndarray, config: ImageRefineConfig = ImageRefineConfig()) -> MarkingEvidence:
    """The marking evidence a frame is judged by: :func:`marking_evidence` of its calibration frame
    (:func:`~pitchcal.evidence.frame.to_calibration_frame`), made once per frame by whoever has the image first
    (the model half of a folder run, the video pipeline's decoding pass) and handed to the solver and the checks."""
    return marking_evidence(to_calibration_frame(image_bgr), config)
