"""What a derivation produces: :class:`Derived`, the keypoint source names, and the per-point working state."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pitchcal.geometry.conics import EllipseFit
from pitchcal.pitch import LINE_CONIC_SOURCES, NUM_KEYPOINTS, NUM_LINES, TANGENT_SOURCES, Marking

FloatArray = np.ndarray

SOURCE_LINE_LINE = "line-line"
SOURCE_LINE_CONIC = "line-conic"
SOURCE_TANGENT = "tangent"
SOURCE_HOMOGRAPHY = "homography"

CONIC_DERIVED_INDICES: tuple[int, ...] = tuple(
    sorted([*map(int, LINE_CONIC_SOURCES), *map(int, TANGENT_SOURCES)])
)
"""Indices of the analytically derived conic points (line-conic and tangent)."""


@dataclass
class Derived:
    """Everything derived from one annotation (see :mod:`pitchcal.annotations` for how).

    Attributes:
        image_wh: (W, H) pixels.
        keypoints: (57, 2) pixels, NaN = missing (after the margin filter).
        sources: 57 x ``"line-line" | "line-conic" | "tangent" | "homography" | None``.
        quality: (57,) confidence in [0, 1] that the point is right (NaN where missing).
        lines: (23, 2, 2) segment extremities per ``LINE_MODEL_CLASSES`` (orderless), NaN = missing.
        line_points / conic_points: the annotated pixels per straight / conic class, after the relabellings.
        remapped: the 180° left/right remap was applied. warnings: why points are missing, repairs, rejections.
        unknown_classes: classes the pitch model does not know (e.g. 'Line unknown').
        conics: the accepted ellipse fits. homography: the trusted ground homography (world m -> px) or None.
        reflection: None, ``"repaired"`` or ``"inconsistent"``.
        raw_keypoints: (57, 2) the points before the margin filter (NaN where not derived).
    """

    image_wh: tuple[int, int]
    keypoints: FloatArray
    sources: list[str | None]
    quality: FloatArray
    lines: FloatArray
    line_points: dict[Marking, FloatArray]
    conic_points: dict[Marking, FloatArray]
    remapped: bool
    warnings: list[str]
    unknown_classes: list[str]
    conics: dict[Marking, EllipseFit] = field(default_factory=dict)
    homography: FloatArray | None = None
    reflection: str | None = None
    raw_keypoints: FloatArray | None = None

    def to_record(self, id: str) -> dict[str, Any]:  # noqa: A002 - the record's key
        """The JSONL record of ``pitchcal keypoints``."""

        def r(v: float) -> float:
            return round(float(v), 3) + 0.0  # no "-0.0" in the JSON

        kps = [None if not np.all(np.isfinite(p)) else [r(p[0]), r(p[1])] for p in self.keypoints]
        lines = [None if not np.all(np.isfinite(s)) else [[r(s[0, 0]), r(s[0, 1])], [r(s[1, 0]), r(s[1, 1])]]
                 for s in self.lines]  # fmt: skip
        return {
            "id": id,
            "keypoints": kps,
            "sources": list(self.sources),
            "quality": [None if not np.isfinite(q) else round(float(q), 3) for q in self.quality],
            "lines": lines,
            "remapped": bool(self.remapped),
            "warnings": list(self.warnings),
        }

    @property
    def n_keypoints(self) -> int:
        return int(np.sum(np.isfinite(self.keypoints[:, 0])))


def empty_derived(w: int, h: int, warnings: list[str], unknown: list[str]) -> Derived:
    """A derivation with no keypoints and no line targets (nothing usable, or a rejected label set)."""
    return Derived(
        image_wh=(w, h),
        keypoints=np.full((NUM_KEYPOINTS, 2), np.nan),
        sources=[None] * NUM_KEYPOINTS,
        quality=np.full(NUM_KEYPOINTS, np.nan),
        lines=np.full((NUM_LINES, 2, 2), np.nan),
        line_points={},
        conic_points={},
        remapped=False,
        warnings=warnings,
        unknown_classes=unknown,
        raw_keypoints=np.full((NUM_KEYPOINTS, 2), np.nan),
    )


@dataclass
class KeypointState:
    """The 57 keypoints while the stages derive, check, fuse and fill them (modified in place).

    Attributes:
        kp: (57, 2) float64 px, NaN = missing. quality: (57,) in [0, 1], NaN = missing.
        sources: 57 x source name or None. sigma: (57,) the estimated position std (px) of the analytic conic
            points (inf elsewhere), which the homography checks and the fusion use.
    """

    kp: FloatArray = field(default_factory=lambda: np.full((NUM_KEYPOINTS, 2), np.nan))
    quality: FloatArray = field(default_factory=lambda: np.full(NUM_KEYPOINTS, np.nan))
    sources: list[str | None] = field(default_factory=lambda: [None] * NUM_KEYPOINTS)
    sigma: FloatArray = field(default_factory=lambda: np.full(NUM_KEYPOINTS, np.inf))

    def set(self, i: int, point: FloatArray, quality: float, source: str) -> None:
        """Keypoint ``i`` at ``point`` (2,) px with its quality and source."""
        self.kp[i], self.quality[i], self.sources[i] = point, quality, source

    def drop(self, i: int) -> None:
        """Keypoint ``i`` missing (its std is kept: only present points are ever read)."""
        self.kp[i], self.quality[i], self.sources[i] = np.nan, np.nan, None
