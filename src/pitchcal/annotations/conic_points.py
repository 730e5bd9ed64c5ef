"""Stage 6: the analytic conic points (line-conic intersections and tangent points from known external points),
each root chosen geometrically, and their check (and fusion) against a trusted homography."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from pitchcal.annotations._fits import CLICK_SIGMA_PX, line_fit, quality_from_std
from pitchcal.annotations.conics import line_conic_roots
from pitchcal.annotations.corners import LineLinePoint
from pitchcal.annotations.labels import side_classes
from pitchcal.annotations.result import SOURCE_LINE_CONIC, SOURCE_TANGENT, KeypointState
from pitchcal.geometry.conics import EllipseFit, intersect_conic_line, tangent_points
from pitchcal.geometry.homography import HomographyFit, apply
from pitchcal.geometry.homography_refine import AnnotationHomography
from pitchcal.geometry.lines import LineFit, signed_distance
from pitchcal.pitch import (
    LINE_CONIC_SOURCES,
    LINE_LINE_SOURCES,
    TANGENT_SOURCES,
    Keypoint,
    Marking,
    Pitch,
    Plane,
)

FloatArray = np.ndarray


def _line_fit_near(points: FloatArray, near: FloatArray, full: LineFit) -> LineFit:
    """Refit a line on its annotated points nearest ``near`` (two-step scheme), keeping the full fit if degenerate."""
    if len(points) <= 2:
        return full
    d = np.linalg.norm(points - near, axis=1)
    f = line_fit(points[np.argsort(d)[:2]])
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
    ll: Mapping[int, LineLinePoint],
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
        arc_sign = +1.0 if centre_x < 0 else -1.0  # the drawn arc lies at world +x (left) / -x (right)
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


def _pick_tangent(
    k: int,
    conic: Marking,
    ref: Keypoint,
    tp: FloatArray,
    p_ext: FloatArray,
    e: EllipseFit,
    classes: Mapping[Marking, FloatArray],
    ll: Mapping[int, LineLinePoint],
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


def _cues(classes: Mapping[Marking, FloatArray], pitch: Pitch) -> _Cues:
    left_c, right_c = side_classes(pitch)
    return _Cues(
        left_pts=np.concatenate([classes[m] for m in left_c if m in classes] or [np.zeros((0, 2))]),
        right_pts=np.concatenate([classes[m] for m in right_c if m in classes] or [np.zeros((0, 2))]),
    )


def add_line_conic_points(
    state: KeypointState,
    classes: Mapping[Marking, FloatArray],
    ellipses: Mapping[Marking, EllipseFit],
    ll: Mapping[int, LineLinePoint],
    hom: HomographyFit | AnnotationHomography | None,
    pitch: Pitch,
    warnings: list[str],
) -> None:
    """Set every line-conic keypoint whose line and conic are fitted: the root the geometric cues choose (the
    image heuristic only when no cue votes, at 0.7 times the quality; cues that disagree drop the point), then
    re-intersected with the line refitted on its points nearest that root (the two-step scheme)."""
    cues = _cues(classes, pitch)
    for kpi, (conic, line, side) in LINE_CONIC_SOURCES.items():
        k = int(kpi)
        e = ellipses.get(conic)
        lp = classes.get(line)
        found = line_conic_roots(e, lp)
        if found is None or e is None or lp is None:
            continue
        full, roots = found
        if isinstance(roots, str):
            warnings.append(f"kp {k}: {line.value} x {conic.value}: {roots}")
            continue
        votes = _root_order_votes(roots.points, line, classes[conic], conic, ll, hom, cues, pitch)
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
        q = quality_from_std(sigma)
        if not votes:
            q *= 0.7
        state.set(k, x0, q, SOURCE_LINE_CONIC)
        state.sigma[k] = sigma


def add_tangent_points(
    state: KeypointState,
    classes: Mapping[Marking, FloatArray],
    ellipses: Mapping[Marking, EllipseFit],
    ll: Mapping[int, LineLinePoint],
    pitch: Pitch,
    warnings: list[str],
) -> None:
    """Set every tangent keypoint whose conic and external line-line point are known and whose side the geometry
    decides (:func:`_pick_tangent`)."""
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
        state.sigma[k] = math.sqrt(e.rms**2 + CLICK_SIGMA_PX**2) + ll[int(ref)].std
        state.set(k, x0, quality_from_std(state.sigma[k]), SOURCE_TANGENT)


# ------------------------------------------------------------------------------------------- checks
def check_conic_points(
    state: KeypointState,
    candidates: Iterable[int],
    h: FloatArray,
    std_fn: Callable[[FloatArray], FloatArray],
    pitch: Pitch,
    n_sigmas: float,
    label: str,
    fuse_points: bool,
    warnings: list[str],
) -> None:
    """Drop each analytic conic point among ``candidates`` farther from the prediction of homography ``h`` (pitch
    m -> px, prediction std ``std_fn``: (N, 2) pitch m -> (N,) px) than ``n_sigmas`` of both uncertainties
    (+1 px); with ``fuse_points``, move the others to the inverse-variance mean of the two."""
    indices = [i for i in candidates if state.sources[i] in (SOURCE_LINE_CONIC, SOURCE_TANGENT)]
    if not indices:
        return
    pred, _ = apply(h, pitch.keypoints[indices, :2])
    pred_std = std_fn(pitch.keypoints[indices, :2])
    for ci, p_h, s_h in zip(indices, pred, pred_std, strict=True):
        dist = float(np.linalg.norm(p_h - state.kp[ci]))
        tol = n_sigmas * math.sqrt(s_h**2 + state.sigma[ci] ** 2) + 1.0
        if not dist <= tol:
            warnings.append(
                f"kp {ci}: {state.sources[ci]} point {dist:.1f} px off the {label} homography "
                f"(tolerance {tol:.1f} px), dropped"
            )
            state.drop(ci)
        elif fuse_points:
            state.sigma[ci] = fuse(state, ci, float(state.sigma[ci]), p_h, float(s_h))


def fuse(state: KeypointState, i: int, sigma_i: float, p_h: FloatArray, s_h: float) -> float:
    """Replace point ``i`` (std ``sigma_i`` px) by its inverse-variance mean with ``p_h`` (2,) px (std ``s_h``); its
    quality follows the fused std, which is returned."""
    wa, wh = 1.0 / max(sigma_i, 1e-6) ** 2, 1.0 / max(s_h, 1e-6) ** 2
    state.kp[i] = (wa * state.kp[i] + wh * np.asarray(p_h)) / (wa + wh)
    sigma = 1.0 / math.sqrt(wa + wh)
    state.quality[i] = quality_from_std(sigma)
    return sigma
