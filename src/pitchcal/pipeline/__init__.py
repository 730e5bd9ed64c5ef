"""The image-to-camera pipeline: read an image, detect keypoints and lines, solve the camera.

::

    images.load_image -> detector.Detector.detect -> solver.FrameSolver.solve -> result.ImageResult
          (BGR)          (networks.py, tta.py,       (calibrate/, evidence/)         (camera, confidence)
                          heatmaps' decoding)

:class:`~pitchcal.pipeline.calibrator.Calibrator` runs the two halves on one image, a batch or a stream; the
solver half pickles, so :class:`pitchcal.run.SolvePool` runs it in worker processes. Nothing here imports torch
unless the torch backend is asked for.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from pitchcal._lazy import attach

if TYPE_CHECKING:
    from pitchcal.pipeline.calibrator import Calibrator
    from pitchcal.pipeline.detector import Detector, Placement, model_input
    from pitchcal.pipeline.images import MIN_IMAGE_SIDE, ImageInput, default_id, load_image, read_image
    from pitchcal.pipeline.networks import BACKENDS, PRECISIONS, WeightsError, default_weights, shipped_onnx
    from pitchcal.pipeline.result import ImageResult
    from pitchcal.pipeline.solver import DETECTOR_SOLVER, FrameSolver

_WHERE = {name: f".{module}" for name, module in {
    "Calibrator": "calibrator",
    "Detector": "detector",
    "model_input": "detector",
    "Placement": "detector",
    "MIN_IMAGE_SIDE": "images",
    "ImageInput": "images",
    "default_id": "images",
    "load_image": "images",
    "read_image": "images",
    "BACKENDS": "networks",
    "PRECISIONS": "networks",
    "WeightsError": "networks",
    "default_weights": "networks",
    "shipped_onnx": "networks",
    "ImageResult": "result",
    "DETECTOR_SOLVER": "solver",
    "FrameSolver": "solver",
}.items()}
"""Names loaded from their module on first use (the CLI starts without OpenCV, SciPy or ONNX Runtime)."""

__getattr__, __dir__ = attach(__name__, _WHERE)

__all__ = [
    "BACKENDS",
    "DETECTOR_SOLVER",
    "MIN_IMAGE_SIDE",
    "PRECISIONS",
    "Calibrator",
    "Detector",
    "FrameSolver",
    "ImageInput",
    "ImageResult",
    "Placement",
    "WeightsError",
    "default_id",
    "default_weights",
    "load_image",
    "model_input",
    "read_image",
    "shipped_onnx",
]
