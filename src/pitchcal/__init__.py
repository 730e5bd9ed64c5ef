"""pitchcal: soccer broadcast camera calibration from single frames and video.

Pure geometry, the metric and calibration use numpy/scipy/OpenCV only; torch is imported only by the model,
training and inference modules (the ``pitchcal[models]`` extra).
"""

from __future__ import annotations

from pitchcal.camera import Camera
from pitchcal.pitch import (
    CLASS_NAMES,
    LINE_MODEL_CLASSES,
    MIRROR,
    SOCCERNET_PITCH,
    Keypoint,
    KeypointGroup,
    Marking,
    Pitch,
    Plane,
)

__version__ = "0.1.0"

__all__ = [
    "CLASS_NAMES",
    "LINE_MODEL_CLASSES",
    "MIRROR",
    "SOCCERNET_PITCH",
    "Camera",
    "Keypoint",
    "KeypointGroup",
    "Marking",
    "Pitch",
    "Plane",
    "__version__",
]
