"""Stage 2: the line-line keypoints (corners), intersections of two straight classes' fits refined locally."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from pitchcal.annotations._fits import CLICK_SIGMA_PX, line_fit, quality_from_std
from pitchcal.geometry.lines import LineFit, intersection_std, refined_intersection
from pitchcal.pitch import LINE_LINE_SOURCES, Marking

FloatArray = np.ndarray

LOCAL_FIT_POINTS = 3
"""Points per line of the two-step scheme's local refit (the reference: 2). Measured on 200 simulated
annotations of real cameras (1 px clicks): line-line error median 1.64 -> 1.45 px, > 5 px 11.6% -> 6.9%
(pinhole), 1.74 -> 1.51 px and 13.3% -> 8.0% with radial distortion; on sn22-dev against the NBJW/PnLCalib
cameras > 10 px 2.1% -> 1.6%; keypoints-only oracle Score +0.003. More points stop helping (5: the same)."""
MAX_LINE_LINE_STD_PX = 10.0
"""A line-line point whose propagated std exceeds this (px) is not kept."""


@dataclass
class LineLinePoint:
    """A line-line keypoint: its pixel (2,), quality, the two full line fits and its propagated std (px)."""

    point: FloatArray
    quality: float
    fits: tuple[LineFit, LineFit]
    std: float = 1.0


LineLineMemo = dict[
    tuple[int, int], tuple[FloatArray, FloatArray, tuple[FloatArray, LineFit, LineFit] | None, float]
]
"""Per :func:`~pitchcal.annotations.derive` call: (id(points a), id(points b)) -> (points a, points b,
intersection, std)."""


def line_line_points(
    classes: Mapping[Marking, FloatArray], warnings: list[str] | None, memo: LineLineMemo | None = None
) -> dict[int, LineLinePoint]:
    """The line-line keypoints of a labelling; ``memo`` reuses the intersections of the same point arrays.

    The relabellings (reflection repair, left/right remap) only rename classes, so the same pairs of point
    arrays are intersected again under other keypoint indices: the result depends on the arrays alone.
    """
    out: dict[int, LineLinePoint] = {}
    full: dict[Marking, LineFit | None] = {}
    for kp, (a, b) in LINE_LINE_SOURCES.items():
        pa, pb = classes.get(a), classes.get(b)
        if pa is None or pb is None or len(pa) < 2 or len(pb) < 2:
            continue
        key = (id(pa), id(pb))
        hit = memo.get(key) if memo is not None else None
        if hit is not None and hit[0] is pa and hit[1] is pb:
            res, std = hit[2], hit[3]
        else:
            for m, p in ((a, pa), (b, pb)):
                if m not in full:
                    full[m] = line_fit(p)
            res = refined_intersection(pa, pb, LOCAL_FIT_POINTS, fits=(full[a], full[b]))
            std = math.nan
            if res is not None:
                # the fits on all points give the uncertainty (the two-step refits use 2-3 points by design)
                std = intersection_std(full[a] or res[1], full[b] or res[2], res[0], CLICK_SIGMA_PX)
            if memo is not None:
                memo[key] = (pa, pb, res, std)  # the arrays are kept alive, so their ids stay unique
        if res is None:
            if warnings is not None:
                warnings.append(f"kp {int(kp)}: {a.value} and {b.value} are parallel or degenerate")
            continue
        x, f1, f2 = res
        if not std <= MAX_LINE_LINE_STD_PX:
            if warnings is not None:
                warnings.append(
                    f"kp {int(kp)}: too uncertain (std {std:.1f} px: near-parallel or far extrapolated lines)"
                )
            continue
        out[int(kp)] = LineLinePoint(point=x, quality=quality_from_std(std), fits=(f1, f2), std=std)
    return out
