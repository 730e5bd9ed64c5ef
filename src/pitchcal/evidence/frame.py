"""The calibration frame: the image's aspect ratio at 960 px wide (540 px high for portrait and square-ish frames),
the pixels the engine, the marking evidence and the refinement work in.

Its pixel thresholds were tuned on SoccerNet's 960 x 540 frames, where one pixel of the model's 480 x 270 input is
two pixels. A frame narrower than :data:`pitchcal.poses.NARROW_ASPECT` (a portrait crop of a broadcast: the model
letterboxes it) is therefore sized by its height: at 960 wide a 406 x 720 crop was upscaled to 960 x 1702, where
its markings were 2.4 times as thick as the marking detector expects, a model pixel was 6.3 pixels and every
evidence map held 3.2 times the pixels of a 960 x 540 frame. Sized by the height, on 30 portrait crops (304 x 540)
of synthetic frames the default Calibrator found 19 cameras (43 % within 2 px) against 16 (27 %), and on a real
portrait clip the per-frame cameras' alignment on the frames both found rose from 0.58 to 0.70
(``bench/results/portrait.md``)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from pitchcal import poses

__all__ = [
    "CALIBRATION_HEIGHT",
    "CALIBRATION_WIDTH",
    "calibration_size",
    "to_calibration_frame",
]


CALIBRATION_WIDTH = 960
"""The calibration frame: the image's aspect ratio at this width, where the engine's and the refinement's pixel
thresholds were tuned (SoccerNet's 960 x 540)."""
CALIBRATION_HEIGHT = 540
"""... and the height of the calibration frame of a frame narrower than :data:`~pitchcal.poses.NARROW_ASPECT`."""


def calibration_size(image_wh: tuple[int, int]) -> tuple[int, int]:
    """(W, H) of the calibration frame of an image of ``image_wh``."""
    w, h = image_wh
    if poses.is_narrow(image_wh):  # narrow still when rounded (the pose prior tells it from this size)
        narrow_max = math.ceil(CALIBRATION_HEIGHT * poses.NARROW_ASPECT) - 1
        return min(narrow_max, max(2, int(round(CALIBRATION_HEIGHT * w / h)))), CALIBRATION_HEIGHT
    return CALIBRATION_WIDTH, max(2, int(round(CALIBRATION_WIDTH * h / w)))


def to_calibration_frame(image_bgr: np.ndarray) -> np.ndarray:
    """The image resized to its calibration frame (itself when already there)."""
    wh = calibration_size((image_bgr.shape[1], image_bgr.shape[0]))
    if (image_bgr.shape[1], image_bgr.shape[0]) == wh:
        return image_bgr
    return cv2.resize(image_bgr, wh, interpolation=cv2.INTER_AREA)
