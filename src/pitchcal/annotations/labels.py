"""Stages 3 and 4: the label set. Reflected label sets (top/bottom or left/right swapped alone) are detected by
the orientation of ground point triangles and repaired by the top/bottom relabelling; the paper's left/right remap
makes the goal area nearest the camera "left"."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from pitchcal.annotations._fits import Box, in_box
from pitchcal.annotations.conics import line_conic_roots
from pitchcal.annotations.corners import LineLineMemo, LineLinePoint, line_line_points
from pitchcal.geometry.conics import EllipseFit
from pitchcal.geometry.homography import triangle_orientation_vote
from pitchcal.pitch import (
    LINE_CONIC_SOURCES,
    LINE_LINE_SOURCES,
    MIRROR,
    SOCCERNET_PITCH,
    Marking,
    Pitch,
    Plane,
)

FloatArray = np.ndarray


# ------------------------------------------------------------------------------------------- pitch facts
def ground_line_line_indices(pitch: Pitch = SOCCERNET_PITCH) -> tuple[int, ...]:
    """Line-line keypoints on the ground plane (0-29 without the crossbar junctions 0, 1, 24, 25)."""
    return tuple(int(k) for k in LINE_LINE_SOURCES if Plane.GROUND in pitch.keypoint_planes[k])


@lru_cache(maxsize=4)
def _perp_pairs(pitch: Pitch) -> list[tuple[int, int]]:
    """The reference's PERP_LINES: pairs (x, y, z) / (x, -y, z) among line-line and line-conic points."""
    pts = pitch.keypoints
    cand = [int(k) for k in (*LINE_LINE_SOURCES, *LINE_CONIC_SOURCES)]
    out = []
    for a in cand:
        for b in cand:
            if a < b and pts[a, 1] < 0 < pts[b, 1] or a < b and pts[b, 1] < 0 < pts[a, 1]:
                if np.allclose(pts[a] * [1, -1, 1], pts[b], atol=1e-6):
                    out.append((a, b))
    return out


@lru_cache(maxsize=4)
def side_classes(pitch: Pitch) -> tuple[frozenset[Marking], frozenset[Marking]]:
    """(classes entirely at world x < 0, classes entirely at x > 0)."""
    left, right = set(), set()
    for m, (a, b) in pitch.segments.items():
        if a[0] < -1e-6 and b[0] < -1e-6:
            left.add(m)
        elif a[0] > 1e-6 and b[0] > 1e-6:
            right.add(m)
    for m, c in pitch.circles.items():
        if c.centre[0] < -1e-6:
            left.add(m)
        elif c.centre[0] > 1e-6:
            right.add(m)
    return frozenset(left), frozenset(right)


def _relabel(
    classes: Mapping[Marking, FloatArray], mapping: Mapping[Marking, Marking]
) -> dict[Marking, FloatArray]:
    return {mapping[m]: p for m, p in classes.items()}


# ------------------------------------------------------------------------------------------- reflection
@dataclass(frozen=True)
class LabelCheck:
    """The outcome of the reflection check.

    Attributes:
        classes: the annotated pixels per class, relabelled top/bottom when the reflection was repaired (the
            arrays are the input's). state: None, ``"repaired"`` or ``"inconsistent"``.
        agree, disagree: ground point triangles that keep / flip their world orientation (before a repair).
    """

    classes: dict[Marking, FloatArray]
    state: str | None
    agree: int
    disagree: int

    def inconsistency(self) -> str:
        """The warning's opening: ``inconsistent labels (d/n point triangles reflected)``."""
        return f"inconsistent labels ({self.disagree}/{self.agree + self.disagree} point triangles reflected)"


def _orientation_check(
    ll: Mapping[int, LineLinePoint], pitch: Pitch, ground: tuple[int, ...], box: Box
) -> tuple[int, int]:
    idx = [k for k in ground if k in ll and in_box(ll[k].point, box)]
    if len(idx) < 3:
        return 0, 0
    world = pitch.keypoints[idx, :2]
    image = np.array([ll[k].point for k in idx])
    return triangle_orientation_vote(world, image)


