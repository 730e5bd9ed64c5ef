"""pitchcal: soccer broadcast camera calibration from single frames and video.

Pure geometry, the metric and calibration use numpy/scipy/OpenCV only; torch is imported only by the model,
training and inference modules (the ``pitchcal[models]`` extra). ``pitchcal.Calibrator`` (images -> cameras,
:class:`pitchcal.inference.Calibrator`) and ``pitchcal.ImageResult`` are loaded on first use, so
``import pitchcal`` does not import torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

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

if TYPE_CHECKING:
    from pitchcal.inference import Calibrator, ImageResult
    from pitchcal.players.video import calibrate_video

__version__ = "0.1.0"

_LAZY = {
    "Calibrator": "pitchcal.inference",
    "ImageResult": "pitchcal.inference",
    "calibrate_video": "pitchcal.players.video",
}
"""Attributes imported on first access (they need torch, or the video stack)."""


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'pitchcal' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])


__all__ = [
    "CLASS_NAMES",
    "LINE_MODEL_CLASSES",
    "MIRROR",
    "SOCCERNET_PITCH",
    "Calibrator",
    "Camera",
    "ImageResult",
    "Keypoint",
    "KeypointGroup",
    "Marking",
    "Pitch",
    "Plane",
    "__version__",
    "calibrate_video",
]
