"""SoccerNet annotations -> the 57 keypoints and 23 line targets (the paper's data pipeline, made safe).

Pipeline of :func:`derive` (each step's failures become warnings, never exceptions):

1. parse the normalised polylines into pixels (x·(W−1), y·(H−1)); unknown classes are kept aside;
   invalid, non-finite and duplicate points are dropped with a warning.
2. fit every straight class (homogeneous total least squares) and intersect the 30 line-line pairs with the
   two-step refinement (:func:`pitchcal.geometry.lines.refined_intersection`) on the 3 points of each line
   nearest the coarse corner (the reference uses 2; see :data:`LOCAL_FIT_POINTS`).
3. detect reflected label sets (top/bottom or left/right swapped alone, which no camera can produce): every
   triangle of ground line-line points must keep its world orientation; a reflected set is repaired by the
   top/bottom relabelling; an inconsistent one (mixed orientations: some classes mislabelled) is rejected.
4. the paper's left/right remap (§3.5 of the reference spec): for a view along the long axis, the goal area
   nearest the camera becomes "left" (the 180° relabelling, which the metric forgives).
5. the annotation homography: seeded by RANSAC on the ground line-line points (or by a point + line DLT when
   they are too few or collinear) and refined on those points, every annotated ground line (point-to-line
   distances) and every arc (Sampson distances to the projected circle), robustly; it is used only if it fits
   all of them (mean < 3 px) with a real camera's orientation. Its parameter covariance gives a prediction std
   at any pitch point.
6. circles: the image of each known circle through that homography (otherwise a joint fit with the line-line
   points, otherwise a Halir-Flusser ellipse of the arc on normalised coordinates); line-conic intersections and
   tangent points from the known external points, solved analytically (complex and near-tangent roots rejected),
   each root chosen geometrically: by the order of the points along the line (a corner on the same line), by the
   side of the line the drawn arc lies on, by the homography, and only as a last resort by the image heuristic;
   cues that disagree drop the point. A conic point that disagrees with the homography beyond 3 combined stds
   is dropped.
7. propagated uncertainties (click noise >= 1 px, line fits, intersection angles, homography covariance) give
   every point its quality; too uncertain line-line points (std > 10 px) and fills (std > 5 px) are not kept.
   The homography fills the 13 extras and any missing ground point it predicts well enough.
8. the margin filter, a last guard against two keypoints on one pixel, and the 23 line segments (TLS fit of
   each class, extreme projected points; degenerate ones dropped individually).
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from pitchcal.geometry.conics import (
    ConicLineRoots,
    EllipseFit,
    FitFailure,
    circle_conic,
    ellipse_from_conic,
    fit_ellipse,
    fit_projected_circle,
    image_conic,
    intersect_conic_line,
    tangent_points,
)
from pitchcal.geometry.homography import (
    AnnotationHomography,
    HomographyFit,
    annotation_residuals,
    apply,
    dlt_points_lines,
    fit_annotation_homography,
    fit_trusted_homography,
    line_through,
    orientation_signs,
    prediction_std,
    triangle_orientation_vote,
)
from pitchcal.geometry.lines import (
    LineFit,
    fit_line,
    intersection_std,
    refined_intersection,
    segment_extremities,
    signed_distance,
    unique_points,
)
from pitchcal.pitch import (
    CONIC_MARKINGS,
    LINE_CONIC_SOURCES,
    LINE_LINE_SOURCES,
    LINE_MODEL_CLASSES,
    MIRROR,
    NUM_KEYPOINTS,
    NUM_LINES,
    SOCCERNET_PITCH,
    TANGENT_SOURCES,
    Keypoint,
    Marking,
    Pitch,
    Plane,
)

log = logging.getLogger(__name__)

FloatArray = np.ndarray

__all__ = [
    "AnnotationError",
    "Derived",
    "derive",
    "load_annotation",
    "SOURCE_LINE_LINE",
    "SOURCE_LINE_CONIC",
    "SOURCE_TANGENT",
    "SOURCE_HOMOGRAPHY",
    "ground_line_line_indices",
    "CONIC_DERIVED_INDICES",
]

SOURCE_LINE_LINE = "line-line"
SOURCE_LINE_CONIC = "line-conic"
SOURCE_TANGENT = "tangent"
SOURCE_HOMOGRAPHY = "homography"

CONIC_DERIVED_INDICES: tuple[int, ...] = tuple(
    sorted([*map(int, LINE_CONIC_SOURCES), *map(int, TANGENT_SOURCES)])
)
"""Indices of the analytically derived conic points (line-conic and tangent)."""

MAX_ABS_NORMALISED = 2.0
"""Normalised coordinates beyond [-1, 2] are treated as invalid (a little outside [0, 1] is normal)."""
MAX_ELLIPSE_RMS_PX = 4.0
CLICK_SIGMA_PX = 1.0
"""Assumed std of an annotator's click (px): the floor of every propagated uncertainty."""
LOCAL_FIT_POINTS = 3
"""Points per line of the two-step scheme's local refit (the reference: 2). Measured on 200 simulated
annotations of real cameras (1 px clicks): line-line error median 1.64 -> 1.45 px, > 5 px 11.6% -> 6.9%
(pinhole), 1.74 -> 1.51 px and 13.3% -> 8.0% with radial distortion; on sn22-dev against the NBJW/PnLCalib
cameras > 10 px 2.1% -> 1.6%; keypoints-only oracle Score +0.003. More points stop helping (5: the same)."""
MAX_LINE_LINE_STD_PX = 10.0
"""A line-line point whose propagated std exceeds this (px) is not kept."""
MAX_FILL_STD_PX = 5.0
"""A homography-filled point whose prediction std exceeds this (px) is not kept."""
MAX_FILL_RESIDUAL_PX = 3.0
"""A fill homography must fit its points and the annotated lines and arcs this well (mean, px)."""
CONIC_FILL_TOLERANCE_PX = 6.0
"""An analytic conic point farther than this from the annotation homography is dropped (px)."""
OUTLIER_CLASS_PX = 6.0
"""A class this far (median, px) off the homography of all the others is dropped as inconsistent."""
MIN_CLASSES_AFTER_DROP = 4
"""At least this many annotated ground classes must remain after dropping one."""
MIN_PIXEL_SEPARATION = 1.0
"""Two keypoints closer than this (px) are "on one pixel"."""


class AnnotationError(ValueError):
    """An annotation file that cannot be used at all (unreadable, not JSON, not a ``{class: [points]}`` object)."""


def load_annotation(path: str | Path) -> dict[str, list[dict]]:
    """Read a SoccerNet annotation JSON (``{class: [{"x", "y"}, ...]}``, normalised).

    Raises:
        AnnotationError: unreadable file, invalid JSON, or not a mapping of class names to lists.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise AnnotationError(f"cannot read {p}: {exc}") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise AnnotationError(f"not valid JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise AnnotationError(f"expected an object of classes, got {type(data).__name__}")
    for k, v in data.items():
        if not isinstance(v, list):
            raise AnnotationError(f"class {k!r}: expected a list of points, got {type(v).__name__}")
    return data


@dataclass
class Derived:
    """Everything derived from one annotation (see the module docstring for how).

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
def _side_classes(pitch: Pitch) -> tuple[frozenset[Marking], frozenset[Marking]]:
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


