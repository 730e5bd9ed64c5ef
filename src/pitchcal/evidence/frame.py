"""The calibration frame: the image's aspect ratio at 960 px wide, the pixels the engine, the marking
evidence and the refinement work in."""

from __future__ import annotations

import cv2
import numpy as np

__all__ = [
    "CALIBRATION_WIDTH",
    "calibration_size",
    "to_calibration_frame",
]


CALIBRATION_WIDTH = 960
"""The calibration frame: the image's aspect ratio at this width, where the engine's and the refinement's pixel
thresholds were tuned (SoccerNet's 960 x 540)."""


def calibration_size(image_wh: tuple[int, int]) -> tuple[int, int]:
    """(W, H) of the calibration frame of an image of ``image_wh``."""
    w, h = image_wh
    return CALIBRATION_WIDTH, max(2, int(round(CALIBRATION_WIDTH * h / w)))


def to_calibration_frame(image_bgr: np.ndarray) -> np.ndarray:
    """The image resized to its calibration frame (itself when already there)."""
    wh = calibration_size((image_bgr.shape[1], image_bgr.shape[0]))
    if (image_bgr.shape[1], image_bgr.shape[0]) == wh:
        return image_bgr
    return cv2.resize(image_bgr, wh, interpolation=cv2.INTER_AREA)
