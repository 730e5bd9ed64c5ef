"""The soccer pitch model: the single source of truth for classes, keypoints, lines and their geometry.

Frame (SoccerNet world coordinates, metres): origin at the centre mark on the ground; **x** along the length
(left goal line at x = -L/2), **y** across the width (the far, "top" touch line at y = -W/2, the "bottom" one on
the main camera's side at y = +W/2), **z points down** (ground z = 0, crossbar z = -2.44, cameras have z < 0).
The frame is right-handed. Seen from the main camera, the left goal is on the left.

Everything else in pitchcal (the metric, the annotation pipeline, the solver, the renderer, the models) reads
class names, keypoint indices, plane membership and 3D coordinates from here; nothing is copied elsewhere.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from enum import Enum, IntEnum
from functools import cached_property

import numpy as np
import numpy.typing as npt

FloatArray = np.ndarray  # float64; shapes are given in docstrings


class Marking(str, Enum):
    """The 26 SoccerNet marking classes; the value is the exact SoccerNet name (note the trailing space)."""

    BIG_RECT_LEFT_BOTTOM = "Big rect. left bottom"
    BIG_RECT_LEFT_MAIN = "Big rect. left main"
    BIG_RECT_LEFT_TOP = "Big rect. left top"
    BIG_RECT_RIGHT_BOTTOM = "Big rect. right bottom"
    BIG_RECT_RIGHT_MAIN = "Big rect. right main"
    BIG_RECT_RIGHT_TOP = "Big rect. right top"
    CIRCLE_CENTRAL = "Circle central"
    CIRCLE_LEFT = "Circle left"
    CIRCLE_RIGHT = "Circle right"
    GOAL_LEFT_CROSSBAR = "Goal left crossbar"
    GOAL_LEFT_POST_LEFT = "Goal left post left "
    GOAL_LEFT_POST_RIGHT = "Goal left post right"
    GOAL_RIGHT_CROSSBAR = "Goal right crossbar"
    GOAL_RIGHT_POST_LEFT = "Goal right post left"
    GOAL_RIGHT_POST_RIGHT = "Goal right post right"
    MIDDLE_LINE = "Middle line"
    SIDE_LINE_BOTTOM = "Side line bottom"
    SIDE_LINE_LEFT = "Side line left"
    SIDE_LINE_RIGHT = "Side line right"
    SIDE_LINE_TOP = "Side line top"
    SMALL_RECT_LEFT_BOTTOM = "Small rect. left bottom"
    SMALL_RECT_LEFT_MAIN = "Small rect. left main"
    SMALL_RECT_LEFT_TOP = "Small rect. left top"
    SMALL_RECT_RIGHT_BOTTOM = "Small rect. right bottom"
    SMALL_RECT_RIGHT_MAIN = "Small rect. right main"
    SMALL_RECT_RIGHT_TOP = "Small rect. right top"

    @property
    def is_conic(self) -> bool:
        return self in CONIC_MARKINGS

    @property
    def is_goal(self) -> bool:
        return self.value.startswith("Goal")

    @classmethod
    def from_name(cls, name: str) -> Marking:
        """Look a class up by its SoccerNet name; raises ``KeyError`` naming the unknown class."""
        try:
            return _MARKING_BY_NAME[name]
        except KeyError:
            raise KeyError(f"unknown SoccerNet class {name!r}") from None


_MARKING_BY_NAME = {m.value: m for m in Marking}
CLASS_NAMES: tuple[str, ...] = tuple(m.value for m in Marking)
"""The 26 SoccerNet class names (alphabetical, as ``SoccerPitch.lines_classes`` without the unknowns)."""
UNKNOWN_CLASSES: tuple[str, ...] = ("Goal unknown", "Line unknown")
"""Classes SoccerNet annotators may use that the pitch model never produces (always FN in the metric)."""
CONIC_MARKINGS = frozenset({Marking.CIRCLE_CENTRAL, Marking.CIRCLE_LEFT, Marking.CIRCLE_RIGHT})


class Plane(Enum):
    """The planes a keypoint can lie on; the goal planes are the goal lines' vertical planes x = -+L/2."""

    GROUND = "ground"
    GOAL_LEFT = "goal_left"
    GOAL_RIGHT = "goal_right"


class KeypointGroup(Enum):
    """How a keypoint is found in an image (the paper's four groups)."""

    LINE_LINE = "line-line"
    LINE_CONIC = "line-conic"
    TANGENT = "tangent"
    EXTRA = "extra"