# ------------------------------------------------------------------------------------------- parsing
def _parse(
    annotation: Any, w: int, h: int, warnings: list[str]
) -> tuple[dict[Marking, FloatArray], list[str]]:
    classes: dict[Marking, FloatArray] = {}
    unknown: list[str] = []
    if not isinstance(annotation, Mapping):
        warnings.append(f"annotation is not a mapping of classes ({type(annotation).__name__})")
        return classes, unknown
    for name, pts in annotation.items():
        try:
            marking = Marking.from_name(str(name))
        except KeyError:
            unknown.append(str(name))
            continue
        if not isinstance(pts, list | tuple):
            warnings.append(f"{marking.value}: points are not a list")
            continue
        xy = []
        bad = 0
        for p in pts:
            try:
                x, y = float(p["x"]), float(p["y"])
            except (TypeError, KeyError, ValueError):
                bad += 1
                continue
            if (
                not (math.isfinite(x) and math.isfinite(y))
                or max(abs(x - 0.5), abs(y - 0.5)) > MAX_ABS_NORMALISED - 0.5
            ):
                bad += 1
                continue
            xy.append((x * (w - 1), y * (h - 1)))
        if bad:
            warnings.append(f"{marking.value}: {bad} invalid point(s) dropped")
        if not xy:
            warnings.append(f"{marking.value}: no valid points")
            continue
        arr = np.array(xy, dtype=np.float64)
        uniq = unique_points(arr, tol=1e-3)
        if len(uniq) < len(arr):
            warnings.append(f"{marking.value}: {len(arr) - len(uniq)} duplicate point(s) dropped")
        classes[marking] = uniq
    return classes, unknown


# ------------------------------------------------------------------------------------------- line-line
@dataclass
class _LL:
    point: FloatArray
    quality: float
    fits: tuple[LineFit, LineFit]
    std: float = 1.0


_LLMemo = dict[
    tuple[int, int], tuple[FloatArray, FloatArray, tuple[FloatArray, LineFit, LineFit] | None, float]
]
"""Per :func:`derive` call: (id(points a), id(points b)) -> (points a, points b, intersection, std)."""


def _key(*arrays: FloatArray) -> tuple[bytes, ...]:
    """Exact content key of float arrays (shape included), for reusing deterministic fits."""
    out: list[bytes] = []
    for a in arrays:
        a = np.ascontiguousarray(a, dtype=np.float64)
        out += [str(a.shape).encode(), a.tobytes()]
    return tuple(out)


class _FitCache:
    """Per :func:`derive` call: the deterministic homography fits by exact input, so that the fill does not redo
    the RANSAC and the annotation refinement that the annotation-homography step already ran on the same points
    (it does whenever that homography was rejected)."""

    def __init__(self) -> None:
        self._trusted: dict[tuple[bytes, ...], HomographyFit | None] = {}
        self._annotation: dict[tuple[bytes, ...], AnnotationHomography | None] = {}

    def trusted(self, src: FloatArray, dst: FloatArray) -> HomographyFit | None:
        """:func:`fit_trusted_homography` (``min_inliers=4``); a fresh copy each time (callers modify it)."""
        key = _key(src, dst)
        if key not in self._trusted:
            self._trusted[key] = fit_trusted_homography(src, dst, min_inliers=4)
        fit = self._trusted[key]
        return None if fit is None else replace(fit, reasons=list(fit.reasons))

    def annotation(
        self,
        h0: FloatArray,
        src: FloatArray,
        dst: FloatArray,
        lines_obs: list[tuple[FloatArray, FloatArray]],
        conics_obs: list[tuple[FloatArray, FloatArray]],
    ) -> AnnotationHomography | None:
        """:func:`fit_annotation_homography` with the default options (the result is never modified)."""
        key = (
            _key(h0, src, dst)
            + tuple(b for w, q in lines_obs for b in _key(w, q))
            + (b"|",)
            + tuple(b for w, q in conics_obs for b in _key(w, q))
        )
        if key not in self._annotation:
            self._annotation[key] = fit_annotation_homography(h0, src, dst, lines_obs, conics_obs)
        return self._annotation[key]


_LINE_FITS: dict[tuple[tuple[int, ...], bytes], LineFit | None] = {}
"""Content-keyed memo of :func:`fit_line` (deterministic): the relabellings, the remap test, the line-conic
points and the line targets fit the same point arrays again."""


def _fit_line(points: FloatArray) -> LineFit | None:
    """:func:`pitchcal.geometry.lines.fit_line`, memoised by the exact content of ``points`` (N, 2)."""
    a = np.ascontiguousarray(points, dtype=np.float64)
    key = (a.shape, a.tobytes())
    try:
        return _LINE_FITS[key]
    except KeyError:
        pass
    if len(_LINE_FITS) > 4096:
        _LINE_FITS.clear()
    fit = _LINE_FITS[key] = fit_line(a)
    return fit


def _line_line(
    classes: Mapping[Marking, FloatArray], warnings: list[str] | None, memo: _LLMemo | None = None
) -> dict[int, _LL]:
    """The line-line keypoints of a labelling; ``memo`` reuses the intersections of the same point arrays.

    The relabellings (reflection repair, left/right remap) only rename classes, so the same pairs of point
    arrays are intersected again under other keypoint indices: the result depends on the arrays alone.
    """
    out: dict[int, _LL] = {}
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
                    full[m] = _fit_line(p)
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
        out[int(kp)] = _LL(point=x, quality=_quality(std), fits=(f1, f2), std=std)
    return out


def _quality(std: float) -> float:
    """Confidence in [0, 1] from a position std (px): 0.8 at 1 px, 0.5 at 2 px, 0.2 at 4 px."""
    return 1.0 / (1.0 + (std / 2.0) ** 2)


def _orientation_check(
    ll: Mapping[int, _LL], pitch: Pitch, ground: tuple[int, ...], box: tuple[float, float, float, float]
) -> tuple[int, int]:
    idx = [k for k in ground if k in ll and _in_box(ll[k].point, box)]
    if len(idx) < 3:
        return 0, 0
    world = pitch.keypoints[idx, :2]
    image = np.array([ll[k].point for k in idx])
    return triangle_orientation_vote(world, image)


def _in_box(p: FloatArray, box: tuple[float, float, float, float]) -> bool:
    return bool(box[0] <= p[0] <= box[2] and box[1] <= p[1] <= box[3])


def _line_conic_roots(
    ellipse: EllipseFit | None, line_points: FloatArray | None
) -> tuple[LineFit, ConicLineRoots | str] | None:
    """The full TLS fit of a straight class and its two unordered intersections with a fitted conic.

    Returns None when the conic or the line is missing or degenerate, ``(fit, reason)`` when the roots are
    complex or near-tangent. Shared by the left/right remap test and the line-conic points.
    """
    if ellipse is None or line_points is None or len(line_points) < 2:
        return None
    fit = _fit_line(line_points)
    if fit is None:
        return None
    return fit, intersect_conic_line(ellipse.conic, fit.line)


