"""Data-set figures from per-frame records, as the official evaluator computes them (float32 means)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from pitchcal.evaluate.ground_truth import CLASS_ORDER
from pitchcal.evaluate.records import FrameRecord
from pitchcal.evaluate.thresholds import DEFAULT_THRESHOLDS, SCORE_THRESHOLD, threshold_key


@dataclass
class Summary:
    """Data-set figures, as the official evaluator computes them (float32 means), plus the error list."""

    thresholds: tuple[float, ...]
    frames: int
    predicted: int
    completeness: float
    accuracy: dict[float, float | None]
    precision: dict[float, float | None]
    recall: dict[float, float | None]
    score: float | None
    per_class: dict[str, dict[str, float | None]]
    errors: list[dict[str, str]]
    warnings: list[dict[str, str]]
    image_wh: tuple[int, int] = (960, 540)

    def to_dict(self) -> dict[str, Any]:
        """The ``--json`` document: frames, predicted, completeness, acc@t, precision@t, recall@t, score, ..."""
        out: dict[str, Any] = {
            "frames": self.frames,
            "predicted": self.predicted,
            "completeness": self.completeness,
        }
        for t in self.thresholds:
            out[f"acc@{threshold_key(t)}"] = self.accuracy[t]
        for t in self.thresholds:
            out[f"precision@{threshold_key(t)}"] = self.precision[t]
        for t in self.thresholds:
            out[f"recall@{threshold_key(t)}"] = self.recall[t]
        out["score"] = self.score
        out["per_class"] = self.per_class
        out["errors"] = self.errors
        out["warnings"] = self.warnings
        out["thresholds"] = list(self.thresholds)
        out["image_wh"] = list(self.image_wh)
        return out


def _f32_mean(values: list[Any]) -> float | None:
    """``np.mean`` of the official per-frame list (float32 values; a Python ``0.`` for empty frames)."""
    if not values:
        return None
    if all(isinstance(v, np.float32) for v in values):
        return float(np.mean(np.array(values, dtype=np.float32)))
    return float(np.mean(np.array([float(v) for v in values], dtype=np.float64)))


def aggregate(
    records: Iterable[FrameRecord],
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
    image_wh: tuple[int, int] = (960, 540),
) -> Summary:
    """Combine per-frame records (in GT order) into the official data-set figures.

    ``frames`` counts readable GT frames; missing or unreadable predictions lower the completeness and are left
    out of the means; ``score = completeness x Acc@5`` in float32 (NumPy's promotion of a Python float and a
    float32). Per-class accuracy / precision / recall come from the summed per-class point confusions.
    """
    th = tuple(float(t) for t in thresholds)
    n_t = len(th)
    accs: list[list[Any]] = [[] for _ in th]
    precs: list[list[Any]] = [[] for _ in th]
    recs: list[list[Any]] = [[] for _ in th]
    class_sum = np.zeros((len(CLASS_ORDER), n_t, 3), dtype=np.float64)
    class_seen = np.zeros(len(CLASS_ORDER), dtype=bool)
    frames = predicted = 0
    errors: list[dict[str, str]] = []
    warnings: list[dict[str, str]] = []
    for rec in records:
        if rec.error is not None:
            errors.append({"id": rec.id, "error": rec.error})
        warnings.extend({"id": rec.id, "warning": w} for w in rec.warnings)
        if rec.gt_error:
            continue
        frames += 1
        res = rec.result
        if res is None:
            continue
        if tuple(float(t) for t in res.thresholds) != th:
            raise ValueError(
                f"frame {rec.id} was evaluated at {res.thresholds.tolist()}, expected {list(th)}"
            )
        predicted += 1
        for i in range(n_t):
            accs[i].append(0.0 if res.empty else res.accuracy[i])
            if not np.isnan(res.precision[i]):
                precs[i].append(res.precision[i])
            if not np.isnan(res.recall[i]):
                recs[i].append(res.recall[i])
        class_sum += res.class_points
        class_seen |= res.class_points.sum(axis=(1, 2)) > 0
    completeness = predicted / frames if frames else 0.0
    accuracy = {t: _f32_mean(accs[i]) for i, t in enumerate(th)}
    precision = {t: _f32_mean(precs[i]) for i, t in enumerate(th)}
    recall = {t: _f32_mean(recs[i]) for i, t in enumerate(th)}
    score: float | None = None
    if SCORE_THRESHOLD in accuracy and accuracy[SCORE_THRESHOLD] is not None:
        score = float(np.float32(completeness) * np.float32(accuracy[SCORE_THRESHOLD]))
    per_class: dict[str, dict[str, float | None]] = {}
    for c in np.flatnonzero(class_seen):
        entry: dict[str, float | None] = {}
        for i, t in enumerate(th):
            tp, fp, fn = class_sum[c, i]
            k = threshold_key(t)
            entry[f"acc@{k}"] = tp / (tp + fp + fn) if tp + fp + fn > 0 else None
            entry[f"precision@{k}"] = tp / (tp + fp) if tp + fp > 0 else None
            entry[f"recall@{k}"] = tp / (tp + fn) if tp + fn > 0 else None
        per_class[CLASS_ORDER[c]] = entry
    return Summary(
        th, frames, predicted, completeness, accuracy, precision, recall, score, per_class, errors, warnings,
        image_wh,
    )  # fmt: skip
