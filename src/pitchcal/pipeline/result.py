"""What calibrating one image gives back: :class:`ImageResult` (the camera, its confidence, what it was fitted on)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pitchcal.calibrate import CalibrationResult
from pitchcal.camera import Camera
from pitchcal.pitch import Marking

__all__ = ["ImageResult"]


@dataclass
class ImageResult:
    """The outcome for one image.

    Attributes:
        id: the caller's id (file stem for paths, else the batch position as a string).
        camera: the camera in the input image's pixels, or None (then ``reason`` says why).
        confidence: in [0, 1]: with ``refine_image`` the calibrated probability that the camera is right (every
            labelled point within 10 px on held-out real clips), else the calibration engine's score; 0 without a
            camera (``LOW_CONFIDENCE`` results keep theirs).
        keypoints: (57, 3) float64 x, y (input pixels) and peak confidence of the detected keypoints (NaN below
            the detection threshold), or None when the image could not be read.
        inliers: (57,) bool, the keypoints the final camera explains.
        lines: straight marking -> (2, 2) segment extremities (input pixels) of the lines given to the solver.
        reason: None, a :class:`pitchcal.calibrate.FailReason` name, or ``UNREADABLE_IMAGE`` /
            ``IMAGE_TOO_SMALL`` / ``INVALID_INPUT`` with a detail after a colon.
        image_wh: (W, H) of the input image (None when unreadable).
        calibration: the engine's full result (rmse, algorithm, timings, diagnostics), None before it ran.
        timings: seconds: ``model`` (this image's share of the batch), ``calibrate``, ``refine_image``.
        image_refinement: the marking-pixel refinement's outcome (``accepted``, ``reason``, ``matches`` and the
            alignment ``before`` / ``after``: share of projected marking samples on a marking, share of marking
            pixels explained), None when it did not run.
        mirrored: whether the flip test's mirrored pass ran for this image (with the adaptive flip test, only for
            the images whose camera from the image alone was in doubt: ``Calibrator(flip_below=...)``).
    """

    id: str
    camera: Camera | None
    confidence: float = 0.0
    keypoints: np.ndarray | None = None
    inliers: np.ndarray | None = None
    lines: dict[Marking, np.ndarray] = field(default_factory=dict)
    reason: str | None = None
    image_wh: tuple[int, int] | None = None
    calibration: CalibrationResult | None = None
    timings: dict[str, float] = field(default_factory=dict)
    image_refinement: dict[str, Any] | None = None
    mirrored: bool = False

    def __bool__(self) -> bool:
        return self.camera is not None

    @property
    def keypoints_used(self) -> np.ndarray | None:
        """(57, 3) the detected keypoints the camera explains (NaN elsewhere), None without keypoints."""
        if self.keypoints is None:
            return None
        kp = self.keypoints.copy()
        if self.inliers is not None and self.inliers.any():
            kp[~self.inliers] = np.nan
        return kp