# ------------------------------------------------------------------------------------------- remap
def _needs_remap(
    classes: Mapping[Marking, FloatArray],
    ll: Mapping[int, _LL],
    ellipses: Mapping[Marking, EllipseFit],
    pitch: Pitch,
    w: int,
    h: int,
) -> bool:
    """The paper's FixLRAmbiguous rule, on points inside the image (margin 0)."""
    pts: dict[int, FloatArray] = {k: v.point for k, v in ll.items()}
    # unordered line-conic roots: enough for the horizontality test and the side medians
    for kp, (conic, line, _side) in LINE_CONIC_SOURCES.items():
        found = _line_conic_roots(ellipses.get(conic), classes.get(line))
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
    left_c, right_c = _side_classes(pitch)
    return sum(m in classes for m in right_c) > sum(m in classes for m in left_c)


# ------------------------------------------------------------------------------------------- conics
def _fit_conics(
    classes: Mapping[Marking, FloatArray], w: int, h: int, warnings: list[str]
) -> dict[Marking, EllipseFit]:
    out: dict[Marking, EllipseFit] = {}
    for m in sorted(CONIC_MARKINGS, key=lambda c: c.value):
        p = classes.get(m)
        if p is None:
            continue
        fit = fit_ellipse(p)
        if isinstance(fit, FitFailure):
            warnings.append(f"{m.value}: no ellipse ({fit.reason})")
            continue
        size = max(w, h)
        if fit.axes[0] > 20 * size or np.linalg.norm(fit.centre - [w / 2, h / 2]) > 20 * size:
            warnings.append(
                f"{m.value}: ellipse absurd for the view (semi-axes {fit.axes.round(0).tolist()} px)"
            )
            continue
        if fit.rms > MAX_ELLIPSE_RMS_PX:
            warnings.append(f"{m.value}: ellipse fits its points poorly (rms {fit.rms:.1f} px)")
            continue
        out[m] = fit
    return out


def _line_fit_near(points: FloatArray, near: FloatArray, full: LineFit) -> LineFit:
    """Refit a line on its annotated points nearest ``near`` (two-step scheme), keeping the full fit if degenerate."""
    if len(points) <= 2:
        return full
    d = np.linalg.norm(points - near, axis=1)
    f = _fit_line(points[np.argsort(d)[:2]])
    return f if f is not None and f.extent > 5.0 else full


@dataclass
class _Cues:
    """Per image: which image side of a line holds world x > 0 etc."""

    left_pts: FloatArray
    right_pts: FloatArray


def _root_order_votes(
    roots: FloatArray,
    line: Marking,
    arc: FloatArray,
    conic: Marking,
    ll: Mapping[int, _LL],
    hom: HomographyFit | AnnotationHomography | None,
    cues: _Cues,
    pitch: Pitch,
) -> list[tuple[str, int]]:
    """Votes for which of the two roots is the top one (world y < 0): a list of (cue name, root index)."""
    votes: list[tuple[str, int]] = []
    world = pitch.keypoints
    # (a) order along the line, from a known corner on the same line (|y| beyond the roots' |y|)
    for kp, (a, b) in LINE_LINE_SOURCES.items():
        if line not in (a, b) or int(kp) not in ll or Plane.GROUND not in pitch.keypoint_planes[kp]:
            continue
        ref = ll[int(kp)].point
        d = np.linalg.norm(roots - ref, axis=1)
        nearer = int(np.argmin(d))
        if abs(d[0] - d[1]) < 1.0:
            continue
        votes.append(("order", nearer if world[kp, 1] < 0 else 1 - nearer))
    # (b) the side of the line: direction top->bottom (world +y) has world +x on its right-hand... the
    #     orientation-preserving map keeps cross(d, offset) < 0 for offsets towards world +x.
    d01 = roots[1] - roots[0]  # candidate direction if root 0 is top

    def cross(dv: FloatArray, off: FloatArray) -> float:
        return float(dv[0] * off[1] - dv[1] * off[0])

    mid = roots.mean(axis=0)
    if conic is not Marking.CIRCLE_CENTRAL:
        centre_x = pitch.circles[conic].centre[0]
        line_x = pitch.segments[line][0][0]
        arc_towards_plus_x = line_x < centre_x + pitch.circle_radius and centre_x < 0  # left arc: +x side
        arc_sign = +1.0 if centre_x < 0 else -1.0  # the drawn arc lies at world +x (left) / -x (right)
        del arc_towards_plus_x
        s = np.median([cross(d01, p - mid) for p in arc])
        if abs(s) > 1e-6:
            # root 0 is top iff the arc's side has cross < 0 for +x offsets
            top0 = (s < 0) if arc_sign > 0 else (s > 0)
            votes.append(("arc side", 0 if top0 else 1))
    else:
        for pts, sign in ((cues.right_pts, +1.0), (cues.left_pts, -1.0)):
            if len(pts) == 0:
                continue
            s = np.median([cross(d01, p - mid) for p in pts])
            if abs(s) > 1e-6:
                top0 = (s < 0) if sign > 0 else (s > 0)
                votes.append(("side classes", 0 if top0 else 1))
    # (c) a trusted homography of the line-line points
    if hom is not None:
        try:
            inv = np.linalg.inv(hom.h)
        except np.linalg.LinAlgError:
            inv = None
        if inv is not None:
            wr, wv = apply(inv, roots)
            if np.all(np.isfinite(wr)) and wr[0, 1] * wr[1, 1] < 0:
                votes.append(("homography", int(np.argmin(wr[:, 1]))))
    return votes


def _heuristic_top(roots: FloatArray) -> int:
    """The image heuristic (last resort): top = higher in the image; for a horizontal pair, the left one."""
    dx, dy = abs(roots[0, 0] - roots[1, 0]), abs(roots[0, 1] - roots[1, 1])
    if dy < 1 or dx / max(dy, 1e-9) > 10:
        return int(np.argmin(roots[:, 0]))
    return int(np.argmin(roots[:, 1]))


# ------------------------------------------------------------------------------------------- derive
def _empty(w: int, h: int, warnings: list[str], unknown: list[str]) -> Derived:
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


def _check_conic_points(
    kp: FloatArray,
    quality: FloatArray,
    sources: list[str | None],
    sigma: FloatArray,
    indices: list[int],
    pred: FloatArray,
    pred_std: FloatArray,
    n_sigmas: float,
    label: str,
    fuse: bool,
    warnings: list[str],
) -> None:
    """Drop (in place) each analytic conic point farther from a homography's prediction than ``n_sigmas`` of
    both uncertainties (+1 px); with ``fuse``, move the others to the inverse-variance mean of the two."""
    for ci, p_h, s_h in zip(indices, pred, pred_std, strict=True):
        dist = float(np.linalg.norm(p_h - kp[ci]))
        tol = n_sigmas * math.sqrt(s_h**2 + sigma[ci] ** 2) + 1.0
        if not dist <= tol:
            warnings.append(
                f"kp {ci}: {sources[ci]} point {dist:.1f} px off the {label} homography "
                f"(tolerance {tol:.1f} px), dropped"
            )
            kp[ci], quality[ci], sources[ci] = np.nan, np.nan, None
        elif fuse:
            _fuse(kp, quality, sigma, ci, p_h, float(s_h))