class Keypoint(IntEnum):
    """The 57 keypoints, in the index order of the reference implementation (Sportlight)."""

    L_GOAL_TL_POST = 0
    L_GOAL_TR_POST = 1
    L_GOAL_BL_POST = 2
    L_GOAL_BR_POST = 3
    L_GOAL_AREA_BR_CORNER = 4
    L_GOAL_AREA_TR_CORNER = 5
    L_GOAL_AREA_BL_CORNER = 6
    L_GOAL_AREA_TL_CORNER = 7
    L_PENALTY_AREA_BR_CORNER = 8
    L_PENALTY_AREA_TR_CORNER = 9
    L_PENALTY_AREA_BL_CORNER = 10
    L_PENALTY_AREA_TL_CORNER = 11
    BL_PITCH_CORNER = 12
    TL_PITCH_CORNER = 13
    B_TOUCH_AND_HALFWAY_LINES_INTERSECTION = 14
    T_TOUCH_AND_HALFWAY_LINES_INTERSECTION = 15
    R_PENALTY_AREA_BL_CORNER = 16
    R_PENALTY_AREA_TL_CORNER = 17
    R_PENALTY_AREA_BR_CORNER = 18
    R_PENALTY_AREA_TR_CORNER = 19
    R_GOAL_AREA_BL_CORNER = 20
    R_GOAL_AREA_TL_CORNER = 21
    R_GOAL_AREA_BR_CORNER = 22
    R_GOAL_AREA_TR_CORNER = 23
    R_GOAL_TL_POST = 24
    R_GOAL_TR_POST = 25
    R_GOAL_BL_POST = 26
    R_GOAL_BR_POST = 27
    BR_PITCH_CORNER = 28
    TR_PITCH_CORNER = 29
    CENTER_CIRCLE_TANGENT_TR = 30
    CENTER_CIRCLE_TANGENT_TL = 31
    CENTER_CIRCLE_TANGENT_BR = 32
    CENTER_CIRCLE_TANGENT_BL = 33
    CENTER_CIRCLE_TR = 34
    CENTER_CIRCLE_TL = 35
    CENTER_CIRCLE_BR = 36
    CENTER_CIRCLE_BL = 37
    CENTER_CIRCLE_R = 38
    CENTER_CIRCLE_L = 39
    T_HALFWAY_LINE_AND_CENTER_CIRCLE_INTERSECTION = 40
    B_HALFWAY_LINE_AND_CENTER_CIRCLE_INTERSECTION = 41
    CENTER_MARK = 42
    LEFT_CIRCLE_R = 43
    BL_16M_LINE_AND_PENALTY_ARC_INTERSECTION = 44
    TL_16M_LINE_AND_PENALTY_ARC_INTERSECTION = 45
    LEFT_CIRCLE_TANGENT_T = 46
    LEFT_CIRCLE_TANGENT_B = 47
    L_PENALTY_MARK = 48
    L_MIDDLE_PENALTY = 49
    RIGHT_CIRCLE_L = 50
    BR_16M_LINE_AND_PENALTY_ARC_INTERSECTION = 51
    TR_16M_LINE_AND_PENALTY_ARC_INTERSECTION = 52
    RIGHT_CIRCLE_TANGENT_T = 53
    RIGHT_CIRCLE_TANGENT_B = 54
    R_PENALTY_MARK = 55
    R_MIDDLE_PENALTY = 56


NUM_KEYPOINTS = len(Keypoint)

M = Marking
K = Keypoint

