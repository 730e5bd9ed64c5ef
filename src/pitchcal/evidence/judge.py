"""The image as the judge of candidate cameras: each refined against the marking pixels and scored by the image
confidence."""

from __future__ import annotations

import time

import numpy as np

from pitchcal.camera import Camera
from pitchcal.evidence.confidence import confidence_features, image_confidence
from pitchcal.evidence.config import ImageRefineConfig
from pitchcal.evidence.markings import MarkingEvidence, marking_evidence
from pitchcal.evidence.refine import ImageRefineOutcome, refine_with_image

__all__ = [
    "ImageJudge",
]


class ImageJudge:
    """Candidate cameras judged by the image, for ``calibrate(judge=...)``: the calibrated probability that a
    camera is right once refined against the marking pixels (:func:`refine_with_image`, the engine's own
    confidence left out: the candidates are compared on the image alone). Outcomes are kept, so the camera the
    engine finally returns is not refined twice (:meth:`refine`).

    Args:
        keypoints: (57, 3) the detected keypoints, in the image's pixels.
        image_bgr: (H, W, 3) uint8; or give ``evidence`` computed before.
    """

    def __init__(
        self,
        keypoints: np.ndarray,
        image_bgr: np.ndarray | None = None,
        config: ImageRefineConfig = ImageRefineConfig(),
        evidence: MarkingEvidence | None = None,
    ) -> None:
        if evidence is None and image_bgr is None:
            raise ValueError("give image_bgr or evidence")
        self._image = image_bgr
        self._evidence = evidence
        self.keypoints = keypoints
        self.config = config
        self.calls = 0
        self.seconds = 0.0
        """Time spent on the image: the marking evidence and each candidate's refinement (for cost accounting)."""
        self._outcomes: dict[bytes, ImageRefineOutcome] = {}

    @property
    def evidence(self) -> MarkingEvidence:
        """The image's marking evidence, made on first use (a frame the engine finds no camera for needs none)."""
        if self._evidence is None:
            assert self._image is not None
            t = time.perf_counter()
            self._evidence = marking_evidence(self._image, self.config)
            self.seconds += time.perf_counter() - t
        return self._evidence

    def refine(self, camera: Camera) -> ImageRefineOutcome:
        """:func:`refine_with_image` of ``camera`` (computed once per camera)."""
        key = np.concatenate(
            [[camera.fx, camera.fy, camera.cx, camera.cy], camera.rotation.ravel(), camera.position,
             camera.distortion]
        ).tobytes()  # fmt: skip
        if key not in self._outcomes:
            evidence = self.evidence
            t = time.perf_counter()
            self._outcomes[key] = refine_with_image(camera, self.keypoints, None, self.config, evidence)
            self.seconds += time.perf_counter() - t
        return self._outcomes[key]

    def __call__(self, camera: Camera) -> float:
        self.calls += 1
        return image_confidence(confidence_features(self.refine(camera).features, 0.0))