def _circle_images(
    h: FloatArray, classes: Mapping[Marking, FloatArray], pitch: Pitch
) -> dict[Marking, EllipseFit]:
    """The ellipses a trusted ground homography ``h`` (pitch metres -> px) makes of the known circles, for every
    circle class annotated with at least 3 points (its points parametrise the visible arc)."""
    out: dict[Marking, EllipseFit] = {}
    for m in sorted(CONIC_MARKINGS, key=lambda c: c.value):
        arc = classes.get(m)
        if arc is None or len(arc) < 3:
            continue
        c = pitch.circles[m]
        ic = image_conic(h, circle_conic(np.array(c.centre), c.radius))
        ef = ellipse_from_conic(ic, arc) if ic is not None else FitFailure("singular homography")
        if isinstance(ef, EllipseFit):
            out[m] = ef
    return out


def derive(
    annotation: Mapping,
    width: int = 960,
    height: int = 540,
    margin: float = 3.0,
    *,
    pitch: Pitch = SOCCERNET_PITCH,
    remap: bool = True,
    fill: bool = True,
    conic_check: bool = True,
    joint_conics: bool = True,
    consistency_sigmas: float = 3.0,
    reject_inconsistent: bool = True,
    drop_outlier_class: bool = True,
    fuse_conics: bool = True,
    fuse_line_line: bool = False,
) -> Derived:
    """Derive keypoints, their sources and qualities, and the line targets from one SoccerNet annotation.

    Args:
        annotation: ``{class name: [{"x": .., "y": ..}, ...]}`` normalised (as in ``<id>.json``).
        width, height: the pixel frame (pixels are x·(W−1), y·(H−1)).
        margin: a keypoint farther than this outside the image is missing (px).
        remap: apply the paper's left/right remap. fill: use a trusted homography for the extras.
        conic_check: drop analytic conic points that disagree with the annotation homography (or, without one,
            the line-line homography) by more than ``consistency_sigmas`` times their combined propagated
            uncertainty + 1 px; off only to measure the raw analytic points.
        joint_conics: fit each circle's image as the projection of the known circle through the annotation
            homography (line-line points + every annotated ground line + every arc); without one, jointly with
            the line-line points; else (and with False) the free Halir-Flusser ellipse of the arc alone.
        consistency_sigmas: see ``conic_check``.
        reject_inconsistent: an image whose ground points have mixed orientations (some classes mislabelled,
            not a plain reflection) gets no keypoints and no line targets.
        fuse_conics: an analytic conic point that passes ``conic_check`` against the annotation homography
            becomes the inverse-variance weighted mean of itself and that homography's prediction (both estimate
            the same image point from the same annotation, with different errors: the two-point local line fit
            and the arc's ellipse vs every line, arc and intersection at once); its quality follows the fused std.
        fuse_line_line: likewise, each line-line point the annotation homography keeps (the intersection of two
            straight fits extrapolated to the corner) becomes the inverse-variance mean of itself and that
            homography's prediction. The unfused point still serves the tangent and root-choice steps. Off by
            default: closer to the truth in simulation (pinhole cameras: median 1.66 -> 1.17 px) and to two
            pinhole calibrations of the dev images (2.43 -> 2.03 px), but it imposes the homography (no lens
            distortion) on every corner and the keypoints-only oracle calibration scores 0.8144 -> 0.8094.
        drop_outlier_class: when no homography passes its gates, find the ground class that the robust fit of
            everything disowns most; if the rest then fits a homography that passes the gates and that class is
            far off it (> ``OUTLIER_CLASS_PX``), derive the image without that class (a mislabelled or badly
            drawn class must not cost the whole image its fill). Likewise an image that ``reject_inconsistent``
            would reject is derived without the one straight class whose removal leaves a consistent, trusted
            set, when exactly one such class exists.

    Returns:
        :class:`Derived`; data problems are in ``warnings``, never raised.
    """
    w, h = int(width), int(height)
    warnings: list[str] = []
    classes, unknown = _parse(annotation, w, h, warnings)
    if unknown:
        warnings.append(f"unknown classes kept aside: {sorted(unknown)}")
    for m, p in classes.items():
        if not m.is_conic and len(p) < 2:
            warnings.append(f"{m.value}: a single point, no line")
    if not classes:
        return _empty(w, h, warnings, unknown)

    ground = ground_line_line_indices(pitch)
    box = (-w, -h, 2.0 * w, 2.0 * h)
    raw_names = {id(p): m.value for m, p in classes.items()}  # relabellings keep the arrays
    rejected_h: list[AnnotationHomography] = []  # homographies of everything that failed their gates
    # the options of a derivation again without one class (the mislabel retries; they never retry themselves)
    retry_kwargs: dict[str, Any] = dict(
        width=w, height=h, margin=margin, pitch=pitch, remap=remap, fill=fill, conic_check=conic_check,
        joint_conics=joint_conics, consistency_sigmas=consistency_sigmas, reject_inconsistent=reject_inconsistent,
        fuse_conics=fuse_conics, fuse_line_line=fuse_line_line,
    )  # fmt: skip

    # --- reflected label sets
    reflection: str | None = None
    ll_memo: _LLMemo = {}
    ll = _line_line(classes, None, ll_memo)
    agree, disagree = _orientation_check(ll, pitch, ground, box)
    if disagree > 0 and disagree >= 3 * max(agree, 1) or (agree == 0 and disagree > 0):
        tb = pitch.marking_permutation(1.0, -1.0)
        cand = _relabel(classes, tb)
        a2, d2 = _orientation_check(_line_line(cand, None, ll_memo), pitch, ground, box)
        if a2 > 0 and d2 * 3 <= a2:
            classes = cand
            reflection = "repaired"
            warnings.append(
                f"reflected label set (top/bottom or left/right swapped alone; {disagree}/{agree + disagree} "
                "triangles reflected): repaired by the top/bottom relabelling"
            )
        else:
            reflection = "inconsistent"
    elif disagree > 0 and agree > 0 and disagree > 0.2 * (agree + disagree):
        reflection = "inconsistent"
    if reflection == "inconsistent" and reject_inconsistent:
        salvaged = _without_mislabelled_class(annotation, classes, raw_names, pitch, retry_kwargs) if (
            drop_outlier_class and fill
        ) else None
        if salvaged is not None:
            salvaged.warnings[:0] = [*warnings, f"inconsistent labels ({disagree}/{agree + disagree} point "
                                     "triangles reflected) until one class was left out"]  # fmt: skip
            return salvaged
        # some classes are mislabelled and the geometry cannot tell which: a wrong point is worse than none
        warnings.append(
            f"inconsistent labels ({disagree}/{agree + disagree} point triangles reflected): image rejected"
        )
        rejected = _empty(w, h, warnings, unknown)
        rejected.reflection = reflection
        rejected.line_points = {m: p for m, p in classes.items() if not m.is_conic}
        rejected.conic_points = {m: p for m, p in classes.items() if m.is_conic}
        return rejected
    if reflection == "inconsistent":
        warnings.append(
            f"inconsistent labels ({disagree}/{agree + disagree} point triangles reflected): "
            "no homography-derived points"
        )

    # --- left/right remap
    ellipses = _fit_conics(classes, w, h, warnings)
    remapped = False
    if remap and _needs_remap(classes, _line_line(classes, None, ll_memo), ellipses, pitch, w, h):
        mirror = {m: Marking.from_name(MIRROR[m.value]) for m in Marking}
        classes = _relabel(classes, mirror)
        ellipses = {mirror[m]: e for m, e in ellipses.items()}
        remapped = True

    # --- line-line points (final labels)
    ll = _line_line(classes, warnings, ll_memo)
    kp = np.full((NUM_KEYPOINTS, 2), np.nan)
    quality = np.full(NUM_KEYPOINTS, np.nan)
    sources: list[str | None] = [None] * NUM_KEYPOINTS
    sigma_a = np.full(NUM_KEYPOINTS, np.inf)  # estimated position std (px) of the analytic conic points
    for k, v in ll.items():
        kp[k], quality[k], sources[k] = v.point, v.quality, SOURCE_LINE_LINE

    world = pitch.keypoints
    trust_labels = reflection != "inconsistent"
    ll_ground = [k for k in ground if k in ll and _in_box(ll[k].point, box)]
    hom_ll = None
    fits = _FitCache()
    if trust_labels and len(ll_ground) >= 4:
        hom_ll = fits.trusted(world[ll_ground, :2], np.array([ll[k].point for k in ll_ground]))
        if hom_ll is not None and not hom_ll.trusted:
            hom_ll = None

    # --- the annotation homography: line-line points, every annotated ground line and every arc together
    ann_h: AnnotationHomography | None = None
    if joint_conics and hom_ll is not None:
        inl = [k for k, ok in zip(ll_ground, hom_ll.inliers, strict=True) if ok]
        src_in = world[inl, :2]
        lines_obs, conics_obs = _annotation_evidence(classes, pitch)
        ah = fits.annotation(hom_ll.h, src_in, np.array([ll[k].point for k in inl]), lines_obs, conics_obs)
        res_pts = np.zeros(0)
        if ah is not None:
            mp, _ = apply(ah.h, src_in)
            res_pts = np.linalg.norm(mp - np.array([ll[k].point for k in inl]), axis=1)
        if (
            ah is not None
            and float(np.median(res_pts)) < MAX_FILL_RESIDUAL_PX
            and ah.curve_mean < MAX_FILL_RESIDUAL_PX
            and bool(np.all(orientation_signs(ah.h, src_in) > 0))
        ):
            ann_h = ah
            # line-line points the annotation homography (robust to them) disowns are wrong: drop them
            for k, r in zip(inl, res_pts, strict=True):
                if conic_check and r > max(3.0 * math.hypot(ll[k].std, CLICK_SIGMA_PX), 6.0):
                    warnings.append(
                        f"kp {k}: line-line point {r:.1f} px off the annotation homography, dropped"
                    )
                    del ll[k]
                    kp[k], quality[k], sources[k] = np.nan, np.nan, None
            if fuse_line_line:
                kept = [k for k in inl if k in ll]
                if kept:
                    pred_ll, _ = apply(ah.h, world[kept, :2])
                    std_ll = ah.std(world[kept, :2])
                    for k, p_h, s_h in zip(kept, pred_ll, std_ll, strict=True):
                        sig = np.full(NUM_KEYPOINTS, np.inf)
                        sig[k] = max(ll[k].std, CLICK_SIGMA_PX)
                        _fuse(kp, quality, sig, k, p_h, float(s_h))
            ellipses.update(_circle_images(ah.h, classes, pitch))
        elif ah is not None:
            rejected_h.append(ah)
            warnings.append(
                f"annotation homography rejected (points {ah.point_mean:.1f} px, lines/arcs {ah.curve_mean:.1f} px "
                "off on average): conics fitted per arc"
            )

    if joint_conics and trust_labels and hom_ll is None:
        # too few (or collinear) intersection points: seed from points and lines together
        ann_h = _line_seeded_homography(ll, ll_ground, classes, pitch, warnings, rejected_h)
        if ann_h is not None:
            ellipses.update(_circle_images(ann_h.h, classes, pitch))

    # --- conics as images of the known circles, fitted jointly with the line-line points
    if joint_conics and hom_ll is not None and ann_h is None:
        inl = [k for k, ok in zip(ll_ground, hom_ll.inliers, strict=True) if ok]
        for m in sorted(CONIC_MARKINGS, key=lambda c: c.value):
            arc = classes.get(m)
            if arc is None or len(arc) < 3:
                continue
            circle = pitch.circles[m]
            jf = fit_projected_circle(
                hom_ll.h, world[inl, :2], np.array([ll[k].point for k in inl]), np.array(circle.centre),
                circle.radius, arc,
            )  # fmt: skip
            if isinstance(jf, FitFailure):
                warnings.append(f"{m.value}: {jf.reason}")
                continue
            if jf.arc_rms > MAX_ELLIPSE_RMS_PX or jf.point_rms > MAX_ELLIPSE_RMS_PX:
                warnings.append(
                    f"{m.value}: arc and line-line points disagree (arc rms {jf.arc_rms:.1f} px, points rms "
                    f"{jf.point_rms:.1f} px); free ellipse kept"
                )
                continue
            ef = ellipse_from_conic(jf.conic, arc)
            if isinstance(ef, EllipseFit):
                ellipses[m] = ef

    left_c, right_c = _side_classes(pitch)
    cues = _Cues(
        left_pts=np.concatenate([classes[m] for m in left_c if m in classes] or [np.zeros((0, 2))]),
        right_pts=np.concatenate([classes[m] for m in right_c if m in classes] or [np.zeros((0, 2))]),
    )

    # --- line-conic points
    for kpi, (conic, line, side) in LINE_CONIC_SOURCES.items():
        k = int(kpi)
        e = ellipses.get(conic)
        lp = classes.get(line)
        found = _line_conic_roots(e, lp)
        if found is None or e is None or lp is None:
            continue
        full, roots = found
        if isinstance(roots, str):
            warnings.append(f"kp {k}: {line.value} x {conic.value}: {roots}")
            continue
        votes = _root_order_votes(roots.points, line, classes[conic], conic, ll, ann_h or hom_ll, cues, pitch)
        choices = {v for _, v in votes}
        if len(choices) > 1:
            warnings.append(f"kp {k}: root cues disagree ({votes}), point dropped")
            continue
        top = choices.pop() if choices else _heuristic_top(roots.points)
        want = top if side < 0 else 1 - top
        x0 = roots.points[want]
        # two-step: refit the line on its points nearest the chosen root, re-intersect, keep the nearest root
        near = _line_fit_near(lp, x0, full)
        r2 = intersect_conic_line(e.conic, near.line)
        crossing = float(roots.crossing[want])
        if not isinstance(r2, str):
            j = int(np.argmin(np.linalg.norm(r2.points - x0, axis=1)))
            if np.linalg.norm(r2.points[j] - x0) < 0.25 * roots.separation:
                x0, crossing = r2.points[j], float(r2.crossing[j])
        sigma = math.sqrt(e.rms**2 + near.rms**2 + CLICK_SIGMA_PX**2) / max(crossing, 0.05)
        q = _quality(sigma)
        if not votes:
            q *= 0.7
        kp[k], quality[k], sources[k] = x0, q, SOURCE_LINE_CONIC
        sigma_a[k] = sigma

    # --- tangent points
    for kpi, (conic, ref) in TANGENT_SOURCES.items():
        k = int(kpi)
        e = ellipses.get(conic)
        if e is None or int(ref) not in ll:
            continue
        p_ext = ll[int(ref)].point
        tp = tangent_points(e.conic, p_ext)
        if isinstance(tp, str):
            warnings.append(f"kp {k}: tangent from kp {int(ref)}: {tp}")
            continue
        pick = _pick_tangent(k, conic, ref, tp, p_ext, e, classes, ll, pitch)
        if pick is None:
            warnings.append(f"kp {k}: tangent side undetermined")
            continue
        x0 = tp[pick]
        sigma_a[k] = math.sqrt(e.rms**2 + CLICK_SIGMA_PX**2) + ll[int(ref)].std
        kp[k], quality[k], sources[k] = x0, _quality(sigma_a[k]), SOURCE_TANGENT

    # --- analytic conic points against the annotation (or line-line) homography, within both uncertainties
    if conic_check and ann_h is not None:
        conic_idx = [i for i in CONIC_DERIVED_INDICES if sources[i] in (SOURCE_LINE_CONIC, SOURCE_TANGENT)]
        if conic_idx:
            pred, _ = apply(ann_h.h, world[conic_idx, :2])
            std = ann_h.std(world[conic_idx, :2])
            _check_conic_points(
                kp, quality, sources, sigma_a, conic_idx, pred, std, consistency_sigmas, "annotation", fuse_conics,
                warnings,
            )  # fmt: skip
    elif conic_check and hom_ll is not None:
        inl = [k for k, ok in zip(ll_ground, hom_ll.inliers, strict=True) if ok]
        conic_idx = [i for i in CONIC_DERIVED_INDICES if sources[i] in (SOURCE_LINE_CONIC, SOURCE_TANGENT)]
        if conic_idx:
            src_w, dst_i = world[inl, :2], np.array([ll[k].point for k in inl])
            pred, _ = apply(hom_ll.h, world[conic_idx, :2])
            std = prediction_std(hom_ll.h, src_w, dst_i, world[conic_idx, :2])
            _check_conic_points(
                kp,
                quality,
                sources,
                sigma_a,
                conic_idx,
                pred,
                std,
                consistency_sigmas,
                "line-line",
                False,
                warnings,
            )

    # --- homography fill
    hom: FloatArray | None = None
    if fill and trust_labels:
        hom = _fill(
            kp,
            quality,
            sources,
            world,
            pitch,
            (w, h),
            warnings,
            conic_check,
            classes=classes,
            sigma_a=sigma_a,
            consistency_sigmas=consistency_sigmas,
            pre=ann_h,
            fits=fits,
        )

    if hom is None and fill and trust_labels and drop_outlier_class and rejected_h:
        retry = _without_outlier_class(
            annotation, classes, raw_names, rejected_h[0], pitch,
            retry_kwargs,
        )
        if retry is not None and retry.n_keypoints > int(np.sum(_in_margin(kp, w, h, margin))):
            retry.warnings[:0] = warnings
            return retry

    raw = kp.copy()
    # --- margin filter
    out = ~_in_margin(kp, w, h, margin)
    kp[out] = np.nan
    quality[out] = np.nan
    for oi in np.flatnonzero(out):
        sources[int(oi)] = None

    _dedupe(kp, quality, sources, world, warnings)

    # --- line targets
    lines = np.full((NUM_LINES, 2, 2), np.nan)
    for li, m in enumerate(LINE_MODEL_CLASSES):
        lp = classes.get(m)
        if lp is None or len(lp) < 2:
            continue
        lf = _fit_line(lp)
        if lf is None or lf.extent < 2.0:
            warnings.append(f"{m.value}: degenerate line target dropped")
            continue
        lines[li] = segment_extremities(lf, lp)

    return Derived(
        image_wh=(w, h),
        keypoints=kp,
        sources=sources,
        quality=np.clip(quality, 0.0, 1.0),
        lines=lines,
        line_points={m: p for m, p in classes.items() if not m.is_conic},
        conic_points={m: p for m, p in classes.items() if m.is_conic},
        remapped=remapped,
        warnings=warnings,
        unknown_classes=unknown,
        conics=ellipses,
        homography=hom,
        reflection=reflection,
        raw_keypoints=raw,
    )