# How each keypoint is derived from the markings of an image: the pair of straight classes it is the
# intersection of; the (conic, straight class, side) of a line-conic point, side = -1 for the top root (y < 0)
# and +1 for the bottom one; or the (conic, external keypoint) of a tangent point.
LINE_LINE_SOURCES: dict[Keypoint, tuple[Marking, Marking]] = {
    K.L_GOAL_TL_POST: (M.GOAL_LEFT_CROSSBAR, M.GOAL_LEFT_POST_LEFT),
    K.L_GOAL_TR_POST: (M.GOAL_LEFT_CROSSBAR, M.GOAL_LEFT_POST_RIGHT),
    K.L_GOAL_BL_POST: (M.SIDE_LINE_LEFT, M.GOAL_LEFT_POST_LEFT),
    K.L_GOAL_BR_POST: (M.SIDE_LINE_LEFT, M.GOAL_LEFT_POST_RIGHT),
    K.L_GOAL_AREA_BR_CORNER: (M.SMALL_RECT_LEFT_MAIN, M.SMALL_RECT_LEFT_BOTTOM),
    K.L_GOAL_AREA_TR_CORNER: (M.SMALL_RECT_LEFT_MAIN, M.SMALL_RECT_LEFT_TOP),
    K.L_GOAL_AREA_BL_CORNER: (M.SIDE_LINE_LEFT, M.SMALL_RECT_LEFT_BOTTOM),
    K.L_GOAL_AREA_TL_CORNER: (M.SIDE_LINE_LEFT, M.SMALL_RECT_LEFT_TOP),
    K.L_PENALTY_AREA_BR_CORNER: (M.BIG_RECT_LEFT_MAIN, M.BIG_RECT_LEFT_BOTTOM),
    K.L_PENALTY_AREA_TR_CORNER: (M.BIG_RECT_LEFT_MAIN, M.BIG_RECT_LEFT_TOP),
    K.L_PENALTY_AREA_BL_CORNER: (M.SIDE_LINE_LEFT, M.BIG_RECT_LEFT_BOTTOM),
    K.L_PENALTY_AREA_TL_CORNER: (M.SIDE_LINE_LEFT, M.BIG_RECT_LEFT_TOP),
    K.BL_PITCH_CORNER: (M.SIDE_LINE_LEFT, M.SIDE_LINE_BOTTOM),
    K.TL_PITCH_CORNER: (M.SIDE_LINE_LEFT, M.SIDE_LINE_TOP),
    K.B_TOUCH_AND_HALFWAY_LINES_INTERSECTION: (M.MIDDLE_LINE, M.SIDE_LINE_BOTTOM),
    K.T_TOUCH_AND_HALFWAY_LINES_INTERSECTION: (M.MIDDLE_LINE, M.SIDE_LINE_TOP),
    K.R_PENALTY_AREA_BL_CORNER: (M.BIG_RECT_RIGHT_MAIN, M.BIG_RECT_RIGHT_BOTTOM),
    K.R_PENALTY_AREA_TL_CORNER: (M.BIG_RECT_RIGHT_MAIN, M.BIG_RECT_RIGHT_TOP),
    K.R_PENALTY_AREA_BR_CORNER: (M.SIDE_LINE_RIGHT, M.BIG_RECT_RIGHT_BOTTOM),
    K.R_PENALTY_AREA_TR_CORNER: (M.SIDE_LINE_RIGHT, M.BIG_RECT_RIGHT_TOP),
    K.R_GOAL_AREA_BL_CORNER: (M.SMALL_RECT_RIGHT_MAIN, M.SMALL_RECT_RIGHT_BOTTOM),
    K.R_GOAL_AREA_TL_CORNER: (M.SMALL_RECT_RIGHT_MAIN, M.SMALL_RECT_RIGHT_TOP),
    K.R_GOAL_AREA_BR_CORNER: (M.SIDE_LINE_RIGHT, M.SMALL_RECT_RIGHT_BOTTOM),
    K.R_GOAL_AREA_TR_CORNER: (M.SIDE_LINE_RIGHT, M.SMALL_RECT_RIGHT_TOP),
    K.R_GOAL_TL_POST: (M.GOAL_RIGHT_CROSSBAR, M.GOAL_RIGHT_POST_LEFT),
    K.R_GOAL_TR_POST: (M.GOAL_RIGHT_CROSSBAR, M.GOAL_RIGHT_POST_RIGHT),
    K.R_GOAL_BL_POST: (M.SIDE_LINE_RIGHT, M.GOAL_RIGHT_POST_LEFT),
    K.R_GOAL_BR_POST: (M.SIDE_LINE_RIGHT, M.GOAL_RIGHT_POST_RIGHT),
    K.BR_PITCH_CORNER: (M.SIDE_LINE_RIGHT, M.SIDE_LINE_BOTTOM),
    K.TR_PITCH_CORNER: (M.SIDE_LINE_RIGHT, M.SIDE_LINE_TOP),
}

LINE_CONIC_SOURCES: dict[Keypoint, tuple[Marking, Marking, int]] = {
    K.T_HALFWAY_LINE_AND_CENTER_CIRCLE_INTERSECTION: (M.CIRCLE_CENTRAL, M.MIDDLE_LINE, -1),
    K.B_HALFWAY_LINE_AND_CENTER_CIRCLE_INTERSECTION: (M.CIRCLE_CENTRAL, M.MIDDLE_LINE, +1),
    K.BL_16M_LINE_AND_PENALTY_ARC_INTERSECTION: (M.CIRCLE_LEFT, M.BIG_RECT_LEFT_MAIN, +1),
    K.TL_16M_LINE_AND_PENALTY_ARC_INTERSECTION: (M.CIRCLE_LEFT, M.BIG_RECT_LEFT_MAIN, -1),
    K.BR_16M_LINE_AND_PENALTY_ARC_INTERSECTION: (M.CIRCLE_RIGHT, M.BIG_RECT_RIGHT_MAIN, +1),
    K.TR_16M_LINE_AND_PENALTY_ARC_INTERSECTION: (M.CIRCLE_RIGHT, M.BIG_RECT_RIGHT_MAIN, -1),
}

