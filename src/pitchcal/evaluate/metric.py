"""The SoccerNet camera metric of one frame: point-to-polyline distances, class counts, the mirror choice.

See :mod:`pitchcal.evaluate` for the rules. Everything is vectorised per frame: one projection per camera, the
distances of all GT points of all classes (original and mirrored labels) to all segments of their polylines in one
pass, all thresholds at once.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from pitchcal.camera import Camera
from pitchcal.evaluate.ground_truth import CLASS_INDEX, CLASS_ORDER, GroundTruth, scale_annotation
from pitchcal.evaluate.thresholds import DEFAULT_THRESHOLDS, threshold_key
from pitchcal.pitch import MIRROR, Marking
from pitchcal.polylines import PackedPolylines, project_polylines_packed

FloatArray = np.ndarray  # float64 unless stated; shapes are given in docstrings
IntArray = npt.NDArray[np.int64]

_MIRROR_INDEX = np.array([CLASS_INDEX[MIRROR[name]] for name in CLASS_ORDER], dtype=np.int64)
_FP_POINTS = np.array([9 if "Circle" in name else 2 for name in CLASS_ORDER], dtype=np.int64)
"""Points an FP class adds to the per-class confusion (the official code: 2 for lines, 9 for circles)."""
_MARKING_TO_CLASS = np.array([CLASS_INDEX[m.value] for m in Marking], dtype=np.int64)
"""Class index of each marking, by the marking's position in ``Marking`` (the sampled pitch's order)."""
_MARKING_TO_CLASS_LIST: list[int] = _MARKING_TO_CLASS.tolist()
_MIRROR_LIST: list[int] = _MIRROR_INDEX.tolist()
_FP_POINTS_LIST: list[int] = _FP_POINTS.tolist()


@dataclass
class FrameScore:
    """The metric of one frame at every threshold (index ``i`` of each array is ``thresholds[i]``).

    Attributes:
        thresholds: (T,) px. accuracy: (T,) float32, of the kept labelling. tp, fp, fn: (T,) int64 class counts.
        precision, recall: (T,) float32, NaN where undefined (TP + FP = 0, resp. TP + FN = 0).
        mirrored: (T,) bool, the mirrored labels were kept (ties keep them, as the official code).
        class_points: (len(CLASS_ORDER), T, 3) int64 per-class point confusion ``[TP, FP, FN]`` of the kept
            labelling, classes named as in that labelling (for the official per-class tables).
        gt_classes: (G,) GT class indices; max_distance: (G, 2) float64 px, the largest distance of the class's
            GT points to the predicted polyline of that class under the original / mirrored labels (inf where
            the class is not predicted).
        visible: the classes the camera sees (``project_polylines``), by name.
    """

    thresholds: FloatArray
    accuracy: npt.NDArray[np.float32]
    tp: IntArray
    fp: IntArray
    fn: IntArray
    precision: npt.NDArray[np.float32]
    recall: npt.NDArray[np.float32]
    mirrored: npt.NDArray[np.bool_]
    class_points: IntArray
    gt_classes: IntArray
    max_distance: FloatArray
    visible: tuple[str, ...]

    @property
    def empty(self) -> bool:
        """Nothing annotated and nothing seen: the official accuracy is a Python ``0.`` (not float32) then."""
        return bool(self.tp[0] + self.fp[0] + self.fn[0] == 0)

    def to_record(self) -> dict[str, Any]:
        """The per-image JSON values: ``acc@t``, ``precision@t``, ``recall@t`` (float64 ratios of the class
        counts, as ``nbjw_per_image.jsonl`` writes them; the means use the float32 values) and the counts."""
        out: dict[str, Any] = {}
        for i, t in enumerate(self.thresholds):
            k = threshold_key(float(t))
            total = int(self.tp[i] + self.fp[i] + self.fn[i])
            out[f"acc@{k}"] = int(self.tp[i]) / total if total else 0.0
        for i, t in enumerate(self.thresholds):
            k = threshold_key(float(t))
            tp, fp, fn = int(self.tp[i]), int(self.fp[i]), int(self.fn[i])
            out[f"precision@{k}"] = tp / (tp + fp) if tp + fp else None
            out[f"recall@{k}"] = tp / (tp + fn) if tp + fn else None
            out[f"tp@{k}"], out[f"fp@{k}"], out[f"fn@{k}"] = int(self.tp[i]), int(self.fp[i]), int(self.fn[i])
        return out


def point_polyline_distances(points: FloatArray, poly: PackedPolylines, which: IntArray) -> FloatArray:
    """Distance of each point to one polyline of a packed set (the official ``distance_to_polyline``).

    Per segment [a, b]: the perpendicular distance if the foot's parameter lies strictly inside (0 < k < 1),
    else the nearer endpoint (which is ``a`` for k <= 0 and ``b`` for k >= 1); the minimum over segments. This
    is the distance to the nearest point of the segment, computed here with the clamped foot parameter. A
    1-point polyline, or a zero-length segment, gives the point distance.

    Args:
        points: (Q, 2) px. poly: the packed polylines. which: (Q,) index of the polyline of each point.

    Returns:
        (Q,) float64 px.
    """
    if len(points) == 0:
        return np.zeros(0)
    pts, offsets = poly.points, poly.offsets
    # segment j starts at vertex j; the last vertex of a polyline is a zero-length segment (used only by
    # 1-point polylines)
    seg = np.empty((len(pts), 5))
    seg[:, :2] = pts
    seg[:-1, 2:4] = pts[1:] - pts[:-1]
    seg[offsets[1:] - 1, 2:4] = 0.0
    len2 = seg[:, 2] * seg[:, 2] + seg[:, 3] * seg[:, 3]
    with np.errstate(divide="ignore"):
        seg[:, 4] = np.where(len2 > 0, 1.0 / len2, 0.0)
    n_seg = np.maximum(np.diff(offsets) - 1, 1)
    reps = n_seg[which]
    ends = np.cumsum(reps)
    starts = ends - reps
    g = seg[np.arange(int(ends[-1])) - np.repeat(starts - offsets[which], reps)]  # (P, 5), one row per pair
    p = np.repeat(points, reps, axis=0)
    apx = p[:, 0] - g[:, 0]
    apy = p[:, 1] - g[:, 1]
    t = (apx * g[:, 2] + apy * g[:, 3]) * g[:, 4]
    np.clip(t, 0.0, 1.0, out=t)
    ex = apx - t * g[:, 2]
    ey = apy - t * g[:, 3]
    return np.sqrt(np.minimum.reduceat(ex * ex + ey * ey, starts))


def evaluate_polylines(
    poly: PackedPolylines, gt: GroundTruth, thresholds: Sequence[float] = DEFAULT_THRESHOLDS
) -> FrameScore:
    """Score predicted metric polylines against a GT annotation at every threshold (official rules).

    The distances (the bulk of the work) are one vectorised pass; the per-class bookkeeping, a few dozen
    numbers, is plain Python, which is faster than numpy on arrays this small.

    Args:
        poly: the prediction's polylines (:func:`pitchcal.polylines.project_polylines_packed`).
        gt: the pixel GT (:func:`scale_annotation`; every class has at least one point).
        thresholds: (T,) px; a GT point is good when strictly closer than ``t``.
    """
    th = [float(t) for t in np.asarray(thresholds, dtype=np.float64).reshape(-1)]
    pred_cls = [_MARKING_TO_CLASS_LIST[k] for k in poly.marking_index.tolist()]
    pred_of = {c: k for k, c in enumerate(pred_cls)}
    g_cls = gt.classes.tolist()
    n_g = len(g_cls)
    g_size = np.diff(gt.offsets).tolist()
    labels = (g_cls, [_MIRROR_LIST[c] for c in g_cls])  # class names under the original / mirrored labels
    pk = [[pred_of.get(c, -1) for c in names] for names in labels]  # polyline of each GT class, or -1
    th_arr = np.array(th)
    max_d, below = _labelling_distances(poly, gt, pk, th_arr)
    res = [_labelling_counts(pk[lab], max_d[lab], th, len(pred_cls)) for lab in (0, 1)]
    kept = [0 if res[0][i][3] > res[1][i][3] else 1 for i in range(len(th))]  # mirrored unless strictly worse
    rows = [res[lab][i] for i, lab in enumerate(kept)]
    return FrameScore(
        thresholds=th_arr,
        accuracy=np.array([r[3] for r in rows], dtype=np.float32),
        tp=np.array([r[0] for r in rows], dtype=np.int64),
        fp=np.array([r[1] for r in rows], dtype=np.int64),
        fn=np.array([r[2] for r in rows], dtype=np.int64),
        precision=np.array([r[4] for r in rows], dtype=np.float32),
        recall=np.array([r[5] for r in rows], dtype=np.float32),
        mirrored=np.array(kept, dtype=bool),
        class_points=_class_points(kept, labels, pk, below, g_size, pred_cls),
        gt_classes=gt.classes,
        max_distance=np.array(max_d, dtype=np.float64).reshape(2, n_g).T,
        visible=tuple(m.value for m in poly.markings),
    )


def _labelling_distances(
    poly: PackedPolylines, gt: GroundTruth, pk: list[list[int]], th_arr: FloatArray
) -> tuple[list[list[float]], list[list[list[int]]]]:
    """The distances of all GT points of predicted classes, both labellings, in one pass.

    Args:
        poly: the predicted polylines. gt: the pixel GT (G classes). pk: (2, G) the polyline of each GT class
            under the original / mirrored labels, -1 when not predicted. th_arr: (T,) px.

    Returns:
        ``(max_d, below)``: (2, G) the largest distance (px, inf where not predicted) of each class's points and
        (2, G, T) how many of its points are closer than each threshold.
    """
    n_g = len(pk[0])
    if not n_g:
        return [[], []], [[], []]
    which = np.array(pk)[:, np.repeat(np.arange(n_g), np.diff(gt.offsets))]  # (2, N)
    use = which >= 0
    dist = np.full(which.shape, np.inf)
    dist[use] = point_polyline_distances(gt.points[np.nonzero(use)[1]], poly, which[use])
    starts = gt.offsets[:-1]
    max_d = np.maximum.reduceat(dist, starts, axis=1).tolist()  # (2, G)
    below = np.add.reduceat(dist[:, :, None] < th_arr, starts, axis=1).tolist()  # (2, G, T) points < t
    return max_d, below


def _labelling_counts(
    pkl: list[int], mdl: list[float], th: list[float], n_pred: int
) -> list[tuple[int, int, int, Any, Any, Any]]:
    """Class counts of one labelling at each threshold: ``(tp, fp, fn, accuracy, precision, recall)``.

    TP = predicted and every GT point < t; every other predicted class is an FP; FN = the GT classes not predicted.
    The ratios are float32 (0 for an empty frame's accuracy, NaN for an undefined precision / recall).
    """
    f32 = np.float32
    zero = f32(0.0)
    out: list[tuple[int, int, int, Any, Any, Any]] = []
    n_fn = sum(1 for k in pkl if k < 0)
    for t in th:
        tp = sum(1 for k, d in zip(pkl, mdl, strict=True) if k >= 0 and d < t)
        fp = n_pred - tp
        total, pos, rel = f32(tp + fp + n_fn), f32(tp + fp), f32(tp + n_fn)
        acc = f32(tp) / total if total > 0 else zero
        prec = f32(tp) / pos if pos > 0 else f32(np.nan)
        rec = f32(tp) / rel if rel > 0 else f32(np.nan)
        out.append((tp, fp, n_fn, acc, prec, rec))
    return out


def _class_points(
    kept: list[int],
    labels: tuple[list[int], list[int]],
    pk: list[list[int]],
    below: list[list[list[int]]],
    g_size: list[int],
    pred_cls: list[int],
) -> IntArray:
    """(len(CLASS_ORDER), T, 3) per-class point confusion ``[TP, FP, FN]`` of the kept labelling per threshold."""
    cp = np.zeros((len(CLASS_ORDER), len(kept), 3), dtype=np.int64)
    for i, lab in enumerate(kept):
        names, pkl, bl = labels[lab], pk[lab], below[lab]
        for j in range(len(names)):
            if pkl[j] >= 0:
                cp[names[j], i, 0] = bl[j][i]
                cp[names[j], i, 1] = g_size[j] - bl[j][i]
            else:
                cp[names[j], i, 2] = g_size[j]
        in_gt = set(names)
        for c in pred_cls:
            if c not in in_gt:
                cp[c, i, 1] = _FP_POINTS_LIST[c]
    return cp


def evaluate_camera(
    camera: Camera,
    gt: GroundTruth | Mapping[str, Any],
    image_wh: tuple[int, int] = (960, 540),
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
) -> FrameScore:
    """Score one camera against one GT annotation (pixels, or the normalised SoccerNet dict).

    The camera is taken as given, in pixels of ``image_wh`` (the official code does not rescale it).
    """
    if not isinstance(gt, GroundTruth):
        gt = scale_annotation(gt, image_wh)
    return evaluate_polylines(project_polylines_packed(camera, image_wh), gt, thresholds)