def _fuse(
    kp: FloatArray, quality: FloatArray, sigma_a: FloatArray, i: int, p_h: FloatArray, s_h: float
) -> None:
    """Replace analytic point ``i`` (std ``sigma_a[i]``) by its inverse-variance mean with ``p_h`` (std ``s_h``)."""
    wa, wh = 1.0 / max(float(sigma_a[i]), 1e-6) ** 2, 1.0 / max(s_h, 1e-6) ** 2
    kp[i] = (wa * kp[i] + wh * np.asarray(p_h)) / (wa + wh)
    sigma_a[i] = 1.0 / math.sqrt(wa + wh)
    quality[i] = _quality(float(sigma_a[i]))


def _in_margin(kp: FloatArray, w: int, h: int, margin: float) -> np.ndarray:
    """(57,) bool: finite and within the image +- ``margin`` px."""
    with np.errstate(invalid="ignore"):
        inside = (
            (kp[:, 0] >= -margin)
            & (kp[:, 0] <= w - 1 + margin)
            & (kp[:, 1] >= -margin)
            & (kp[:, 1] <= h - 1 + margin)
        )
    return inside & np.isfinite(kp).all(axis=1)


def _pick_tangent(
    k: int,
    conic: Marking,
    ref: Keypoint,
    tp: FloatArray,
    p_ext: FloatArray,
    e: EllipseFit,
    classes: Mapping[Marking, FloatArray],
    ll: Mapping[int, _LL],
    pitch: Pitch,
) -> int | None:
    """Choose the tangent point geometrically; None when the geometry does not decide."""
    if conic is not Marking.CIRCLE_CENTRAL:
        # the drawn arc lies on one side of the 16 m line; the other tangent point is inside the penalty area
        main_line = next(
            m
            for m in LINE_LINE_SOURCES[ref]
            if m in (Marking.BIG_RECT_LEFT_MAIN, Marking.BIG_RECT_RIGHT_MAIN)
        )
        f = ll[int(ref)].fits[list(LINE_LINE_SOURCES[ref]).index(main_line)]
        arc_side = float(np.median(signed_distance(f.line, classes[conic])))
        sd = signed_distance(f.line, tp)
        if abs(arc_side) < 1e-6:
            return None
        same = np.sign(sd) == np.sign(arc_side)
        if same.sum() != 1:
            return None
        return int(np.flatnonzero(same)[0])
    # centre circle: the external point is on the middle line; world +x lies where cross(d_top->bottom, .) < 0
    top_ref = pitch.keypoints[ref, 1] < 0
    d = (e.centre - p_ext) if top_ref else (p_ext - e.centre)
    cr = d[0] * (tp[:, 1] - p_ext[1]) - d[1] * (tp[:, 0] - p_ext[0])
    want_right = Keypoint(k).name.endswith("R")
    if np.sign(cr[0]) == np.sign(cr[1]):
        return None
    return int(np.argmin(cr)) if want_right else int(np.argmax(cr))


