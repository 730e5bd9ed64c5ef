"""Per-frame records: raw GT and camera JSON -> a scored frame, a missing prediction, or a reasoned error."""

from __future__ import annotations

import json
import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pitchcal.camera import Camera, CameraFormatError
from pitchcal.evaluate.ground_truth import GroundTruth, GroundTruthError, scale_annotation
from pitchcal.evaluate.metric import FrameScore, evaluate_polylines
from pitchcal.evaluate.thresholds import DEFAULT_THRESHOLDS
from pitchcal.polylines import PackedPolylines, project_polylines_batch, project_polylines_packed

log = logging.getLogger(__name__)


@dataclass
class FrameRecord:
    """The outcome for one GT frame: a result, a missing prediction, or an error with its reason.

    ``gt_error`` marks a GT that could not be read (the frame is skipped: not counted in ``frames``); a
    prediction error counts as a missing prediction.
    """

    id: str
    result: FrameScore | None = None
    error: str | None = None
    gt_error: bool = False
    warnings: list[str] = field(default_factory=list)

    @property
    def missing(self) -> bool:
        return self.result is None and not self.gt_error

    def to_json(self) -> dict[str, Any]:
        """The ``--per-image`` line: ``{"id", "acc@t", ...}``, ``{"id", "missing": true}`` or with ``error``."""
        out: dict[str, Any] = {"id": self.id}
        if self.result is not None:
            out.update(self.result.to_record())
        elif self.gt_error:
            out["skipped"] = True
        else:
            out["missing"] = True
        if self.error is not None:
            out["error"] = self.error
        if self.warnings:
            out["warnings"] = list(self.warnings)
        return out


def evaluate_json(
    frame_id: str,
    gt_text: bytes | str,
    pred_text: bytes | str | None,
    image_wh: tuple[int, int] = (960, 540),
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
) -> FrameRecord:
    """Score one frame from the raw file contents; never raises (bad input becomes a reasoned record)."""
    return evaluate_json_batch([(frame_id, gt_text, pred_text)], image_wh, thresholds)[0]


def evaluate_json_batch(
    frames: Sequence[tuple[str, bytes | str, bytes | str | None]],
    image_wh: tuple[int, int] = (960, 540),
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
) -> list[FrameRecord]:
    """:func:`evaluate_json` for ``(id, gt_text, pred_text)`` triples, projecting all cameras in one pass."""
    records: list[FrameRecord | None] = []
    todo: list[tuple[int, GroundTruth, Camera]] = []
    for frame_id, gt_text, pred_text in frames:
        parsed = _parse_frame(frame_id, gt_text, pred_text, image_wh)
        if isinstance(parsed, FrameRecord):
            records.append(parsed)
        else:
            todo.append((len(records), *parsed))
            records.append(FrameRecord(frame_id, warnings=_camera_warnings(parsed[1], image_wh)))
    polys: list[PackedPolylines | None]
    try:
        with np.errstate(all="ignore"):
            polys = list(project_polylines_batch([cam for _, _, cam in todo], image_wh))
    except Exception:  # noqa: BLE001 - fall back to one camera at a time to pin the failure on its frame
        log.exception("batch projection failed; projecting frame by frame")
        polys = [None] * len(todo)
    for (k, gt, cam), poly in zip(todo, polys, strict=True):
        rec = records[k]
        assert rec is not None
        try:
            with np.errstate(all="ignore"):
                if poly is None:
                    poly = project_polylines_packed(cam, image_wh)
                rec.result = evaluate_polylines(poly, gt, thresholds)
        except Exception as e:  # noqa: BLE001 - a per-frame failure must not end the batch
            log.exception("frame %s: unexpected failure", rec.id)
            rec.error = f"unexpected: {type(e).__name__}: {e}"
    return [r for r in records if r is not None]


def _parse_frame(
    frame_id: str, gt_text: bytes | str, pred_text: bytes | str | None, image_wh: tuple[int, int]
) -> FrameRecord | tuple[GroundTruth, Camera]:
    """The pixel GT and the camera of a frame, or the record saying why the frame cannot be scored."""
    try:
        gt_obj = json.loads(gt_text)
    except (ValueError, UnicodeDecodeError) as e:
        return FrameRecord(frame_id, error=f"ground truth: not valid JSON ({e})", gt_error=True)
    try:
        gt = scale_annotation(gt_obj, image_wh)
    except GroundTruthError as e:
        return FrameRecord(frame_id, error=f"ground truth: {e}", gt_error=True)
    if pred_text is None:
        return FrameRecord(frame_id)
    try:
        cam = Camera.from_dict(json.loads(pred_text))
    except (ValueError, UnicodeDecodeError) as e:  # CameraFormatError is a ValueError
        kind = "" if isinstance(e, CameraFormatError) else "not valid JSON: "
        return FrameRecord(frame_id, error=f"prediction: {kind}{e}")
    return gt, cam


def _camera_warnings(cam: Camera, image_wh: tuple[int, int]) -> list[str]:
    w, h = image_wh
    if abs(cam.cx - w / 2) > 0.25 * w or abs(cam.cy - h / 2) > 0.25 * h:
        return [
            f"principal point ({cam.cx:g}, {cam.cy:g}) is far from the image centre of {w}x{h}: "
            "is the camera in pixels of another resolution? (it is evaluated as given)"
        ]
    return []
