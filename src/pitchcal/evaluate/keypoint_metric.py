"""The paper's keypoint metric: mean / median L2 in pixels over the keypoints present in both the truth and the
prediction (confidence >= threshold), and detection precision / recall with misses and false points counted
separately."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from pitchcal._io import iter_jsonl
from pitchcal.pitch import NUM_KEYPOINTS

FloatArray = np.ndarray  # float64 unless stated; shapes are given in docstrings


@dataclass
class KeypointMetrics:
    """The paper's keypoint metric over a set of images.

    Attributes:
        threshold: confidence at or above which a predicted keypoint counts as detected.
        images: images scored; missing_predictions: truth images with no prediction (all their points missed).
        true_points: keypoints present in the truth; predicted_points: detected keypoints.
        matched: present in both (the L2 sample); misses: in the truth, not detected; false_points: detected,
            absent from the truth.
        mean_l2_px, median_l2_px: over the matched points (None when there are none).
        precision: matched / predicted_points (None when undefined).
        recall: matched / true_points (None when undefined).
        per_keypoint: (57,) arrays ``matched``, ``misses``, ``false_points`` (int) and ``mean_l2_px`` (NaN if none).
    """

    threshold: float
    images: int
    missing_predictions: int
    true_points: int
    predicted_points: int
    matched: int
    misses: int
    false_points: int
    mean_l2_px: float | None
    median_l2_px: float | None
    precision: float | None
    recall: float | None
    per_keypoint: dict[str, np.ndarray]

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            k: getattr(self, k)
            for k in (
                "threshold", "images", "missing_predictions", "true_points", "predicted_points", "matched",
                "misses", "false_points", "mean_l2_px", "median_l2_px", "precision", "recall",
            )
        }  # fmt: skip
        d["per_keypoint"] = {
            k: [None if isinstance(x, float) and math.isnan(x) else x for x in v.tolist()]
            for k, v in self.per_keypoint.items()
        }
        return d


def keypoint_errors(
    truth: npt.ArrayLike, pred: npt.ArrayLike, confidence: npt.ArrayLike | None = None, threshold: float = 0.5
) -> tuple[FloatArray, npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """Per-keypoint comparison of one image.

    Args:
        truth: (57, 2) px, NaN = absent. pred: (57, 2) px, NaN = not predicted. confidence: (57,) or None (= 1).
        threshold: a predicted point is detected when its confidence is >= threshold and its position finite.

    Returns:
        ``(l2, present, detected)``: (57,) L2 px (NaN unless both present), (57,) truth present, (57,) detected.

    >>> t = np.full((57, 2), np.nan); t[0] = (10, 10); t[1] = (0, 0)
    >>> p = np.full((57, 2), np.nan); p[0] = (13, 14); p[2] = (5, 5)
    >>> l2, present, detected = keypoint_errors(t, p)
    >>> float(l2[0]), int(present.sum()), int(detected.sum())
    (5.0, 2, 2)
    """
    t = np.asarray(truth, dtype=np.float64)
    p = np.asarray(pred, dtype=np.float64)
    if t.shape != (NUM_KEYPOINTS, 2) or p.shape != (NUM_KEYPOINTS, 2):
        raise ValueError(f"expected truth and pred of shape (57, 2), got {t.shape} and {p.shape}")
    c = np.ones(NUM_KEYPOINTS) if confidence is None else np.asarray(confidence, dtype=np.float64)
    if c.shape != (NUM_KEYPOINTS,):
        raise ValueError(f"expected confidence of shape (57,), got {c.shape}")
    present = np.asarray(np.isfinite(t).all(axis=1), dtype=bool)
    with np.errstate(invalid="ignore"):
        detected = np.asarray(np.isfinite(p).all(axis=1) & (c >= threshold), dtype=bool)
    both = present & detected
    l2 = np.full(NUM_KEYPOINTS, np.nan)
    l2[both] = np.hypot(*(p[both] - t[both]).T)
    return l2, present, detected


def evaluate_keypoints(
    pairs: Iterable[tuple[npt.ArrayLike, npt.ArrayLike | None, npt.ArrayLike | None]], threshold: float = 0.5
) -> KeypointMetrics:
    """The keypoint metric over images given as ``(truth (57,2), pred (57,2) or None, confidence (57,) or None)``.

    A ``None`` prediction is an image the detector gave nothing for: all its true points are misses.
    """
    n_img = n_missing = 0
    matched = np.zeros(NUM_KEYPOINTS, dtype=np.int64)
    misses = np.zeros(NUM_KEYPOINTS, dtype=np.int64)
    false_pts = np.zeros(NUM_KEYPOINTS, dtype=np.int64)
    l2_sum = np.zeros(NUM_KEYPOINTS)
    all_l2: list[FloatArray] = []
    for truth, pred, conf in pairs:
        n_img += 1
        if pred is None:
            n_missing += 1
            pred = np.full((NUM_KEYPOINTS, 2), np.nan)
        l2, present, detected = keypoint_errors(truth, pred, conf, threshold)
        both = present & detected
        matched += both
        misses += present & ~detected
        false_pts += detected & ~present
        l2_sum[both] += l2[both]
        all_l2.append(l2[both])
    l2s = np.concatenate(all_l2) if all_l2 else np.zeros(0)
    m, mi, fa = int(matched.sum()), int(misses.sum()), int(false_pts.sum())
    with np.errstate(invalid="ignore", divide="ignore"):
        per_mean = np.where(matched > 0, l2_sum / matched, np.nan)
    return KeypointMetrics(
        threshold=float(threshold),
        images=n_img,
        missing_predictions=n_missing,
        true_points=m + mi,
        predicted_points=m + fa,
        matched=m,
        misses=mi,
        false_points=fa,
        mean_l2_px=float(l2s.mean()) if len(l2s) else None,
        median_l2_px=float(np.median(l2s)) if len(l2s) else None,
        precision=m / (m + fa) if m + fa else None,
        recall=m / (m + mi) if m + mi else None,
        per_keypoint={
            "matched": matched,
            "misses": misses,
            "false_points": false_pts,
            "mean_l2_px": per_mean,
        },
    )


def keypoints_from_record(record: Mapping[str, Any]) -> tuple[FloatArray, FloatArray | None]:
    """A keypoints JSONL record -> ``((57, 2) px with NaN for null, (57,) confidence or None)``.

    Raises:
        ValueError: no ``keypoints`` list of 57 entries, or a malformed entry / confidence list.
    """
    kps = record.get("keypoints")
    if not isinstance(kps, list) or len(kps) != NUM_KEYPOINTS:
        raise ValueError(f"'keypoints' must be a list of {NUM_KEYPOINTS} entries")
    out = np.full((NUM_KEYPOINTS, 2), np.nan)
    for i, kp in enumerate(kps):
        if kp is None:
            continue
        if not isinstance(kp, (list, tuple)) or len(kp) < 2:
            raise ValueError(f"keypoint {i}: expected [x, y] or null, got {kp!r}")
        try:
            out[i] = float(kp[0]), float(kp[1])
        except (TypeError, ValueError):
            raise ValueError(f"keypoint {i}: non-numeric {kp!r}") from None
    conf_raw = record.get("confidence")
    if conf_raw is None:
        return out, None
    if not isinstance(conf_raw, list) or len(conf_raw) != NUM_KEYPOINTS:
        raise ValueError(f"'confidence' must be a list of {NUM_KEYPOINTS} numbers")
    try:
        conf = np.array([np.nan if c is None else float(c) for c in conf_raw])
    except (TypeError, ValueError):
        raise ValueError("'confidence' holds a non-number") from None
    return out, conf


class KeypointFileError(ValueError):
    """A keypoints JSONL that cannot be read at all (the message names its role and path)."""


def read_keypoint_file(
    path: Path, role: str, errors: list[dict[str, str]]
) -> dict[str, tuple[FloatArray, FloatArray | None]]:
    """A keypoints JSONL -> {id: (keypoints, confidences)} (:func:`keypoints_from_record`). A line that cannot be
    read is added to ``errors`` (``{"id": "<file>:<line>" or the record's id, "error": "<role>: why"}``) and passed
    over, so one bad record does not lose the others.

    Raises:
        KeypointFileError: the file cannot be read at all.
    """
    out: dict[str, tuple[FloatArray, FloatArray | None]] = {}
    try:
        for n, rec, _why in iter_jsonl(path):
            if not isinstance(rec, dict) or "id" not in rec:
                errors.append({"id": f"{path.name}:{n}", "error": f"{role}: not a JSON record with an id"})
                continue
            frame_id = str(rec["id"])
            if "error" in rec:
                errors.append({"id": frame_id, "error": f"{role}: {rec['error']}"})
                continue
            try:
                out[frame_id] = keypoints_from_record(rec)
            except ValueError as e:
                errors.append({"id": frame_id, "error": f"{role}: {e}"})
    except OSError as e:
        raise KeypointFileError(f"cannot read {role} file {path}: {e}") from None
    return out


@dataclass
class KeypointFileReport:
    """:func:`evaluate_keypoint_files`' answer: the metric, the records passed over (``errors``, as
    :func:`read_keypoint_file` lists them) and the predicted ids without a truth (``unmatched``, sorted; ignored)."""

    metrics: KeypointMetrics
    errors: list[dict[str, str]]
    unmatched: list[str]


def evaluate_keypoint_files(truth: Path, pred: Path, threshold: float = 0.5) -> KeypointFileReport:
    """The keypoint metric of a predicted keypoints JSONL against a truth one (``pitchcal evaluate-keypoints``):
    every truth id counts, a truth id without a prediction is a missing prediction.

    Raises:
        KeypointFileError: either file cannot be read at all.
    """
    errors: list[dict[str, str]] = []
    truths = read_keypoint_file(truth, "truth", errors)
    preds = read_keypoint_file(pred, "prediction", errors)
    pairs: list[tuple[npt.ArrayLike, npt.ArrayLike | None, npt.ArrayLike | None]] = []
    for frame_id in sorted(truths):
        t_kp, _ = truths[frame_id]
        p = preds.get(frame_id)
        pairs.append((t_kp, None, None) if p is None else (t_kp, p[0], p[1]))
    return KeypointFileReport(evaluate_keypoints(pairs, threshold), errors, sorted(set(preds) - set(truths)))