def _fill(
    kp: FloatArray,
    quality: FloatArray,
    sources: list[str | None],
    world: FloatArray,
    pitch: Pitch,
    image_wh: tuple[int, int],
    warnings: list[str],
    conic_check: bool = True,
    fill_line_line: bool = True,
    classes: Mapping[Marking, FloatArray] | None = None,
    sigma_a: FloatArray | None = None,
    consistency_sigmas: float = 3.0,
    pre: AnnotationHomography | None = None,
    fits: _FitCache | None = None,
) -> FloatArray | None:
    """Project the missing ground points through a trusted homography of the derived ground points."""
    if fits is None:
        fits = _FitCache()
    ground_all = [i for i in range(NUM_KEYPOINTS) if Plane.GROUND in pitch.keypoint_planes[i]]
    if sigma_a is None:
        sigma_a = np.full(NUM_KEYPOINTS, np.inf)
    w, h = image_wh
    # inputs: line-line points up to one image size outside the image (far ones are unstable), conic points
    # only near the image (beyond it they are extrapolations of a partial arc)
    wide = (-w, -h, 2.0 * w, 2.0 * h)
    near = (-0.25 * w, -0.25 * h, 1.25 * w, 1.25 * h)
    have = [
        i
        for i in ground_all
        if np.all(np.isfinite(kp[i])) and _in_box(kp[i], wide if sources[i] == SOURCE_LINE_LINE else near)
    ]
    # the analytic conic points are checked against the fill, never fitted by it, unless the line-line points
    # alone cannot seed a homography (the arcs then constrain the refinement as curves)
    have_ll = [i for i in have if sources[i] == SOURCE_LINE_LINE]
    if len(have_ll) >= 4:
        have = have_ll
    if pre is not None:
        # the annotation homography was fitted and checked already: use it as it is
        if have_ll:
            ref = world[have_ll, :2]
        else:  # the pitch point seen at the image centre
            ref, _ = apply(np.linalg.inv(pre.h), np.array([[w / 2, h / 2]]))
        return _project_fill(kp, quality, sources, world, ground_all, pre.h, pre.std, ref, fill_line_line)
    if len(have) < 4:
        return None
    hom = fits.trusted(world[have, :2], kp[have])
    if hom is None:
        warnings.append("homography fill: no homography could be fitted")
        return None
    n_inl = int(hom.inliers.sum())
    inl_ll = hom.inliers & np.array([sources[i] == SOURCE_LINE_LINE for i in have])
    src_in, dst_in = world[have, :2][inl_ll], kp[have][inl_ll]
    src_all_in, dst_all_in = world[have, :2][hom.inliers], kp[have][hom.inliers]
    fatal = [
        r for r in hom.reasons if "reflected" in r or "determine" in r or "ratio" in r or "collinear" in r
    ]
    reasons: list[str] = list(fatal)
    chosen_h = hom.h
    std_fn: Callable[[FloatArray], FloatArray] | None = None
    if not fatal and n_inl >= 4:
        # refine on the points and every annotated ground line and arc: far better determined than the points
        lines_obs, conics_obs = _annotation_evidence(classes or {}, pitch)
        ah = fits.annotation(hom.h, src_in, dst_in, lines_obs, conics_obs)
        n_classes = len(lines_obs) + len(conics_obs)
        ok_ah = (
            ah is not None
            and ah.point_mean < MAX_FILL_RESIDUAL_PX
            and ah.curve_mean < MAX_FILL_RESIDUAL_PX
            and bool(np.all(orientation_signs(ah.h, src_all_in) > 0))
            and (n_inl >= 5 or n_classes >= 4)
        )
        if ok_ah and ah is not None:
            chosen_h, std_fn = ah.h, ah.std
        elif hom.trusted and (ah is None or n_classes < 2 or ah.curve_mean < MAX_FILL_RESIDUAL_PX):
            # the points alone, unless the annotated lines and arcs contradict them
            h_pts = hom.h

            def std_fn(q: FloatArray) -> FloatArray:
                return prediction_std(h_pts, src_all_in, dst_all_in, q)

        else:
            reasons = list(hom.reasons)
            if ah is not None:
                reasons.append(
                    f"refined on the annotation: points {ah.point_mean:.1f} px, lines/arcs {ah.curve_mean:.1f} px off"
                )
    if std_fn is None:
        warnings.append(f"homography fill skipped (untrusted: {'; '.join(reasons or hom.reasons)})")
        return None
    hom.h = chosen_h
    hom.trusted, hom.reasons = True, []
    # analytic conic points that the homography of everything rejects are dropped (the fill replaces them)
    if conic_check:
        conic_idx = [i for i in have if sources[i] in (SOURCE_LINE_CONIC, SOURCE_TANGENT)]
        if conic_idx:
            pred, _ = apply(chosen_h, world[conic_idx, :2])
            std = std_fn(world[conic_idx, :2])
            _check_conic_points(
                kp, quality, sources, sigma_a, conic_idx, pred, std, consistency_sigmas, "annotation", False, warnings
            )  # fmt: skip
    return _project_fill(
        kp, quality, sources, world, ground_all, chosen_h, std_fn, src_all_in, fill_line_line
    )


