"""One image's detections -> its camera: thresholds, the calibration frame, the engine, the image's own markings.

:class:`FrameSolver` is the solver half of :class:`pitchcal.Calibrator`: plain settings (it pickles, so worker
processes run it as they are) and pure numpy/OpenCV/SciPy (no model, no torch).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field, replace

import numpy as np

from pitchcal.calibrate import CalibrationResult, SolverConfig, calibrate
from pitchcal.evidence import (
    ImageJudge,
    MarkingEvidence,
    calibration_size,
    confidence_features,
    image_confidence,
    to_calibration_frame,
)
from pitchcal.models.heatmaps import resize_points
from pitchcal.pipeline.result import ImageResult
from pitchcal.pitch import LINE_MODEL_CLASSES, Marking

log = logging.getLogger(__name__)

__all__ = ["DETECTOR_SOLVER", "FrameSolver"]

DETECTOR_SOLVER = SolverConfig(
    ransac_threshold_px=10.0,
    refine_inlier_px=10.0,
    refine_keypoint_groups=("line-line", "line-conic", "tangent"),
)
"""The engine's settings for heatmap detections: their gross errors and spread (median ~4 px at 960 x 540 for
the embedded model) are larger than annotators' clicks, so the homography filter and the refinement's inlier
gate are wider than the paper's 5 px; the 13 "extra" points (centre and penalty marks, circle quarter points:
no visible intersection marks them) seed the solver but stay out of the final refinement. Measured on 200
synthetic frames of a validation seed (2000003), default model with flip test: Score 0.732 -> 0.749."""


@dataclass(frozen=True)
class FrameSolver:
    """Detections of one image -> :class:`ImageResult` (the settings are :class:`pitchcal.Calibrator`'s).

    Attributes:
        solver: the calibration engine's settings.
        min_keypoint_confidence: decoded keypoints with a lower peak are dropped.
        min_line_confidence: lines with a lower presence are not given to the engine.
        lines_below: with ``refine_image``, lines are a second opinion below this image confidence.
        refine_image: refine the camera against the image's marking pixels; the confidence is then the image's.
        min_confidence: cameras with a lower confidence are not returned (``LOW_CONFIDENCE``).
    """

    solver: SolverConfig = field(default_factory=lambda: DETECTOR_SOLVER)
    min_keypoint_confidence: float = 0.1
    min_line_confidence: float = 0.5
    lines_below: float = 0.9
    refine_image: bool = True
    min_confidence: float = 0.0

    def solve(
        self,
        id: str,
        img: np.ndarray,
        kp: np.ndarray,
        lines: np.ndarray | None,
        evidence: MarkingEvidence | None = None,
    ) -> ImageResult:
        """Threshold, map to the calibration frame, calibrate, and bring the camera back to the image's pixels.

        Args:
            img: (H, W, 3) uint8 BGR. kp: (57, 3) x, y (image px), confidence. lines: (23, 2, 3) or None.
            evidence: the image's marking evidence when the caller has it already (the video pipeline makes it
                once per frame for following and the image check): not made again here.
        """
        h, w = img.shape[:2]
        src = (w, h)
        calib_wh = calibration_size(src)
        kp = kp.copy()
        kp[kp[:, 2] < self.min_keypoint_confidence] = np.nan
        kp_c = kp.copy()
        kp_c[:, :2] = resize_points(kp[:, :2], src, calib_wh)
        line_obs: dict[Marking, np.ndarray] = {}
        used_lines: dict[Marking, np.ndarray] = {}
        if lines is not None:
            for j, m in enumerate(LINE_MODEL_CLASSES):
                seg = lines[j]
                if seg[0, 2] >= self.min_line_confidence and np.all(np.isfinite(seg[:, :2])):
                    if np.linalg.norm(seg[0, :2] - seg[1, :2]) < 4.0:
                        continue  # a collapsed segment gives no direction
                    used_lines[m] = seg[:, :2].copy()
                    line_obs[m] = resize_points(seg[:, :2], src, calib_wh)
        t0 = time.perf_counter()
        # the image is resized here; its marking evidence is made when the engine first asks the judge
        judge = None
        if self.refine_image:
            judge = ImageJudge(kp_c, to_calibration_frame(img) if evidence is None else None, evidence=evidence)
        t_resize = time.perf_counter() - t0
        try:
            res, confidence, with_lines = self._calibrate_judged(kp_c, line_obs, calib_wh, judge)
        except Exception as e:  # noqa: BLE001 - the per-image boundary: a solver bug must not stop a batch
            log.exception("calibration of %s failed", id)
            return ImageResult(
                id, None, 0.0, kp, None, used_lines, f"UNEXPECTED: {type(e).__name__}: {e}", src
            )
        if not with_lines:
            used_lines = {}
        t_cal = time.perf_counter() - t0 - t_resize - (judge.seconds if judge is not None else 0.0)
        refinement = None
        if judge is not None and res.camera is not None:
            outcome = judge.refine(res.camera)
            refinement = outcome.to_dict()
            refinement["engine_confidence"] = round(float(res.confidence), 4)
            refinement["judged_candidates"] = judge.calls
            if line_obs:
                refinement["lines_used"] = with_lines
            if outcome.accepted:
                res = replace(res, camera=outcome.camera)
        t_img = t_resize + judge.seconds if judge is not None else 0.0
        low = res.camera is not None and confidence < self.min_confidence
        cam = res.camera.rescaled(src, from_wh=calib_wh) if res.camera is not None and not low else None
        if low:
            reason: str | None = f"LOW_CONFIDENCE: {confidence:.3f} < {self.min_confidence:g}"
        elif cam is None:
            reason = res.reason.name if res.reason is not None else "UNEXPECTED"
        else:
            reason = None
        return ImageResult(
            id=id,
            camera=cam,
            confidence=float(confidence) if cam is not None or low else 0.0,
            keypoints=kp,
            inliers=np.asarray(res.inliers, dtype=bool),
            lines=used_lines,
            reason=reason,
            image_wh=src,
            calibration=res,
            timings={"calibrate": t_cal, "refine_image": t_img},
            image_refinement=refinement,
        )

    def _calibrate_judged(
        self,
        kp: np.ndarray,
        line_obs: dict[Marking, np.ndarray],
        calib_wh: tuple[int, int],
        judge: ImageJudge | None,
    ) -> tuple[CalibrationResult, float, bool]:
        """The engine on the keypoints, and with the lines too where the image doubts that camera
        (``lines_below``) -> (result, its confidence, whether lines made it)."""

        def scored(r: CalibrationResult) -> float:
            if r.camera is None:
                return -1.0
            if judge is None:
                return float(r.confidence)
            return image_confidence(confidence_features(judge.refine(r.camera).features, r.confidence))

        res = calibrate(kp, None, None, calib_wh, self.solver, judge)
        conf = scored(res)
        doubt = conf < self.lines_below if judge is not None else res.camera is None
        if not line_obs or not doubt:
            return res, max(conf, 0.0), False
        res_l = calibrate(kp, line_obs, None, calib_wh, self.solver, judge)
        conf_l = scored(res_l)
        if conf_l > conf:
            return res_l, conf_l, True
        return res, max(conf, 0.0), False