def check_reflection(
    classes: dict[Marking, FloatArray],
    pitch: Pitch,
    box: Box,
    memo: LineLineMemo,
    warnings: list[str],
) -> LabelCheck:
    """Detect a reflected label set by the ground line-line points' triangles (those in ``box``) and repair it by
    the top/bottom relabelling when that makes (nearly) every triangle agree; mixed orientations are
    ``"inconsistent"`` (some classes mislabelled)."""
    ground = ground_line_line_indices(pitch)
    state: str | None = None
    ll = line_line_points(classes, None, memo)
    agree, disagree = _orientation_check(ll, pitch, ground, box)
    if disagree > 0 and disagree >= 3 * max(agree, 1) or (agree == 0 and disagree > 0):
        tb = pitch.marking_permutation(1.0, -1.0)
        cand = _relabel(classes, tb)
        a2, d2 = _orientation_check(line_line_points(cand, None, memo), pitch, ground, box)
        if a2 > 0 and d2 * 3 <= a2:
            classes = cand
            state = "repaired"
            warnings.append(
                f"reflected label set (top/bottom or left/right swapped alone; {disagree}/{agree + disagree} "
                "triangles reflected): repaired by the top/bottom relabelling"
            )
        else:
            state = "inconsistent"
    elif disagree > 0 and agree > 0 and disagree > 0.2 * (agree + disagree):
        state = "inconsistent"
    return LabelCheck(classes, state, agree, disagree)


# ------------------------------------------------------------------------------------------- remap
def _needs_remap(
    classes: Mapping[Marking, FloatArray],
    ll: Mapping[int, LineLinePoint],
    ellipses: Mapping[Marking, EllipseFit],
    pitch: Pitch,
    w: int,
    h: int,
) -> bool:
    """The paper's FixLRAmbiguous rule, on points inside the image (margin 0)."""
    pts: dict[int, FloatArray] = {k: v.point for k, v in ll.items()}
    # unordered line-conic roots: enough for the horizontality test and the side medians
    for kp, (conic, line, _side) in LINE_CONIC_SOURCES.items():
        found = line_conic_roots(ellipses.get(conic), classes.get(line))
        if found is None or isinstance(found[1], str):
            continue
        pts[int(kp)] = found[1].points[0 if _side < 0 else 1]

    def inside(p: FloatArray) -> bool:
        return bool(0 <= p[0] <= w - 1 and 0 <= p[1] <= h - 1)

    pairs = [
        (a, b) for a, b in _perp_pairs(pitch) if a in pts and b in pts and inside(pts[a]) and inside(pts[b])
    ]
    if not pairs:
        return False
    horizontal = 0
    for a, b in pairs:
        dx, dy = abs(pts[a][0] - pts[b][0]), abs(pts[a][1] - pts[b][1])
        if dy < 1 or dx / dy > 10:
            horizontal += 1
    if horizontal < 0.5 * len(pairs):
        return False
    xs = pitch.keypoints[:, 0]
    left_y = [pts[k][1] for a, b in pairs for k in (a, b) if xs[k] < 0]
    right_y = [pts[k][1] for a, b in pairs for k in (a, b) if xs[k] > 0]
    if left_y and right_y:
        return bool(np.median(left_y) < np.median(right_y))
    left_c, right_c = side_classes(pitch)
    return sum(m in classes for m in right_c) > sum(m in classes for m in left_c)


def remap_left_right(
    classes: dict[Marking, FloatArray],
    ellipses: dict[Marking, EllipseFit],
    pitch: Pitch,
    image_wh: tuple[int, int],
    memo: LineLineMemo,
) -> tuple[dict[Marking, FloatArray], dict[Marking, EllipseFit], bool]:
    """The paper's left/right remap: ``(classes, ellipses, remapped)``, relabelled by the 180° mirror when the
    view runs along the long axis with the far goal area on the left."""
    w, h = image_wh
    if not _needs_remap(classes, line_line_points(classes, None, memo), ellipses, pitch, w, h):
        return classes, ellipses, False
    mirror = {m: Marking.from_name(MIRROR[m.value]) for m in Marking}
    return _relabel(classes, mirror), {mirror[m]: e for m, e in ellipses.items()}, True
