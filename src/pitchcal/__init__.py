"""pitchcal: soccer broadcast camera calibration from single frames and video.

Pure geometry, the metric and calibration use numpy/scipy/OpenCV only; torch is imported only by the model,
training and inference modules (the ``pitchcal[models]`` extra). ``pitchcal.Calibrator`` (images -> cameras,
:class:`pitchcal.inference.Calibrator`) and ``pitchcal.ImageResult`` are loaded on first use, so
``import pitchcal`` does not import torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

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
    from pitchcal.camera import Camera
    from pitchcal.inference import Calibrator, ImageResult

__version__ = "0.1.0"

_LAZY = {"Calibrator": "pitchcal.inference", "ImageResult": "pitchcal.inference", "Camera": "pitchcal.camera"}
"""Attributes imported on first access (the first two need torch; Camera needs scipy, 1.5 s of the CLI's start-up,
which a refused second run on a busy folder should not pay)."""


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
]