TANGENT_SOURCES: dict[Keypoint, tuple[Marking, Keypoint]] = {
    K.CENTER_CIRCLE_TANGENT_TR: (M.CIRCLE_CENTRAL, K.T_TOUCH_AND_HALFWAY_LINES_INTERSECTION),
    K.CENTER_CIRCLE_TANGENT_TL: (M.CIRCLE_CENTRAL, K.T_TOUCH_AND_HALFWAY_LINES_INTERSECTION),
    K.CENTER_CIRCLE_TANGENT_BR: (M.CIRCLE_CENTRAL, K.B_TOUCH_AND_HALFWAY_LINES_INTERSECTION),
    K.CENTER_CIRCLE_TANGENT_BL: (M.CIRCLE_CENTRAL, K.B_TOUCH_AND_HALFWAY_LINES_INTERSECTION),
    K.LEFT_CIRCLE_TANGENT_T: (M.CIRCLE_LEFT, K.L_PENALTY_AREA_TR_CORNER),
    K.LEFT_CIRCLE_TANGENT_B: (M.CIRCLE_LEFT, K.L_PENALTY_AREA_BR_CORNER),
    K.RIGHT_CIRCLE_TANGENT_T: (M.CIRCLE_RIGHT, K.R_PENALTY_AREA_TL_CORNER),
    K.RIGHT_CIRCLE_TANGENT_B: (M.CIRCLE_RIGHT, K.R_PENALTY_AREA_BL_CORNER),
}

EXTRA_KEYPOINTS: tuple[Keypoint, ...] = (
    K.CENTER_CIRCLE_TR, K.CENTER_CIRCLE_TL, K.CENTER_CIRCLE_BR, K.CENTER_CIRCLE_BL,
    K.CENTER_CIRCLE_R, K.CENTER_CIRCLE_L, K.CENTER_MARK, K.LEFT_CIRCLE_R,
    K.L_PENALTY_MARK, K.L_MIDDLE_PENALTY, K.RIGHT_CIRCLE_L, K.R_PENALTY_MARK, K.R_MIDDLE_PENALTY,
)  # fmt: skip

LINE_MODEL_CLASSES: tuple[Marking, ...] = (
    M.GOAL_LEFT_POST_LEFT, M.GOAL_RIGHT_POST_RIGHT, M.MIDDLE_LINE, M.SMALL_RECT_RIGHT_TOP,
    M.SIDE_LINE_BOTTOM, M.GOAL_RIGHT_POST_LEFT, M.BIG_RECT_RIGHT_MAIN, M.GOAL_LEFT_CROSSBAR,
    M.SMALL_RECT_LEFT_BOTTOM, M.SIDE_LINE_LEFT, M.BIG_RECT_RIGHT_TOP, M.SMALL_RECT_LEFT_TOP,
    M.SIDE_LINE_RIGHT, M.BIG_RECT_LEFT_TOP, M.GOAL_LEFT_POST_RIGHT, M.SMALL_RECT_RIGHT_BOTTOM,
    M.SIDE_LINE_TOP, M.GOAL_RIGHT_CROSSBAR, M.SMALL_RECT_LEFT_MAIN, M.BIG_RECT_LEFT_MAIN,
    M.BIG_RECT_RIGHT_BOTTOM, M.SMALL_RECT_RIGHT_MAIN, M.BIG_RECT_LEFT_BOTTOM,
)  # fmt: skip
"""The 23 straight classes in the line model's channel order (the reference's ``LINE_CLS``)."""
NUM_LINES = len(LINE_MODEL_CLASSES)
LINE_INDEX: dict[Marking, int] = {m: i for i, m in enumerate(LINE_MODEL_CLASSES)}

del M, K


def keypoint_group(kp: Keypoint) -> KeypointGroup:
    if kp in LINE_LINE_SOURCES:
        return KeypointGroup.LINE_LINE
    if kp in LINE_CONIC_SOURCES:
        return KeypointGroup.LINE_CONIC
    if kp in TANGENT_SOURCES:
        return KeypointGroup.TANGENT
    return KeypointGroup.EXTRA


def keypoint_sources(kp: Keypoint) -> tuple[Marking, ...]:
    """The classes a keypoint is built from in an image (empty for the homography-projected extras)."""
    if kp in LINE_LINE_SOURCES:
        return LINE_LINE_SOURCES[kp]
    if kp in LINE_CONIC_SOURCES:
        conic, line, _ = LINE_CONIC_SOURCES[kp]
        return (conic, line)
    if kp in TANGENT_SOURCES:
        conic, ref = TANGENT_SOURCES[kp]
        return (conic, *LINE_LINE_SOURCES[ref])
    return ()


