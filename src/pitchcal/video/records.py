"""What the video stages hand each other and write: per-frame results in, stabilised frames and shots out.

:class:`FrameCalibration` is a detector's answer for one frame (any detector; ``raw.jsonl`` holds them),
:class:`StableFrame` one line of ``cameras.jsonl`` (:func:`read_cameras_jsonl` reads them back), :class:`Shot` one
entry of ``summary.json``'s shots.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pitchcal._io import iter_jsonl
from pitchcal.camera import Camera

log = logging.getLogger(__name__)

FloatArray = np.ndarray

__all__ = ["FloatArray", "FrameCalibration", "Shot", "StableFrame", "read_cameras_jsonl", "runs_concurrently", "takes_evidence",
           "takes_signatures"]


@dataclass
class FrameCalibration:
    """One frame's single-image calibration, from any detector.

    Attributes:
        index: frame index in the video (0-based, counting every decoded frame).
        camera: the frame's camera in its own pixels, or None.
        confidence: in [0, 1].
        keypoints: (57, 3) float64 x, y px and confidence of the keypoints the camera was fitted on (NaN =
            not used), or None when the detector gives none.
        reason: why there is no camera (free text or an enum name), None when there is one; ``"followed"``
            for a camera followed on the markings from the previous frame (:mod:`pitchcal.video.follow`).
        timestamp: seconds from the start of the video.
        on_marking: the share of the camera's projected markings on the frame's marking pixels
            (:class:`pitchcal.evidence.Alignment`), None when the detector does not say.
    """

    index: int
    camera: Camera | None
    confidence: float = 0.0
    keypoints: FloatArray | None = None
    reason: str | None = None
    timestamp: float | None = None
    on_marking: float | None = None

    def to_record(self) -> dict[str, Any]:
        kp = None
        if self.keypoints is not None:
            kp = [[None if not np.isfinite(v) else round(float(v), 3) for v in row] for row in self.keypoints]
        return {
            "index": self.index,
            "timestamp": self.timestamp,
            "camera": None if self.camera is None else self.camera.to_dict(),
            "confidence": float(self.confidence),
            "reason": self.reason,
            "keypoints": kp,
            "on_marking": None if self.on_marking is None else round(float(self.on_marking), 4),
        }

    @classmethod
    def from_record(cls, rec: dict[str, Any]) -> FrameCalibration:
        kp = rec.get("keypoints")
        kpa = (
            None if kp is None else np.array([[np.nan if v is None else v for v in row] for row in kp], float)
        )
        cam = rec.get("camera")
        return cls(
            index=int(rec["index"]),
            camera=None if cam is None else Camera.from_dict(cam),
            confidence=float(rec.get("confidence") or 0.0),
            keypoints=kpa,
            reason=rec.get("reason"),
            timestamp=rec.get("timestamp"),
            on_marking=rec.get("on_marking"),
        )


@dataclass
class StableFrame:
    """One frame of the stabilised output.

    Attributes:
        index, timestamp: as in :class:`FrameCalibration`. camera: the stabilised camera or None.
        confidence: the frame's own confidence (measured), or a reduced one for filled frames.
        shot: shot id (0-based, in order). source: ``"measured"`` (had a per-frame camera, kept), ``"filled"``
            (no usable per-frame camera; interpolated inside its shot) or ``"none"``.
        reason: why there is no camera, or why a measured camera was replaced (``"outlier"``).
        alternative: the parameter smoother's frame where this one came from the ground step
            (:mod:`pitchcal.video.ground`); the image check keeps, per shot, the track that fits the markings
            better. Not written.
    """

    index: int
    timestamp: float | None
    camera: Camera | None
    confidence: float
    shot: int
    source: str
    reason: str | None = None
    alternative: StableFrame | None = None

    def to_record(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "timestamp": self.timestamp,
            "camera": None if self.camera is None else self.camera.to_dict(),
            "confidence": round(float(self.confidence), 4),
            "shot": self.shot,
            "source": self.source,
            "reason": self.reason,
        }


@dataclass
class Shot:
    """A run of frames between two cuts (positions ``start..stop-1`` in the result list)."""

    id: int
    start: int
    stop: int
    centre: FloatArray | None = None
    fixed_centre: bool = False
    measured: int = 0
    filled: int = 0
    outliers: int = 0
    residual_px: float = float("nan")
    reliable: bool = True
    consensus: int | None = None
    smoothing: str = "none"
    """How the shot was stabilised: ``ground`` (its pitch image smoothed, :mod:`pitchcal.video.ground`),
    ``parameters`` (camera parameters smoothed), or ``none: why`` (the per-frame cameras kept)."""
    narrowed: int = 0
    """Frames smoothed with the narrower window, where the image check preferred the per-frame cameras
    (:mod:`pitchcal.video.narrow`)."""

    def to_dict(self, indices: Sequence[int]) -> dict[str, Any]:
        return {
            "id": self.id,
            "first_frame": int(indices[self.start]),
            "last_frame": int(indices[self.stop - 1]),
            "frames": self.stop - self.start,
            "measured": self.measured,
            "filled": self.filled,
            "outliers": self.outliers,
            "fixed_centre": self.fixed_centre,
            "reliable": self.reliable,
            "consensus": self.consensus,
            "smoothing": self.smoothing,
            "narrowed": self.narrowed,
            "centre_m": None if self.centre is None else [round(float(v), 3) for v in self.centre],
            "residual_px": None if not math.isfinite(self.residual_px) else round(self.residual_px, 3),
        }


def read_cameras_jsonl(path: str | Path) -> dict[int, tuple[Camera | None, dict[str, Any]]]:
    """``cameras.jsonl`` (of :func:`pitchcal.video.process_video`) -> frame index -> (camera or None, the record)."""
    out: dict[int, tuple[Camera | None, dict[str, Any]]] = {}
    for n, rec, why in iter_jsonl(path):  # bad bytes: a bad line
        try:
            if why is not None or not isinstance(rec, dict):
                raise ValueError(why or "not a JSON object")
            cam = rec.get("camera")
            out[int(rec["index"])] = (None if cam is None else Camera.from_dict(cam), rec)
        except (KeyError, TypeError, ValueError) as e:
            log.warning("%s line %d: %s", path, n, e)
    return out


def takes_evidence(detect: Callable[..., Any]) -> bool:
    """Whether a video detector is to be given the frames' marking evidence too
    (:data:`pitchcal.video.pipeline.Detector`)."""
    return bool(getattr(detect, "takes_evidence", False))


def takes_signatures(detect: Callable[..., Any]) -> bool:
    """Whether a video detector is to be given the frames' cut signatures too, after their evidence (the keyframe
    follower; :data:`pitchcal.video.pipeline.Detector`)."""
    return bool(getattr(detect, "takes_signatures", False))


def runs_concurrently(detect: Callable[..., Any]) -> bool:
    """Whether a video detector may be called from two threads at once (its ``concurrent`` attribute,
    :data:`pitchcal.video.pipeline.Detector`)."""
    return bool(getattr(detect, "concurrent", False))