def _project_fill(
    kp: FloatArray,
    quality: FloatArray,
    sources: list[str | None],
    world: FloatArray,
    ground_all: list[int],
    chosen_h: FloatArray,
    std_fn: Callable[[FloatArray], FloatArray],
    src_all_in: FloatArray,
    fill_line_line: bool,
) -> FloatArray:
    """Fill the missing ground points that the homography predicts precisely enough."""
    _, w_in = apply(chosen_h, src_all_in)
    w_min = float(np.min(np.abs(w_in)))
    todo = [i for i in ground_all if (fill_line_line or i > 29) and not np.all(np.isfinite(kp[i]))]
    if not todo:
        return chosen_h
    proj, wv = apply(chosen_h, world[todo, :2])
    stds = std_fn(world[todo, :2])
    for i, p, wi, sd in zip(todo, proj, wv, stds, strict=True):
        if not (wi * np.sign(w_in[0]) > 0.2 * w_min) or not np.all(np.isfinite(p)):
            continue  # behind the camera or near the horizon
        if not sd <= MAX_FILL_STD_PX:
            continue  # too uncertain (far from everything annotated)
        kp[i] = p
        quality[i] = 0.9 * _quality(math.hypot(float(sd), CLICK_SIGMA_PX))
        sources[i] = SOURCE_HOMOGRAPHY
    return chosen_h


def _line_seeded_homography(
    ll: Mapping[int, _LL],
    ll_ground: list[int],
    classes: Mapping[Marking, FloatArray],
    pitch: Pitch,
    warnings: list[str],
    rejected: list[AnnotationHomography] | None = None,
) -> AnnotationHomography | None:
    """An annotation homography seeded by a point + line DLT, accepted only if it fits everything annotated
    (a fitted one that fails the checks is appended to ``rejected``)."""
    lines_obs, conics_obs = _annotation_evidence(classes, pitch)
    img_lines = []
    for _, pts in lines_obs:
        f = _fit_line(pts)
        img_lines.append(f.line if f is not None else np.full(3, np.nan))
    keep = [i for i, ln in enumerate(img_lines) if np.all(np.isfinite(ln))]
    src = pitch.keypoints[ll_ground, :2]
    dst = np.array([ll[k].point for k in ll_ground]).reshape(-1, 2)
    n_constraints = 2 * len(src) + 2 * len(keep) + sum(min(len(p), 5) for _, p in conics_obs)
    if 2 * len(src) + 2 * len(keep) < 8 or n_constraints < 12:
        return None
    seed = dlt_points_lines(
        src, dst, np.array([lines_obs[i][0] for i in keep]), np.array([img_lines[i] for i in keep])
    )
    if seed is None or seed[1] < 1e-4:
        return None
    ah = fit_annotation_homography(seed[0], src, dst, lines_obs, conics_obs)
    if ah is None:
        return None
    # orientation and sanity at every annotated ground point, back-projected onto the pitch
    pts = np.concatenate([p for _, p in lines_obs] + [p for _, p in conics_obs])
    try:
        back, _ = apply(np.linalg.inv(ah.h), pts)
    except np.linalg.LinAlgError:
        return None
    ok = (
        (len(src) == 0 or ah.point_mean < MAX_FILL_RESIDUAL_PX)
        and ah.curve_mean < MAX_FILL_RESIDUAL_PX
        and bool(np.all(np.isfinite(back)))
        and bool(np.all(orientation_signs(ah.h, back) > 0))
        and bool(np.all((np.abs(back[:, 0]) < 80.0) & (np.abs(back[:, 1]) < 60.0)))
    )
    if not ok:
        if rejected is not None:
            rejected.append(ah)
        warnings.append(
            f"line-seeded homography rejected (points {ah.point_mean:.1f} px, lines/arcs {ah.curve_mean:.1f} px)"
        )
        return None
    return ah


