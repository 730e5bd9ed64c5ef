"""The SoccerNet Camera Calibration metric, numerically identical to the official evaluator, and the keypoint metric.

Camera metric (``../shared/docs/soccernet-metric.md``; the official ``evalai_camera.py`` / ``evaluate_camera.py``):
the ground truth (GT) is scaled by ``(W−1, H−1)`` with empty classes dropped; the predicted camera is projected
once with the metric's sampling and clipping (:func:`pitchcal.polylines.project_polylines_packed`); a class is
a true positive (TP) at threshold ``t`` when every GT point of it is strictly closer than ``t`` px to its
predicted polyline, a false positive (FP) when predicted but absent from the GT or too far, a false negative
(FN) when annotated but not predicted; accuracy = TP / (TP + FP + FN) in float32; the 180°-mirrored labels are
evaluated too and kept unless the original is strictly better; frames without a prediction are left out of the
mean and only lower the completeness; Score = completeness x Acc@5 (float32, as the official code computes it).

Keypoint metric (the paper's): mean / median L2 in pixels over the keypoints present in both the truth and the
prediction (confidence >= threshold), and detection precision / recall with misses and false points counted
separately.

Modules, in data-flow order: :mod:`~pitchcal.evaluate.thresholds` (defaults, the Score's 5 px, key names),
:mod:`~pitchcal.evaluate.ground_truth` (the class table, the official scaling), :mod:`~pitchcal.evaluate.metric`
(one frame), :mod:`~pitchcal.evaluate.records` (raw JSON -> per-frame records), :mod:`~pitchcal.evaluate.summary`
(the data-set figures), :mod:`~pitchcal.evaluate.discovery` (GT and prediction files in folders, zips,
``cameras.jsonl``), :mod:`~pitchcal.evaluate.folder` (discovered frames -> records -> summary) and
:mod:`~pitchcal.evaluate.keypoint_metric`; :mod:`~pitchcal.evaluate.homography_iou` is the WorldCup 2014 benchmark's
IoU_part / IoU_whole of field homographies, :mod:`~pitchcal.evaluate.point_metric` the labelled-point metric of real
frames, and :mod:`~pitchcal.evaluate.oracle` the engine over annotation folders (oracle inputs, the simulated
detector); these two are imported by name (``from pitchcal.evaluate.oracle import ...``), not re-exported here.
"""

from pitchcal.evaluate.discovery import (
    NOT_FRAMES,
    DiscoveryError,
    Source,
    cameras_jsonl_predictions,
    find_ground_truth,
    find_predictions,
)
from pitchcal.evaluate.folder import BATCH_FRAMES, evaluate_folder, evaluate_sources, evaluate_sources_batch
from pitchcal.evaluate.ground_truth import CLASS_ORDER, GroundTruth, GroundTruthError, scale_annotation
from pitchcal.evaluate.homography_iou import (
    HomographyFileError,
    IouSummary,
    evaluate_homography_folders,
    homography_ious,
)
from pitchcal.evaluate.keypoint_metric import (
    KeypointFileError,
    KeypointFileReport,
    KeypointMetrics,
    evaluate_keypoint_files,
    evaluate_keypoints,
    keypoint_errors,
    keypoints_from_record,
)
from pitchcal.evaluate.metric import (
    FrameScore,
    evaluate_camera,
    evaluate_polylines,
    point_polyline_distances,
)
from pitchcal.evaluate.records import FrameRecord, evaluate_json, evaluate_json_batch
from pitchcal.evaluate.summary import Summary, aggregate
from pitchcal.evaluate.thresholds import (
    DEFAULT_THRESHOLDS,
    SCORE_THRESHOLD,
    normalise_thresholds,
    threshold_key,
)

__all__ = [
    "BATCH_FRAMES",
    "CLASS_ORDER",
    "DEFAULT_THRESHOLDS",
    "NOT_FRAMES",
    "SCORE_THRESHOLD",
    "DiscoveryError",
    "FrameRecord",
    "FrameScore",
    "GroundTruth",
    "GroundTruthError",
    "HomographyFileError",
    "IouSummary",
    "KeypointFileError",
    "KeypointFileReport",
    "KeypointMetrics",
    "Source",
    "Summary",
    "aggregate",
    "cameras_jsonl_predictions",
    "evaluate_camera",
    "evaluate_folder",
    "evaluate_homography_folders",
    "evaluate_json",
    "evaluate_json_batch",
    "evaluate_keypoint_files",
    "evaluate_keypoints",
    "evaluate_polylines",
    "evaluate_sources",
    "evaluate_sources_batch",
    "find_ground_truth",
    "find_predictions",
    "homography_ious",
    "keypoint_errors",
    "keypoints_from_record",
    "normalise_thresholds",
    "point_polyline_distances",
    "scale_annotation",
    "threshold_key",
]