@dataclass(frozen=True)
class Circle:
    """A (possibly partial) circle on the ground: centre (x, y), radius and the sampled angle range (rad)."""

    centre: tuple[float, float]
    radius: float
    from_angle: float
    to_angle: float

    @property
    def is_full(self) -> bool:
        return math.isclose(self.to_angle - self.from_angle, 2 * math.pi)

    def points(self, angles: FloatArray) -> FloatArray:
        """(N,) angles -> (N, 3) world points on the ground."""
        a = np.asarray(angles, dtype=np.float64)
        return np.stack(
            [
                self.centre[0] + self.radius * np.cos(a),
                self.centre[1] + self.radius * np.sin(a),
                np.zeros_like(a),
            ],
            axis=-1,
        )


@dataclass(frozen=True)
class Pitch:
    """A pitch of given dimensions (metres); the default is the SoccerNet / FIFA 105 x 68 pitch."""

    length: float = 105.0
    width: float = 68.0
    penalty_area_length: float = 16.5
    penalty_area_width: float = 40.32
    goal_area_length: float = 5.5
    goal_area_width: float = 18.32
    circle_radius: float = 9.15
    penalty_mark_distance: float = 11.0
    goal_width: float = 7.32
    goal_height: float = 2.44

    # ----------------------------------------------------------------------------------------- markings
    @cached_property
    def segments(self) -> dict[Marking, tuple[FloatArray, FloatArray]]:
        """Straight markings as (start, end) 3D points, in the official sampling direction."""
        hl, hw = self.length / 2, self.width / 2
        pa_x, pa_y = hl - self.penalty_area_length, self.penalty_area_width / 2
        ga_x, ga_y = hl - self.goal_area_length, self.goal_area_width / 2
        gy, gz = self.goal_width / 2, -self.goal_height
        m = Marking
        seg = {
            m.SIDE_LINE_TOP: ((-hl, -hw, 0), (hl, -hw, 0)),
            m.SIDE_LINE_BOTTOM: ((-hl, hw, 0), (hl, hw, 0)),
            m.SIDE_LINE_LEFT: ((-hl, -hw, 0), (-hl, hw, 0)),
            m.SIDE_LINE_RIGHT: ((hl, -hw, 0), (hl, hw, 0)),
            m.MIDDLE_LINE: ((0, -hw, 0), (0, hw, 0)),
            m.BIG_RECT_LEFT_TOP: ((-hl, -pa_y, 0), (-pa_x, -pa_y, 0)),
            m.BIG_RECT_LEFT_BOTTOM: ((-hl, pa_y, 0), (-pa_x, pa_y, 0)),
            m.BIG_RECT_LEFT_MAIN: ((-pa_x, -pa_y, 0), (-pa_x, pa_y, 0)),
            m.BIG_RECT_RIGHT_TOP: ((pa_x, -pa_y, 0), (hl, -pa_y, 0)),
            m.BIG_RECT_RIGHT_BOTTOM: ((pa_x, pa_y, 0), (hl, pa_y, 0)),
            m.BIG_RECT_RIGHT_MAIN: ((pa_x, -pa_y, 0), (pa_x, pa_y, 0)),
            m.SMALL_RECT_LEFT_TOP: ((-hl, -ga_y, 0), (-ga_x, -ga_y, 0)),
            m.SMALL_RECT_LEFT_BOTTOM: ((-hl, ga_y, 0), (-ga_x, ga_y, 0)),
            m.SMALL_RECT_LEFT_MAIN: ((-ga_x, -ga_y, 0), (-ga_x, ga_y, 0)),
            m.SMALL_RECT_RIGHT_TOP: ((ga_x, -ga_y, 0), (hl, -ga_y, 0)),
            m.SMALL_RECT_RIGHT_BOTTOM: ((ga_x, ga_y, 0), (hl, ga_y, 0)),
            m.SMALL_RECT_RIGHT_MAIN: ((ga_x, -ga_y, 0), (ga_x, ga_y, 0)),
            m.GOAL_LEFT_CROSSBAR: ((-hl, -gy, gz), (-hl, gy, gz)),
            m.GOAL_LEFT_POST_LEFT: ((-hl, gy, gz), (-hl, gy, 0)),
            m.GOAL_LEFT_POST_RIGHT: ((-hl, -gy, gz), (-hl, -gy, 0)),
            m.GOAL_RIGHT_CROSSBAR: ((hl, -gy, gz), (hl, gy, gz)),
            m.GOAL_RIGHT_POST_LEFT: ((hl, -gy, gz), (hl, -gy, 0)),
            m.GOAL_RIGHT_POST_RIGHT: ((hl, gy, gz), (hl, gy, 0)),
        }
        return {
            k: (np.array(a, dtype=np.float64), np.array(b, dtype=np.float64)) for k, (a, b) in seg.items()
        }

    @cached_property
    def circles(self) -> dict[Marking, Circle]:
        """The centre circle (full, from angle 0 towards +y) and the penalty arcs (outside the penalty area)."""
        r = self.circle_radius
        mark_x = self.length / 2 - self.penalty_mark_distance
        half = math.acos((self.penalty_area_length - self.penalty_mark_distance) / r)
        return {
            Marking.CIRCLE_CENTRAL: Circle((0.0, 0.0), r, 0.0, 2 * math.pi),
            # left arc: from (-36, -7.31) through (-32.35, 0) to (-36, +7.31)
            Marking.CIRCLE_LEFT: Circle((-mark_x, 0.0), r, -half, half),
            # right arc: from (36, +7.31) through (32.35, 0) to (36, -7.31)
            Marking.CIRCLE_RIGHT: Circle((mark_x, 0.0), r, math.pi - half, math.pi + half),
        }

    def marking_plane(self, marking: Marking) -> Plane | None:
        """The plane holding a whole marking (goal frames lie in their goal plane); None if it spans two."""
        if marking in (Marking.GOAL_LEFT_CROSSBAR, Marking.GOAL_LEFT_POST_LEFT, Marking.GOAL_LEFT_POST_RIGHT):
            return Plane.GOAL_LEFT
        if marking in (
            Marking.GOAL_RIGHT_CROSSBAR,
            Marking.GOAL_RIGHT_POST_LEFT,
            Marking.GOAL_RIGHT_POST_RIGHT,
        ):
            return Plane.GOAL_RIGHT
        return Plane.GROUND

    def sample_polylines(self, dist: float = 0.9, dist_circles: float = 0.2) -> dict[Marking, FloatArray]:
        """Sample every marking exactly as the SoccerNet metric does (``get_polylines(sampling_factor=0.9)``).

        Straight: ``start``, ``start + k·dist·v`` for k = 1..int(len/dist − 1) (accumulated by repeated addition),
        ``end``. Centre circle: ``int(2πr/dist_circles)`` points from angle 0, open (not closed). Penalty arcs:
        start, ``int(len/dist_circles)`` interior points, the exact end point.

        Returns:
            class -> (N, 3) float64 world points, in sampling order.
        """
        out: dict[Marking, FloatArray] = {}
        for marking, (start, end) in self.segments.items():
            total = float(np.sqrt(np.sum(np.square(end - start))))
            step = (end - start) / total * dist
            pts = [start]
            cur = start
            for _ in range(int(total / dist - 1)):
                cur = cur + step
                pts.append(cur)
            pts.append(end)
            out[marking] = np.array(pts)
        for marking, c in self.circles.items():
            dangle = dist_circles / c.radius
            span = c.to_angle - c.from_angle
            n = int(c.radius * span / dist_circles)
            if c.is_full:
                angles = c.from_angle + np.arange(n) * dangle
                out[marking] = c.points(angles)
            else:
                angles = np.concatenate(
                    [[c.from_angle], c.from_angle + np.arange(1, n + 1) * dangle, [c.to_angle]]
                )
                out[marking] = c.points(angles)
        return {m: out[m] for m in Marking}

    def dense_polylines(self, step_m: float = 0.25) -> dict[Marking, FloatArray]:
        """Evenly sampled markings for drawing (any spacing); ends exact, circles closed when full."""
        out: dict[Marking, FloatArray] = {}
        for marking, (start, end) in self.segments.items():
            n = max(2, int(math.ceil(np.linalg.norm(end - start) / step_m)) + 1)
            out[marking] = start + np.linspace(0.0, 1.0, n)[:, None] * (end - start)
        for marking, c in self.circles.items():
            n = max(8, int(math.ceil(c.radius * (c.to_angle - c.from_angle) / step_m)) + 1)
            out[marking] = c.points(np.linspace(c.from_angle, c.to_angle, n))
        return {m: out[m] for m in Marking}

    # ----------------------------------------------------------------------------------------- keypoints
    @cached_property
    def keypoints(self) -> FloatArray:
        """(57, 3) float64 world coordinates of the keypoints, indexed by :class:`Keypoint`."""
        pts = np.full((NUM_KEYPOINTS, 3), np.nan)
        segs = self.segments
        for kp, (a, b) in LINE_LINE_SOURCES.items():
            pts[kp] = _segment_intersection_3d(segs[a], segs[b])
        circles = self.circles
        for kp, (conic, line, side) in LINE_CONIC_SOURCES.items():
            c = circles[conic]
            x = segs[line][0][0]
            dy = math.sqrt(c.radius**2 - (x - c.centre[0]) ** 2)
            pts[kp] = (x, c.centre[1] + side * dy, 0.0)
        for kp, (conic, ref) in TANGENT_SOURCES.items():
            c = circles[conic]
            candidates = circle_tangent_points(np.array(c.centre), c.radius, pts[ref][:2])
            pts[kp, :2] = _pick_tangent(kp, c, candidates)
            pts[kp, 2] = 0.0
        r = self.circle_radius
        d = r / math.sqrt(2)
        mark_x = self.length / 2 - self.penalty_mark_distance
        pa_x = self.length / 2 - self.penalty_area_length
        k = Keypoint
        extras = {
            k.CENTER_CIRCLE_TR: (d, -d), k.CENTER_CIRCLE_TL: (-d, -d),
            k.CENTER_CIRCLE_BR: (d, d), k.CENTER_CIRCLE_BL: (-d, d),
            k.CENTER_CIRCLE_R: (r, 0), k.CENTER_CIRCLE_L: (-r, 0), k.CENTER_MARK: (0, 0),
            k.LEFT_CIRCLE_R: (-mark_x + r, 0), k.L_PENALTY_MARK: (-mark_x, 0), k.L_MIDDLE_PENALTY: (-pa_x, 0),
            k.RIGHT_CIRCLE_L: (mark_x - r, 0), k.R_PENALTY_MARK: (mark_x, 0), k.R_MIDDLE_PENALTY: (pa_x, 0),
        }  # fmt: skip
        for kp, (x, y) in extras.items():
            pts[kp] = (x, y, 0.0)
        assert not np.isnan(pts).any()
        pts.setflags(write=False)
        return pts

    @cached_property
    def keypoint_planes(self) -> tuple[frozenset[Plane], ...]:
        """Per keypoint, every plane it lies on (goal-line points lie on the ground and a goal plane)."""
        hl = self.length / 2
        planes = []
        for x, _, z in self.keypoints:
            s = set()
            if abs(z) < 1e-9:
                s.add(Plane.GROUND)
            if abs(x + hl) < 1e-9:
                s.add(Plane.GOAL_LEFT)
            if abs(x - hl) < 1e-9:
                s.add(Plane.GOAL_RIGHT)
            planes.append(frozenset(s))
        return tuple(planes)

    def plane_indices(self, plane: Plane) -> npt.NDArray[np.int64]:
        """Indices of the keypoints on a plane."""
        return np.array([i for i, p in enumerate(self.keypoint_planes) if plane in p], dtype=np.int64)

    def plane_coordinates(self, plane: Plane, points: FloatArray) -> FloatArray:
        """(N, 3) world points on ``plane`` -> (N, 2) in-plane coordinates: (x, y) on the ground, (y, z) on a goal."""
        p = np.asarray(points, dtype=np.float64)
        return p[:, :2].copy() if plane is Plane.GROUND else p[:, 1:3].copy()

    # ----------------------------------------------------------------------------------------- symmetries
    def keypoint_permutation(self, sx: float, sy: float) -> npt.NDArray[np.int64]:
        """Permutation ``perm`` with ``keypoints[perm[i]] == keypoints[i] * (sx, sy, 1)``.

        ``(-1, -1)`` is the 180° rotation (the metric's mirror, :data:`MIRROR`); ``(-1, 1)`` is the reflection
        x -> -x, the relabelling a horizontal image flip needs (left <-> right and post left <-> right).
        """
        target = self.keypoints * np.array([sx, sy, 1.0])
        d = np.linalg.norm(target[:, None, :] - self.keypoints[None, :, :], axis=-1)
        perm = np.argmin(d, axis=1)
        if not np.allclose(d[np.arange(len(perm)), perm], 0.0, atol=1e-6):
            raise ValueError("pitch model is not symmetric under this transform")
        return perm

    def marking_permutation(self, sx: float, sy: float) -> dict[Marking, Marking]:
        """Class map under (x, y) -> (sx·x, sy·y): each class to the class with the transformed geometry."""
        s = np.array([sx, sy, 1.0])
        out: dict[Marking, Marking] = {}
        by_ends: dict[frozenset[tuple[float, ...]], list[Marking]] = {}
        for n, (p, q) in self.segments.items():  # each segment's rounded ends once, not once a pair
            by_ends.setdefault(frozenset((tuple(np.round(p, 6)), tuple(np.round(q, 6)))), []).append(n)
        for m, (a, b) in self.segments.items():
            (match,) = by_ends.get(frozenset((tuple(np.round(a * s, 6)), tuple(np.round(b * s, 6)))), [])
            out[m] = match
        for m, c in self.circles.items():
            centre = (round(c.centre[0] * sx, 6), round(c.centre[1] * sy, 6))
            (match,) = [
                n for n, d in self.circles.items() if (round(d.centre[0], 6), round(d.centre[1], 6)) == centre
            ]
            out[m] = match
        return out

    def line_permutation(self, sx: float, sy: float) -> npt.NDArray[np.int64]:
        """Permutation of the 23 line-model channels under (x, y) -> (sx·x, sy·y)."""
        mp = self.marking_permutation(sx, sy)
        return np.array([LINE_INDEX[mp[m]] for m in LINE_MODEL_CLASSES], dtype=np.int64)


