"""The pitch model against the metric's sampling, the reference keypoint table and the official mirror list."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pitchcal.pitch import (
    CLASS_NAMES,
    EXTRA_KEYPOINTS,
    FLIP_X,
    LINE_CONIC_SOURCES,
    LINE_INDEX,
    LINE_LINE_SOURCES,
    LINE_MODEL_CLASSES,
    MIRROR,
    SOCCERNET_PITCH,
    TANGENT_SOURCES,
    Keypoint,
    KeypointGroup,
    Marking,
    Pitch,
    Plane,
    keypoint_group,
    mirror_labels,
)

P = SOCCERNET_PITCH

# soccernet-metric.md §(c): the official point counts of get_polylines(sampling_factor=0.9) per element
OFFICIAL_COUNTS = {
    "Side line top": 117, "Side line bottom": 117, "Side line left": 76, "Side line right": 76, "Middle line": 76,
    "Big rect. left main": 45, "Big rect. right main": 45, "Big rect. left top": 19, "Big rect. left bottom": 19,
    "Big rect. right top": 19, "Big rect. right bottom": 19, "Small rect. left main": 21,
    "Small rect. right main": 21, "Small rect. left top": 7, "Small rect. left bottom": 7,
    "Small rect. right top": 7, "Small rect. right bottom": 7, "Goal left crossbar": 9, "Goal right crossbar": 9,
    "Goal left post left ": 3, "Goal left post right": 3, "Goal right post left": 3, "Goal right post right": 3,
    "Circle central": 287, "Circle left": 86, "Circle right": 86,
}  # fmt: skip

# the official `SoccerPitch.symetric_classes` (sn-calibration, after 4cdccb2), as listed in soccernet-metric.md
OFFICIAL_MIRROR = {
    "Side line top": "Side line bottom", "Side line bottom": "Side line top", "Side line left": "Side line right",
    "Middle line": "Middle line", "Side line right": "Side line left",
    "Big rect. left top": "Big rect. right bottom", "Big rect. left bottom": "Big rect. right top",
    "Big rect. left main": "Big rect. right main", "Big rect. right top": "Big rect. left bottom",
    "Big rect. right bottom": "Big rect. left top", "Big rect. right main": "Big rect. left main",
    "Small rect. left top": "Small rect. right bottom", "Small rect. left bottom": "Small rect. right top",
    "Small rect. left main": "Small rect. right main", "Small rect. right top": "Small rect. left bottom",
    "Small rect. right bottom": "Small rect. left top", "Small rect. right main": "Small rect. left main",
    "Circle left": "Circle right", "Circle central": "Circle central", "Circle right": "Circle left",
    "Goal left crossbar": "Goal right crossbar", "Goal left post left ": "Goal right post left",
    "Goal left post right": "Goal right post right", "Goal right crossbar": "Goal left crossbar",
    "Goal right post left": "Goal left post left ", "Goal right post right": "Goal left post right",
    "Goal unknown": "Goal unknown", "Line unknown": "Line unknown",
}  # fmt: skip

# sportlight-reference.md §2: index -> (x, y, z) m, to the table's precision
REFERENCE_KEYPOINTS = {
    0: (-52.5, 3.66, -2.44), 1: (-52.5, -3.66, -2.44), 2: (-52.5, 3.66, 0), 3: (-52.5, -3.66, 0),
    4: (-47, 9.16, 0), 5: (-47, -9.16, 0), 6: (-52.5, 9.16, 0), 7: (-52.5, -9.16, 0), 8: (-36, 20.16, 0),
    9: (-36, -20.16, 0), 10: (-52.5, 20.16, 0), 11: (-52.5, -20.16, 0), 12: (-52.5, 34, 0), 13: (-52.5, -34, 0),
    14: (0, 34, 0), 15: (0, -34, 0), 16: (36, 20.16, 0), 17: (36, -20.16, 0), 18: (52.5, 20.16, 0),
    19: (52.5, -20.16, 0), 20: (47, 9.16, 0), 21: (47, -9.16, 0), 22: (52.5, 9.16, 0), 23: (52.5, -9.16, 0),
    24: (52.5, -3.66, -2.44), 25: (52.5, 3.66, -2.44), 26: (52.5, -3.66, 0), 27: (52.5, 3.66, 0),
    28: (52.5, 34, 0), 29: (52.5, -34, 0), 30: (8.812, -2.462, 0), 31: (-8.812, -2.462, 0),
    32: (8.812, 2.462, 0), 33: (-8.812, 2.462, 0), 34: (6.470, -6.470, 0), 35: (-6.470, -6.470, 0),
    36: (6.470, 6.470, 0), 37: (-6.470, 6.470, 0), 38: (9.15, 0, 0), 39: (-9.15, 0, 0), 40: (0, -9.15, 0),
    41: (0, 9.15, 0), 42: (0, 0, 0), 43: (-32.35, 0, 0), 44: (-36, 7.312, 0), 45: (-36, -7.312, 0),
    46: (-32.509, -1.700, 0), 47: (-32.509, 1.700, 0), 48: (-41.5, 0, 0), 49: (-36, 0, 0), 50: (32.35, 0, 0),
    51: (36, 7.312, 0), 52: (36, -7.312, 0), 53: (32.509, -1.700, 0), 54: (32.509, 1.700, 0), 55: (41.5, 0, 0),
    56: (36, 0, 0),
}  # fmt: skip
REFERENCE_GROUPS = {"line-line": range(0, 30), "tangent": (30, 31, 32, 33, 46, 47, 53, 54),
                    "line-conic": (40, 41, 44, 45, 51, 52)}  # fmt: skip


def test_class_names() -> None:
    assert len(CLASS_NAMES) == 26 and len(set(CLASS_NAMES)) == 26
    assert "Goal left post left " in CLASS_NAMES  # the trailing space of the official name
    assert set(CLASS_NAMES) | {"Goal unknown", "Line unknown"} == set(OFFICIAL_MIRROR)
    with pytest.raises(KeyError, match="unknown SoccerNet class"):
        Marking.from_name("Goal left post left")


def test_metric_sampling_counts_and_order() -> None:
    polys = P.sample_polylines(0.9, 0.2)
    assert {m.value: len(p) for m, p in polys.items()} == OFFICIAL_COUNTS
    for m, (a, b) in P.segments.items():
        pts = polys[m]
        np.testing.assert_array_equal(pts[0], a)
        np.testing.assert_array_equal(pts[-1], b)
        gaps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        np.testing.assert_allclose(gaps[:-1], 0.9, atol=1e-9)  # 0.9 m steps, then a last gap of 0.9-1.8 m
        assert 0.9 - 1e-9 <= gaps[-1] < 1.8 + 1e-9
    post = polys[Marking.GOAL_LEFT_POST_LEFT]
    np.testing.assert_allclose(post[:, 2], [-2.44, -1.54, 0.0])  # 0, 0.9 and 2.44 m from the top
    centre = polys[Marking.CIRCLE_CENTRAL]
    np.testing.assert_allclose(centre[0], [9.15, 0, 0])
    assert centre[1, 1] > 0  # starts towards +y
    np.testing.assert_allclose(centre[-1, :2], [9.145, -0.291], atol=1e-3)  # open: the last gap is not closed
    np.testing.assert_allclose(np.linalg.norm(centre[:, :2], axis=1), 9.15)
    left = polys[Marking.CIRCLE_LEFT]
    np.testing.assert_allclose(left[0, :2], [-36, -7.3125], atol=1e-4)
    np.testing.assert_allclose(left[-1, :2], [-36, 7.3125], atol=1e-4)
    assert left[:, 0].max() == pytest.approx(-32.35, abs=1e-2)  # through the apex
    assert np.linalg.norm(left[-1] - left[-2]) == pytest.approx(0.144, abs=1e-3)
    right = polys[Marking.CIRCLE_RIGHT]
    np.testing.assert_allclose(right[0, :2], [36, 7.3125], atol=1e-4)
    np.testing.assert_allclose(right[-1, :2], [36, -7.3125], atol=1e-4)


def test_57_keypoints_match_the_reference_table() -> None:
    kp = P.keypoints
    assert kp.shape == (57, 3) and len(Keypoint) == 57
    for i, xyz in REFERENCE_KEYPOINTS.items():
        np.testing.assert_allclose(kp[i], xyz, atol=1.5e-3, err_msg=Keypoint(i).name)
    for name, idx in REFERENCE_GROUPS.items():
        assert {keypoint_group(Keypoint(i)).value for i in idx} == {name}
    assert len(EXTRA_KEYPOINTS) == 13 and all(
        keypoint_group(k) is KeypointGroup.EXTRA for k in EXTRA_KEYPOINTS
    )
    assert len(LINE_LINE_SOURCES) == 30 and len(LINE_CONIC_SOURCES) == 6 and len(TANGENT_SOURCES) == 8
    # the exact constructions behind the table's rounded values
    assert kp[Keypoint.BL_16M_LINE_AND_PENALTY_ARC_INTERSECTION, 1] == pytest.approx(
        math.sqrt(9.15**2 - 5.5**2)
    )
    assert Keypoint(0).name == "L_GOAL_TL_POST" and Keypoint(56).name == "R_MIDDLE_PENALTY"


def test_tangent_points_are_tangent() -> None:
    kp = P.keypoints
    for k, (conic, ref) in TANGENT_SOURCES.items():
        c = np.array(P.circles[conic].centre)
        t, e = kp[k, :2], kp[ref, :2]
        assert np.linalg.norm(t - c) == pytest.approx(9.15)
        assert np.dot(t - c, e - t) == pytest.approx(0.0, abs=1e-9)  # radius ⟂ tangent line


def test_mirror_map_is_the_official_one() -> None:
    assert MIRROR == OFFICIAL_MIRROR
    ann = {"Side line top": [1], "Goal left post left ": [2], "Circle central": [3]}
    assert mirror_labels(ann) == {"Side line bottom": [1], "Goal right post left": [2], "Circle central": [3]}
    with pytest.raises(KeyError):
        mirror_labels({"nope": []})


def test_flip_permutations_are_involutions() -> None:
    for sx, sy in ((-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0)):
        perm = P.keypoint_permutation(sx, sy)
        np.testing.assert_array_equal(perm[perm], np.arange(57))
        np.testing.assert_allclose(P.keypoints[perm], P.keypoints * [sx, sy, 1.0], atol=1e-9)
        lp = P.line_permutation(sx, sy)
        np.testing.assert_array_equal(lp[lp], np.arange(23))
    # the 180° rotation is the metric's mirror; x -> -x swaps left/right and the posts' left/right
    assert {m.value: n.value for m, n in P.marking_permutation(-1, -1).items()} == {
        k: v for k, v in OFFICIAL_MIRROR.items() if "unknown" not in k
    }
    assert FLIP_X["Big rect. left top"] == "Big rect. right top"
    assert FLIP_X["Goal left post left "] == "Goal right post right"
    perm = P.keypoint_permutation(-1.0, 1.0)
    assert perm[Keypoint.L_GOAL_TL_POST] == Keypoint.R_GOAL_TR_POST


def test_lines_and_planes() -> None:
    assert len(LINE_MODEL_CLASSES) == 23 and not any(m.is_conic for m in LINE_MODEL_CLASSES)
    assert (
        LINE_MODEL_CLASSES[0] is Marking.GOAL_LEFT_POST_LEFT
        and LINE_MODEL_CLASSES[22] is Marking.BIG_RECT_LEFT_BOTTOM
    )
    assert all(LINE_INDEX[m] == i for i, m in enumerate(LINE_MODEL_CLASSES))
    ground = set(P.plane_indices(Plane.GROUND).tolist())
    assert ground == set(range(57)) - {0, 1, 24, 25}  # the crossbar/post junctions are off the ground
    left = set(P.plane_indices(Plane.GOAL_LEFT).tolist())
    assert left == {i for i in range(57) if P.keypoints[i, 0] == -52.5} == {0, 1, 2, 3, 6, 7, 10, 11, 12, 13}
    right = set(P.plane_indices(Plane.GOAL_RIGHT).tolist())
    assert right == {18, 19, 22, 23, 24, 25, 26, 27, 28, 29}
    for m in (Marking.GOAL_LEFT_CROSSBAR, Marking.GOAL_RIGHT_POST_LEFT):
        assert P.marking_plane(m) is not Plane.GROUND


def test_other_pitch_sizes() -> None:
    small = Pitch(length=100.0, width=64.0)
    assert small.keypoints[Keypoint.TR_PITCH_CORNER].tolist() == [50.0, -32.0, 0.0]
    assert len(small.sample_polylines()[Marking.SIDE_LINE_TOP]) == int(100 / 0.9 - 1) + 2