def _class_residuals(
    hom: FloatArray, classes: Mapping[Marking, FloatArray], pitch: Pitch
) -> dict[Marking, float]:
    """Median residual (px) of each annotated ground class (line points, arc Sampson distances) under ``hom``."""
    out: dict[Marking, float] = {}
    for m, pts in classes.items():
        one = {m: pts}
        lines_obs, conics_obs = _annotation_evidence(one, pitch)
        if lines_obs or conics_obs:
            r = annotation_residuals(hom, lines_obs, conics_obs)
            out[m] = float(np.median(r)) if len(r) else math.nan
    return out


def _without_outlier_class(
    annotation: Mapping,
    classes: Mapping[Marking, FloatArray],
    raw_names: Mapping[int, str],
    rejected: AnnotationHomography,
    pitch: Pitch,
    kwargs: dict[str, Any],
) -> Derived | None:
    """The image derived again without the one class the robust homography of everything disowns most, or None.

    Tried only when that class is more than ``OUTLIER_CLASS_PX`` (median) off the robust fit of everything and
    the others still give at least ``MIN_CLASSES_AFTER_DROP`` ground classes; accepted only when the derivation
    without the class finds a homography that passes every gate and the class is more than ``OUTLIER_CLASS_PX``
    off that one too: a genuinely inconsistent class, not a marginal fit.
    """
    res = _class_residuals(rejected.h, classes, pitch)
    res = {m: r for m, r in res.items() if math.isfinite(r)}
    if len(res) < MIN_CLASSES_AFTER_DROP + 1:
        return None
    worst = max(res, key=lambda m: res[m])
    if not res[worst] > OUTLIER_CLASS_PX:
        return None  # even the robust fit of everything does not disown it: no outlier class to find
    name = raw_names.get(id(classes[worst]))
    found = _derived_without(annotation, name, worst, classes, pitch, kwargs)
    if found is None:
        return None
    sub, off = found
    if not off > OUTLIER_CLASS_PX:
        return None
    sub.warnings.insert(
        0,
        f"{name}: inconsistent with the rest of the annotation (median {off:.1f} px off the homography of the "
        "other classes): image derived without it",
    )
    return sub


def _derived_without(
    annotation: Mapping,
    name: str | None,
    marking: Marking,
    classes: Mapping[Marking, FloatArray],
    pitch: Pitch,
    kwargs: dict[str, Any],
) -> tuple[Derived, float] | None:
    """The image derived again without class ``name`` (no further retries) and how far (median px) that class
    lies off the homography of the rest; None when the name is unknown or the rest has no trusted homography."""
    if name is None or name not in annotation:
        return None
    sub = derive({k: v for k, v in annotation.items() if k != name}, **kwargs, drop_outlier_class=False)
    if sub.homography is None:
        return None
    off = _class_residuals(sub.homography, {marking: classes[marking]}, pitch).get(marking, math.nan)
    return sub, off


def _without_mislabelled_class(
    annotation: Mapping,
    classes: Mapping[Marking, FloatArray],
    raw_names: Mapping[int, str],
    pitch: Pitch,
    kwargs: dict[str, Any],
) -> Derived | None:
    """For a label set with mixed orientations: the image derived without the one straight class whose removal
    leaves a consistent set (no reflection, no repair) with a homography that passes every gate and that the class
    itself misses by more than ``OUTLIER_CLASS_PX``; None when no class or more than one class qualifies (then the
    geometry cannot tell which label is wrong and the image stays rejected)."""
    found: list[Derived] = []
    straight = [m for m in classes if not m.is_conic and not m.is_goal]
    if len(straight) < MIN_CLASSES_AFTER_DROP + 1:
        return None
    for m in straight:
        name = raw_names.get(id(classes[m]))
        got = _derived_without(annotation, name, m, classes, pitch, kwargs)
        if got is None or got[0].reflection is not None:
            continue
        sub, off = got
        if off > OUTLIER_CLASS_PX:
            sub.warnings.insert(
                0,
                f"{name}: mislabelled, inconsistent with the rest of the annotation (median {off:.1f} px off the "
                "homography of the other classes): left out",
            )
            found.append(sub)
    return found[0] if len(found) == 1 else None


def _annotation_evidence(
    classes: Mapping[Marking, FloatArray], pitch: Pitch
) -> tuple[list[tuple[FloatArray, FloatArray]], list[tuple[FloatArray, FloatArray]]]:
    """(world line, image points) of the annotated ground straight classes and (world conic, points) of the arcs."""
    lines: list[tuple[FloatArray, FloatArray]] = []
    conics: list[tuple[FloatArray, FloatArray]] = []
    for m, pts in classes.items():
        if m.is_conic:
            if len(pts) >= 3:
                c = pitch.circles[m]
                conics.append((circle_conic(np.array(c.centre), c.radius), pts))
        elif pitch.marking_plane(m) is Plane.GROUND and len(pts) >= 2:
            a, b = pitch.segments[m]
            lines.append((line_through(a[:2], b[:2]), pts))
    return lines, conics


def _dedupe(
    kp: FloatArray, quality: FloatArray, sources: list[str | None], world: FloatArray, warnings: list[str]
) -> None:
    """Never two keypoints on one pixel unless the pitch model says they coincide: drop the weaker one."""
    idx = np.flatnonzero(np.isfinite(kp[:, 0]))
    if len(idx) < 2:
        return
    d = np.linalg.norm(kp[idx, None, :] - kp[None, idx, :], axis=-1)
    dw = np.linalg.norm(world[idx, None, :] - world[None, idx, :], axis=-1)
    close = (d < MIN_PIXEL_SEPARATION) & (dw > 1e-6)
    np.fill_diagonal(close, False)
    for a, b in zip(*np.nonzero(np.triu(close)), strict=True):
        i, j = int(idx[a]), int(idx[b])
        if not (np.isfinite(kp[i, 0]) and np.isfinite(kp[j, 0])):
            continue
        drop = (
            i
            if (quality[i] if np.isfinite(quality[i]) else 0) < (quality[j] if np.isfinite(quality[j]) else 0)
            else j
        )
        keep = j if drop == i else i
        warnings.append(f"kp {drop} on the same pixel as kp {keep}, dropped")
        kp[drop] = np.nan
        quality[drop] = np.nan
        sources[drop] = None