def _segment_intersection_3d(
    s1: tuple[FloatArray, FloatArray], s2: tuple[FloatArray, FloatArray]
) -> FloatArray:
    """Intersection of two (coplanar, intersecting) 3D lines through the given segments."""
    p, u = s1[0], s1[1] - s1[0]
    q, v = s2[0], s2[1] - s2[0]
    a = np.stack([u, -v], axis=1)
    (t, _), *_ = np.linalg.lstsq(a, q - p, rcond=None)
    return p + t * u


def circle_tangent_points(centre: FloatArray, radius: float, external: FloatArray) -> FloatArray:
    """The two points where the tangents from an external point touch a circle.

    Args:
        centre: (2,) circle centre. radius: circle radius. external: (2,) point outside the circle.

    Returns:
        (2, 2) tangent points at angles atan2(P - C) -+ arccos(r / |P - C|).

    >>> circle_tangent_points(np.array([0.0, 0.0]), 1.0, np.array([2.0, 0.0])).round(3).tolist()
    [[0.5, -0.866], [0.5, 0.866]]
    """
    d = external - centre
    dist = float(np.hypot(*d))
    if dist <= radius:
        raise ValueError("point is inside the circle")
    base = math.atan2(d[1], d[0])
    half = math.acos(radius / dist)
    angles = np.array([base - half, base + half])
    return centre + radius * np.stack([np.cos(angles), np.sin(angles)], axis=-1)


