"""The image as the final judge: marking pixels, a camera's alignment with them, and refinement against them.

One module per job, in the order an image meets them:

- :mod:`~pitchcal.evidence.frame`: the calibration frame (the image at 960 px wide, or 540 high when narrow) the
  other modules' pixels are in.
- :mod:`~pitchcal.evidence.markings`: the marking pixels of an image (:func:`marking_evidence`, no trained model;
  :func:`frame_evidence`, those of its calibration frame).
- :mod:`~pitchcal.evidence.sampling`: a camera's projected ground markings sampled inside the image, matched to
  marking pixels (:func:`match_markings`), and its :func:`alignment` with them.
- :mod:`~pitchcal.evidence.refine`: :func:`refine_with_image`, a point-to-line refinement of the camera against the
  matched pixels (keypoints as the prior, k1 kept only where the image determines it), kept only when it aligns
  better.
- :mod:`~pitchcal.evidence.judge`: :class:`ImageJudge`, candidate cameras judged by the image.
- :mod:`~pitchcal.evidence.confidence`: :func:`image_confidence`, the probability that a camera is right.
- :mod:`~pitchcal.evidence.config`: :class:`ImageRefineConfig`, the settings of all of them.

Pure numpy / OpenCV; pixels are those of the image given (the Calibrator's calibration frame,
:mod:`~pitchcal.evidence.frame`).
"""

from __future__ import annotations

from pitchcal.evidence.confidence import (
    CONFIDENCE_COEFFICIENTS,
    CONFIDENCE_FEATURES,
    confidence_features,
    image_confidence,
)
from pitchcal.evidence.config import ImageRefineConfig
from pitchcal.evidence.frame import (
    CALIBRATION_HEIGHT,
    CALIBRATION_WIDTH,
    calibration_size,
    to_calibration_frame,
)
from pitchcal.evidence.judge import ImageJudge
from pitchcal.evidence.markings import MarkingEvidence, frame_evidence, marking_evidence
from pitchcal.evidence.refine import ImageRefineOutcome, refine_with_image
from pitchcal.evidence.sampling import (
    GROUND_MARKINGS,
    Alignment,
    Samples,
    alignment,
    match_markings,
    projected_samples,
)

__all__ = [
    "CALIBRATION_HEIGHT",
    "CALIBRATION_WIDTH",
    "CONFIDENCE_COEFFICIENTS",
    "CONFIDENCE_FEATURES",
    "GROUND_MARKINGS",
    "Alignment",
    "ImageJudge",
    "ImageRefineConfig",
    "ImageRefineOutcome",
    "MarkingEvidence",
    "Samples",
    "alignment",
    "calibration_size",
    "confidence_features",
    "frame_evidence",
    "image_confidence",
    "marking_evidence",
    "match_markings",
    "projected_samples",
    "refine_with_image",
    "to_calibration_frame",
]
