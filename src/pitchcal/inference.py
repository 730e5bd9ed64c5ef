"""The names ``pitchcal.inference`` has always exported, now defined in :mod:`pitchcal.pipeline`."""

from __future__ import annotations

from pitchcal.pipeline import (
    BACKENDS,
    DETECTOR_SOLVER,
    MIN_IMAGE_SIDE,
    Calibrator,
    ImageResult,
    WeightsError,
    default_weights,
    load_image,
)

__all__ = ["BACKENDS", "DETECTOR_SOLVER", "MIN_IMAGE_SIDE", "Calibrator", "ImageResult", "WeightsError",
           "default_weights", "load_image"]  # fmt: skip
