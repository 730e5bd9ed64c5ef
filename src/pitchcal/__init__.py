"""pitchcal: soccer broadcast camera calibration from single frames and video.

Inference needs no torch: the networks run on ONNX Runtime and everything around them is numpy, SciPy and
OpenCV; torch is imported only by training, the exports and the torch backend (the ``pitchcal[train]`` extra).
``pitchcal.Calibrator`` (images -> cameras, :class:`pitchcal.pipeline.Calibrator`) and ``pitchcal.ImageResult``
are loaded on first use, so ``import pitchcal`` stays fast.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pitchcal._lazy import attach

if TYPE_CHECKING:
    from pitchcal.camera import Camera
    from pitchcal.pipeline import Calibrator, ImageResult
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
    from pitchcal.players.video import calibrate_video

__version__ = "0.1.0"

_PITCH = ("CLASS_NAMES", "LINE_MODEL_CLASSES", "MIRROR", "SOCCERNET_PITCH", "Keypoint", "KeypointGroup", "Marking",
          "Pitch", "Plane")  # fmt: skip
_LAZY = {
    "Camera": "pitchcal.camera",
    **dict.fromkeys(_PITCH, "pitchcal.pitch"),
    "Calibrator": "pitchcal.pipeline",
    "ImageResult": "pitchcal.pipeline",
    "calibrate_video": "pitchcal.players.video",
}
"""Attributes imported on first access: ``import pitchcal`` loads nothing heavy, numpy comes with the camera and
the pitch model, OpenCV, SciPy and ONNX Runtime when they are first used (and the command line can set the
process's BLAS threads before numpy loads them, :mod:`pitchcal.cli`)."""


__getattr__, __dir__ = attach(__name__, _LAZY)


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
