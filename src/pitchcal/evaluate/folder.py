"""Evaluation of discovered frames: read the files of a GT and a prediction source, score them in batches."""

from __future__ import annotations

import zipfile
from collections.abc import Sequence
from pathlib import Path

from pitchcal.evaluate.discovery import Source, find_ground_truth, find_predictions
from pitchcal.evaluate.records import FrameRecord, evaluate_json_batch
from pitchcal.evaluate.summary import Summary, aggregate
from pitchcal.evaluate.thresholds import DEFAULT_THRESHOLDS, normalise_thresholds

BATCH_FRAMES = 16
"""Frames whose cameras are projected together (amortises numpy's per-call cost; the results are the same)."""


def evaluate_sources(
    gt: Source,
    gt_id: str,
    pred: Source | None,
    pred_name: str | None,
    image_wh: tuple[int, int] = (960, 540),
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
) -> FrameRecord:
    """Read and score one frame; never raises (unreadable files become reasoned records)."""
    return evaluate_sources_batch(gt, [(gt_id, pred_name)], pred, image_wh, thresholds)[0]


def evaluate_sources_batch(
    gt: Source,
    frames: Sequence[tuple[str, str | None]],
    pred: Source | None,
    image_wh: tuple[int, int] = (960, 540),
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
) -> list[FrameRecord]:
    """Read and score ``(GT id, prediction file name or None)`` frames, in order; never raises."""
    out: list[FrameRecord | None] = []
    batch: list[tuple[str, bytes | str, bytes | str | None]] = []
    slots: list[int] = []
    for gt_id, pred_name in frames:
        try:
            gt_text = gt.read(f"{gt_id}.json")
        except (OSError, KeyError, zipfile.BadZipFile) as e:
            out.append(FrameRecord(gt_id, error=f"ground truth: cannot read ({e})", gt_error=True))
            continue
        pred_text: bytes | None = None
        if pred is not None and pred_name is not None:
            try:
                pred_text = pred.read(pred_name)
            except (OSError, KeyError, zipfile.BadZipFile) as e:
                out.append(FrameRecord(gt_id, error=f"prediction: cannot read ({e})"))
                continue
        slots.append(len(out))
        out.append(None)
        batch.append((gt_id, gt_text, pred_text))
    for k, rec in zip(slots, evaluate_json_batch(batch, image_wh, thresholds), strict=True):
        out[k] = rec
    return [r for r in out if r is not None]


def evaluate_folder(
    gt_path: str | Path,
    pred_path: str | Path,
    image_wh: tuple[int, int] = (960, 540),
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
) -> tuple[Summary, list[FrameRecord]]:
    """In-process evaluation of a GT folder/zip against a prediction folder/zip (the CLI without workers)."""
    th = normalise_thresholds(thresholds)
    gt_src, ids = find_ground_truth(gt_path)
    pred_src, preds = find_predictions(pred_path, gt_src.prefix.rstrip("/") or None)
    records: list[FrameRecord] = []
    for k in range(0, len(ids), BATCH_FRAMES):
        chunk = [(i, preds.get(i)) for i in ids[k : k + BATCH_FRAMES]]
        records.extend(evaluate_sources_batch(gt_src, chunk, pred_src, image_wh, th))
    return aggregate(records, th, image_wh), records