def _pick_tangent(kp: Keypoint, circle: Circle, candidates: FloatArray) -> FloatArray:
    if circle.is_full:
        # centre circle: the R/L in the name is the sign of x
        want_right = kp.name.endswith("R")
        return candidates[int(np.argmax(candidates[:, 0] if want_right else -candidates[:, 0]))]
    # penalty arcs: the tangent point on the drawn arc, i.e. towards the pitch centre
    return candidates[int(np.argmin(np.abs(candidates[:, 0])))]


SOCCERNET_PITCH = Pitch()
"""The default 105 x 68 pitch of the SoccerNet metric."""

MIRROR: dict[str, str] = {
    **{m.value: n.value for m, n in SOCCERNET_PITCH.marking_permutation(-1.0, -1.0).items()},
    **{u: u for u in UNKNOWN_CLASSES},
}
"""The metric's left/right mirror (180° rotation about the centre): class name -> mirrored class name."""

FLIP_X: dict[str, str] = {m.value: n.value for m, n in SOCCERNET_PITCH.marking_permutation(-1.0, 1.0).items()}
"""Class relabelling under x -> -x, i.e. what a horizontal image flip needs."""

FLIP_KEYPOINTS = SOCCERNET_PITCH.keypoint_permutation(-1.0, 1.0)
"""(57,) keypoint i of an image is keypoint ``FLIP_KEYPOINTS[i]`` of its mirror (x -> -x: left <-> right)."""
FLIP_LINES = SOCCERNET_PITCH.line_permutation(-1.0, 1.0)
"""(23,) the same relabelling of the line classes."""
ROTATE_KEYPOINTS = SOCCERNET_PITCH.keypoint_permutation(-1.0, -1.0)
"""(57,) the 180° rotation about the centre (the metric's mirror; views along the long axis)."""
ROTATE_LINES = SOCCERNET_PITCH.line_permutation(-1.0, -1.0)
"""(23,) the same for the line classes."""
FLIP_TB_KEYPOINTS = SOCCERNET_PITCH.keypoint_permutation(1.0, -1.0)
"""(57,) y -> -y: near <-> far touch line."""


def mirror_labels(annotation: Mapping[str, object]) -> dict[str, object]:
    """Rename every class to its 180°-mirror (coordinates untouched), as the metric's ``mirror_labels``.

    Raises:
        KeyError: a class the pitch model does not know.
    """
    out: dict[str, object] = {}
    for name, value in annotation.items():
        if name not in MIRROR:
            raise KeyError(f"unknown SoccerNet class {name!r}")
        out[MIRROR[name]] = value
    return out


def keypoint_names() -> list[str]:
    return [k.name for k in Keypoint]


def keypoints_in_group(group: KeypointGroup) -> tuple[Keypoint, ...]:
    return tuple(k for k in Keypoint if keypoint_group(k) is group)


def as_markings(names: Iterable[str]) -> list[Marking]:
    """Class names -> markings, raising ``KeyError`` on the first unknown one."""
    return [Marking.from_name(n) for n in names]
