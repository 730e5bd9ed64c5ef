"""The SoccerNet Camera Calibration metric, numerically identical to the official evaluator, and the keypoint metric.

Camera metric (``../shared/docs/soccernet-metric.md``; the official ``evalai_camera.py`` / ``evaluate_camera.py``):
the ground truth (GT) is scaled by ``(W−1, H−1)`` with empty classes dropped; the predicted camera is projected
once with the metric's sampling and clipping (:func:`pitchcal.polylines.project_polylines_packed`); a class is
a true positive (TP) at threshold ``t`` when every GT point of it is strictly closer than ``t`` px to its
predicted polyline, a false positive (FP) when predicted but absent from the GT or too far, a false negative
(FN) when annotated but not predicted; accuracy = TP / (TP + FP + FN) in float32; the 180°-mirrored labels are
evaluated too and kept unless the original is strictly better; frames without a prediction are left out of the
mean and only lower the completeness; Score = completeness x Acc@5 (float32, as the official code computes it).

Everything is vectorised per frame: one projection per camera, the distances of all GT points of all classes
(original and mirrored labels) to all segments of their polylines in one pass, all thresholds at once.

Keypoint metric (the paper's): mean / median L2 in pixels over the keypoints present in both the truth and the
prediction (confidence >= threshold), and detection precision / recall with misses and false points counted
separately.
"""

from __future__ import annotations

import json
import logging
import math
import os
import zipfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from pitchcal.camera import Camera, CameraFormatError
from pitchcal.pitch import MIRROR, NUM_KEYPOINTS, Marking
from pitchcal.polylines import PackedPolylines, project_polylines_batch, project_polylines_packed

log = logging.getLogger(__name__)

FloatArray = np.ndarray  # float64 unless stated; shapes are given in docstrings
IntArray = npt.NDArray[np.int64]

DEFAULT_THRESHOLDS: tuple[float, ...] = (5.0, 10.0, 20.0)
SCORE_THRESHOLD = 5.0
"""The challenge Score is completeness x Acc@5; 5 px is therefore always evaluated."""

BATCH_FRAMES = 16
"""Frames whose cameras are projected together (amortises numpy's per-call cost; the results are the same)."""

CLASS_ORDER: tuple[str, ...] = tuple(MIRROR)
"""Every class name the metric knows: the 26 pitch classes and 'Goal unknown' / 'Line unknown' (always FN)."""
_CLASS_INDEX = {name: i for i, name in enumerate(CLASS_ORDER)}
_MIRROR_INDEX = np.array([_CLASS_INDEX[MIRROR[name]] for name in CLASS_ORDER], dtype=np.int64)
_FP_POINTS = np.array([9 if "Circle" in name else 2 for name in CLASS_ORDER], dtype=np.int64)
"""Points an FP class adds to the per-class confusion (the official code: 2 for lines, 9 for circles)."""
_LABELLINGS = np.stack([np.arange(len(CLASS_ORDER)), _MIRROR_INDEX])
"""(2, C): each class under the original labels (itself) and under the mirrored labels."""
_MARKING_TO_CLASS = np.array([_CLASS_INDEX[m.value] for m in Marking], dtype=np.int64)
"""Class index of each marking, by the marking's position in ``Marking`` (the sampled pitch's order)."""
_MARKING_TO_CLASS_LIST: list[int] = _MARKING_TO_CLASS.tolist()
_MIRROR_LIST: list[int] = _MIRROR_INDEX.tolist()
_FP_POINTS_LIST: list[int] = _FP_POINTS.tolist()


class GroundTruthError(ValueError):
    """A GT annotation that cannot be scored: not a ``{class: [{"x", "y"}, ...]}`` object, or unknown classes."""


def threshold_key(t: float) -> str:
    """``5.0 -> "5"``, ``2.5 -> "2.5"``: the suffix of the ``acc@t`` keys.

    >>> threshold_key(5.0), threshold_key(2.5)
    ('5', '2.5')
    """
    return str(int(t)) if float(t).is_integer() else repr(float(t))


# ----------------------------------------------------------------------------------------- ground truth
@dataclass(frozen=True)
class GroundTruth:
    """A GT annotation in pixels, classes by :data:`CLASS_ORDER` index.

    Attributes:
        classes: (G,) int64 indices into :data:`CLASS_ORDER`, in file order.
        points: (N, 2) float64 pixels of all classes, grouped by class.
        offsets: (G + 1,) int64; class ``g`` owns ``points[offsets[g]:offsets[g + 1]]``.
    """

    classes: IntArray
    points: FloatArray
    offsets: IntArray

    @property
    def names(self) -> list[str]:
        return [CLASS_ORDER[c] for c in self.classes]

    def as_dict(self) -> dict[str, FloatArray]:
        return {
            CLASS_ORDER[c]: self.points[self.offsets[g] : self.offsets[g + 1]]
            for g, c in enumerate(self.classes)
        }


def scale_annotation(annotation: Any, image_wh: tuple[int, int] = (960, 540)) -> GroundTruth:
    """The official ``scale_points``: normalised ``(x, y)`` -> pixels ``(x·(W−1), y·(H−1))``, empty classes dropped.

    Args:
        annotation: the parsed ``<id>.json``: ``{class name: [{"x": float, "y": float}, ...]}``.
        image_wh: (W, H) of the evaluation.

    Raises:
        GroundTruthError: not an object of lists of points, a non-finite coordinate, or a class name the metric
            does not know (the official code would crash on it in ``mirror_labels``).
    """
    if not isinstance(annotation, Mapping):
        raise GroundTruthError(f"annotation must be a JSON object, got {type(annotation).__name__}")
    unknown = [k for k in annotation if k not in _CLASS_INDEX]
    if unknown:
        raise GroundTruthError(f"unknown class(es): {', '.join(repr(k) for k in unknown)}")
    classes: list[int] = []
    sizes: list[int] = []
    xs: list[Any] = []
    ys: list[Any] = []
    for name, pts in annotation.items():
        if not isinstance(pts, list):
            raise GroundTruthError(f"class {name!r}: expected a list of points, got {type(pts).__name__}")
        if not pts:
            continue  # the official scale_points drops empty classes
        try:
            xs.extend([p["x"] for p in pts])
            ys.extend([p["y"] for p in pts])
        except (TypeError, KeyError, IndexError):
            bad = next((p for p in pts if not (isinstance(p, Mapping) and "x" in p and "y" in p)), pts)
            raise GroundTruthError(
                f"class {name!r}: a point is not an {{'x', 'y'}} object: {bad!r}"
            ) from None
        classes.append(_CLASS_INDEX[name])
        sizes.append(len(pts))
    if not {type(v) for v in xs} | {type(v) for v in ys} <= {float, int}:
        bad = next(v for v in xs + ys if type(v) not in (float, int))
        raise GroundTruthError(f"non-numeric coordinate {bad!r}")
    w, h = image_wh
    points = np.empty((len(xs), 2))
    try:
        points[:, 0] = xs
        points[:, 1] = ys
    except OverflowError:
        raise GroundTruthError("coordinate out of range") from None
    points *= (w - 1, h - 1)  # x·(W−1), y·(H−1): the same IEEE products as the official Python floats
    if not np.isfinite(points).all():
        raise GroundTruthError("non-finite coordinate")
    offsets = np.zeros(len(sizes) + 1, dtype=np.int64)
    np.cumsum(sizes, out=offsets[1:])
    return GroundTruth(np.array(classes, dtype=np.int64), points, offsets)


# ----------------------------------------------------------------------------------------- per frame
@dataclass
class FrameResult:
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
) -> FrameResult:
    """Score predicted metric polylines against a GT annotation at every threshold (official rules).

    The distances (the bulk of the work) are one vectorised pass; the per-class bookkeeping, a few dozen
    numbers, is plain Python, which is faster than numpy on arrays this small.

    Args:
        poly: the prediction's polylines (:func:`pitchcal.polylines.project_polylines_packed`).
        gt: the pixel GT (:func:`scale_annotation`; every class has at least one point).
        thresholds: (T,) px; a GT point is good when strictly closer than ``t``.
    """
    th = [float(t) for t in np.asarray(thresholds, dtype=np.float64).reshape(-1)]
    n_t, n_cls = len(th), len(CLASS_ORDER)
    pred_cls = [_MARKING_TO_CLASS_LIST[k] for k in poly.marking_index.tolist()]
    n_pred = len(pred_cls)
    pred_of = {c: k for k, c in enumerate(pred_cls)}
    g_cls = gt.classes.tolist()
    n_g = len(g_cls)
    g_size = np.diff(gt.offsets).tolist()
    labels = (g_cls, [_MIRROR_LIST[c] for c in g_cls])  # class names under the original / mirrored labels
    pk = [[pred_of.get(c, -1) for c in names] for names in labels]  # polyline of each GT class, or -1
    # the distances of all GT points of predicted classes, both labellings, in one pass
    th_arr = np.array(th)
    if n_g:
        which = np.array(pk)[:, np.repeat(np.arange(n_g), g_size)]  # (2, N)
        use = which >= 0
        dist = np.full(which.shape, np.inf)
        dist[use] = point_polyline_distances(gt.points[np.nonzero(use)[1]], poly, which[use])
        starts = gt.offsets[:-1]
        max_d = np.maximum.reduceat(dist, starts, axis=1).tolist()  # (2, G)
        below = np.add.reduceat(dist[:, :, None] < th_arr, starts, axis=1).tolist()  # (2, G, T) points < t
    else:
        max_d, below = [[], []], [[], []]
    # class counts: TP = predicted and every GT point < t; every other predicted class is an FP; FN = the rest
    f32 = np.float32
    zero = f32(0.0)
    res: list[list[tuple[int, int, int, Any, Any, Any]]] = [[], []]
    for lab in (0, 1):
        pkl, mdl = pk[lab], max_d[lab]
        n_fn = sum(1 for k in pkl if k < 0)
        for t in th:
            tp = sum(1 for k, d in zip(pkl, mdl, strict=True) if k >= 0 and d < t)
            fp = n_pred - tp
            total, pos, rel = f32(tp + fp + n_fn), f32(tp + fp), f32(tp + n_fn)
            acc = f32(tp) / total if total > 0 else zero
            prec = f32(tp) / pos if pos > 0 else f32(np.nan)
            rec = f32(tp) / rel if rel > 0 else f32(np.nan)
            res[lab].append((tp, fp, n_fn, acc, prec, rec))
    kept = [0 if res[0][i][3] > res[1][i][3] else 1 for i in range(n_t)]  # mirrored unless strictly worse
    # per-class point confusion [TP, FP, FN] of the kept labelling at each threshold
    cp = np.zeros((n_cls, n_t, 3), dtype=np.int64)
    for i, lab in enumerate(kept):
        names, pkl, bl = labels[lab], pk[lab], below[lab]
        for j in range(n_g):
            if pkl[j] >= 0:
                cp[names[j], i, 0] = bl[j][i]
                cp[names[j], i, 1] = g_size[j] - bl[j][i]
            else:
                cp[names[j], i, 2] = g_size[j]
        in_gt = set(names)
        for c in pred_cls:
            if c not in in_gt:
                cp[c, i, 1] = _FP_POINTS_LIST[c]
    rows = [res[lab][i] for i, lab in enumerate(kept)]
    return FrameResult(
        thresholds=th_arr,
        accuracy=np.array([r[3] for r in rows], dtype=np.float32),
        tp=np.array([r[0] for r in rows], dtype=np.int64),
        fp=np.array([r[1] for r in rows], dtype=np.int64),
        fn=np.array([r[2] for r in rows], dtype=np.int64),
        precision=np.array([r[4] for r in rows], dtype=np.float32),
        recall=np.array([r[5] for r in rows], dtype=np.float32),
        mirrored=np.array(kept, dtype=bool),
        class_points=cp,
        gt_classes=gt.classes,
        max_distance=np.array(max_d, dtype=np.float64).reshape(2, n_g).T,
        visible=tuple(m.value for m in poly.markings),
    )


def evaluate_camera(
    camera: Camera,
    gt: GroundTruth | Mapping[str, Any],
    image_wh: tuple[int, int] = (960, 540),
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
) -> FrameResult:
    """Score one camera against one GT annotation (pixels, or the normalised SoccerNet dict).

    The camera is taken as given, in pixels of ``image_wh`` (the official code does not rescale it).
    """
    if not isinstance(gt, GroundTruth):
        gt = scale_annotation(gt, image_wh)
    return evaluate_polylines(project_polylines_packed(camera, image_wh), gt, thresholds)


# ----------------------------------------------------------------------------------------- records
@dataclass
class FrameRecord:
    """The outcome for one GT frame: a result, a missing prediction, or an error with its reason.

    ``gt_error`` marks a GT that could not be read (the frame is skipped: not counted in ``frames``); a
    prediction error counts as a missing prediction.
    """

    id: str
    result: FrameResult | None = None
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


# ----------------------------------------------------------------------------------------- aggregation
@dataclass
class Summary:
    """Data-set figures, as the official evaluator computes them (float32 means), plus the error list."""

    thresholds: tuple[float, ...]
    frames: int
    predicted: int
    completeness: float
    accuracy: dict[float, float | None]
    precision: dict[float, float | None]
    recall: dict[float, float | None]
    score: float | None
    per_class: dict[str, dict[str, float | None]]
    errors: list[dict[str, str]]
    warnings: list[dict[str, str]]
    image_wh: tuple[int, int] = (960, 540)

    def to_dict(self) -> dict[str, Any]:
        """The ``--json`` document: frames, predicted, completeness, acc@t, precision@t, recall@t, score, ..."""
        out: dict[str, Any] = {
            "frames": self.frames,
            "predicted": self.predicted,
            "completeness": self.completeness,
        }
        for t in self.thresholds:
            out[f"acc@{threshold_key(t)}"] = self.accuracy[t]
        for t in self.thresholds:
            out[f"precision@{threshold_key(t)}"] = self.precision[t]
        for t in self.thresholds:
            out[f"recall@{threshold_key(t)}"] = self.recall[t]
        out["score"] = self.score
        out["per_class"] = self.per_class
        out["errors"] = self.errors
        out["warnings"] = self.warnings
        out["thresholds"] = list(self.thresholds)
        out["image_wh"] = list(self.image_wh)
        return out


def _f32_mean(values: list[Any]) -> float | None:
    """``np.mean`` of the official per-frame list (float32 values; a Python ``0.`` for empty frames)."""
    if not values:
        return None
    if all(isinstance(v, np.float32) for v in values):
        return float(np.mean(np.array(values, dtype=np.float32)))
    return float(np.mean(np.array([float(v) for v in values], dtype=np.float64)))


def aggregate(
    records: Iterable[FrameRecord],
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
    image_wh: tuple[int, int] = (960, 540),
) -> Summary:
    """Combine per-frame records (in GT order) into the official data-set figures.

    ``frames`` counts readable GT frames; missing or unreadable predictions lower the completeness and are left
    out of the means; ``score = completeness x Acc@5`` in float32 (NumPy's promotion of a Python float and a
    float32). Per-class accuracy / precision / recall come from the summed per-class point confusions.
    """
    th = tuple(float(t) for t in thresholds)
    n_t = len(th)
    accs: list[list[Any]] = [[] for _ in th]
    precs: list[list[Any]] = [[] for _ in th]
    recs: list[list[Any]] = [[] for _ in th]
    class_sum = np.zeros((len(CLASS_ORDER), n_t, 3), dtype=np.float64)
    class_seen = np.zeros(len(CLASS_ORDER), dtype=bool)
    frames = predicted = 0
    errors: list[dict[str, str]] = []
    warnings: list[dict[str, str]] = []
    for rec in records:
        if rec.error is not None:
            errors.append({"id": rec.id, "error": rec.error})
        warnings.extend({"id": rec.id, "warning": w} for w in rec.warnings)
        if rec.gt_error:
            continue
        frames += 1
        res = rec.result
        if res is None:
            continue
        if tuple(float(t) for t in res.thresholds) != th:
            raise ValueError(
                f"frame {rec.id} was evaluated at {res.thresholds.tolist()}, expected {list(th)}"
            )
        predicted += 1
        for i in range(n_t):
            accs[i].append(0.0 if res.empty else res.accuracy[i])
            if not np.isnan(res.precision[i]):
                precs[i].append(res.precision[i])
            if not np.isnan(res.recall[i]):
                recs[i].append(res.recall[i])
        class_sum += res.class_points
        class_seen |= res.class_points.sum(axis=(1, 2)) > 0
    completeness = predicted / frames if frames else 0.0
    accuracy = {t: _f32_mean(accs[i]) for i, t in enumerate(th)}
    precision = {t: _f32_mean(precs[i]) for i, t in enumerate(th)}
    recall = {t: _f32_mean(recs[i]) for i, t in enumerate(th)}
    score: float | None = None
    if SCORE_THRESHOLD in accuracy and accuracy[SCORE_THRESHOLD] is not None:
        score = float(np.float32(completeness) * np.float32(accuracy[SCORE_THRESHOLD]))
    per_class: dict[str, dict[str, float | None]] = {}
    for c in np.flatnonzero(class_seen):
        entry: dict[str, float | None] = {}
        for i, t in enumerate(th):
            tp, fp, fn = class_sum[c, i]
            k = threshold_key(t)
            entry[f"acc@{k}"] = tp / (tp + fp + fn) if tp + fp + fn > 0 else None
            entry[f"precision@{k}"] = tp / (tp + fp) if tp + fp > 0 else None
            entry[f"recall@{k}"] = tp / (tp + fn) if tp + fn > 0 else None
        per_class[CLASS_ORDER[c]] = entry
    return Summary(
        th, frames, predicted, completeness, accuracy, precision, recall, score, per_class, errors, warnings,
        image_wh,
    )  # fmt: skip


# ----------------------------------------------------------------------------------------- file discovery
class DiscoveryError(ValueError):
    """The GT or prediction location cannot be used (absent, empty, or ambiguous split folders)."""


NOT_FRAMES = ("per_match_info.json", "summary.json", "sequence.json")
"""JSON files that are never frames: SoccerNet metadata (which the official local script wrongly counts as a
frame) and the summaries pitchcal writes next to its cameras and sequences."""


def _is_gt_name(name: str) -> bool:
    return name.endswith(".json") and not name.startswith(("camera_", ".")) and name not in NOT_FRAMES


def _is_pred_name(name: str) -> bool:
    return name.startswith("camera_") and name.endswith(".json")


@dataclass(frozen=True)
class Source:
    """JSON files at one level of a folder or a zip archive (``prefix`` is ``""`` or ``"<split>/"``)."""

    path: Path
    is_zip: bool
    prefix: str = ""
    texts: Mapping[str, bytes] | None = field(default=None, compare=False, repr=False)
    """In-memory camera JSONs by name (a ``cameras.jsonl`` of ``pitchcal video``), read instead of files."""

    def read(self, name: str) -> bytes:
        if self.texts is not None:
            return self.texts[name]
        if self.is_zip:
            return _zip_handle(self.path).read(self.prefix + name)
        with open(
            os.path.join(self.path, self.prefix, name), "rb"
        ) as f:  # no Path objects: this is per frame
            return f.read()

    def describe(self) -> str:
        if self.texts is not None:
            return str(self.path)
        return f"{self.path}{'::' if self.is_zip else '/'}{self.prefix}"


_ZIPS: dict[tuple[int, Path], zipfile.ZipFile] = {}


def _zip_handle(path: Path) -> zipfile.ZipFile:
    """One open archive per process (a handle inherited over fork would share its file offset)."""
    key = (os.getpid(), path)
    zf = _ZIPS.get(key)
    if zf is None:
        zf = _ZIPS[key] = zipfile.ZipFile(path)
    return zf


def _levels(path: Path) -> tuple[bool, dict[str, list[str]]]:
    """File names at the top level (key ``""``) and in each first-level subfolder (key ``"<name>/"``)."""
    if not path.exists():
        raise DiscoveryError(f"{path} does not exist")
    levels: dict[str, list[str]] = {}
    if path.is_file():
        if not zipfile.is_zipfile(path):
            raise DiscoveryError(f"{path} is neither a folder nor a zip archive")
        with zipfile.ZipFile(path) as zf:
            for entry in zf.namelist():
                if entry.endswith("/") or entry.startswith("__MACOSX/"):
                    continue  # directory entries (`zip -r`) are not frames
                parts = entry.split("/")
                if len(parts) == 1:
                    levels.setdefault("", []).append(parts[0])
                elif len(parts) == 2:
                    levels.setdefault(parts[0] + "/", []).append(parts[1])
        return True, levels
    with os.scandir(path) as it:
        for e in it:
            if e.is_file():
                levels.setdefault("", []).append(e.name)
            elif e.is_dir() and not e.name.startswith("."):
                with os.scandir(e.path) as sub:
                    names = [s.name for s in sub if s.is_file()]
                if names:
                    levels[e.name + "/"] = names
    return False, levels


def find_ground_truth(path: str | Path) -> tuple[Source, list[str]]:
    """The GT frames: ``<id>.json`` at the top level of a folder or zip, else in its one split subfolder.

    Returns:
        ``(source, ids)`` with ids sorted; file ``<id>.json`` of ``source``.

    Raises:
        DiscoveryError: nothing found, or several split subfolders hold annotations (subfolders are never mixed).
    """
    p = Path(path)
    is_zip, levels = _levels(p)
    top = sorted(n for n in levels.get("", []) if _is_gt_name(n))
    if top:
        return Source(p, is_zip, ""), [n[: -len(".json")] for n in top]
    subs = {k: sorted(n for n in v if _is_gt_name(n)) for k, v in levels.items() if k}
    subs = {k: v for k, v in subs.items() if v}
    if not subs:
        if any(_is_pred_name(n) for n in levels.get("", [])):
            raise DiscoveryError(
                f"{p} holds camera_<id>.json predictions, not <id>.json annotations: are --gt and --pred swapped?"
            )
        raise DiscoveryError(f"no <id>.json annotation files in {p} or in a split folder of it")
    if len(subs) > 1:
        raise DiscoveryError(
            f"several split folders of {p} hold annotations ({', '.join(k.rstrip('/') for k in sorted(subs))}): "
            "point --gt at one of them"
        )
    ((prefix, names),) = subs.items()
    return Source(p, is_zip, prefix), [n[: -len(".json")] for n in names]


def find_predictions(
    path: str | Path, split: str | None = None, gt_ids: Sequence[str] | None = None
) -> tuple[Source, dict[str, str]]:
    """The predicted cameras: ``camera_<id>.json``, flat or under one split folder, in a folder or a zip; or
    the per-frame cameras of a ``cameras.jsonl`` (``pitchcal video``).

    Args:
        path: folder, zip or ``.jsonl``. split: the GT's split folder name, preferred when several subfolders
            hold cameras. gt_ids: the GT ids, to match a JSONL's frame indices (id ``000012`` = frame 12).

    Returns:
        ``(source, {id: file name})``.

    Raises:
        DiscoveryError: the path does not exist or is ambiguous (several split folders, none named ``split``).
    """
    p = Path(path)
    if p.suffix.lower() == ".jsonl" and p.is_file():
        return cameras_jsonl_predictions(p, gt_ids)
    is_zip, levels = _levels(p)
    top = [n for n in levels.get("", []) if _is_pred_name(n)]
    if top:
        return Source(p, is_zip, ""), {n[len("camera_") : -len(".json")]: n for n in top}
    subs = {k: [n for n in v if _is_pred_name(n)] for k, v in levels.items() if k}
    subs = {k: v for k, v in subs.items() if v}
    if not subs:
        return Source(p, is_zip, ""), {}
    if len(subs) > 1:
        want = f"{split}/" if split else None
        if want not in subs:
            raise DiscoveryError(
                f"several split folders of {p} hold cameras ({', '.join(k.rstrip('/') for k in sorted(subs))}): "
                "point --pred at one of them"
            )
        subs = {want: subs[want]}
    ((prefix, names),) = subs.items()
    return Source(p, is_zip, prefix), {n[len("camera_") : -len(".json")]: n for n in names}


def cameras_jsonl_predictions(
    path: Path, gt_ids: Sequence[str] | None = None
) -> tuple[Source, dict[str, str]]:
    """A ``cameras.jsonl`` (one record per frame: ``index`` and ``camera`` or null) as predictions.

    Frame ``index`` predicts the GT id that is that number (``12``, ``00012``, ``000012``); without ``gt_ids``
    the ids are the indices. Frames without a camera are missing. Cameras are taken as given (in the video's
    pixels: evaluate with ``--width/--height`` of the video).

    Raises:
        DiscoveryError: unreadable, or no line is a frame record.
    """
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise DiscoveryError(f"cannot read {path}: {e}") from None
    texts: dict[str, bytes] = {}
    frames = 0
    for line in lines:
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            index = int(rec["index"])
        except (ValueError, TypeError, KeyError):
            continue  # a line cut by an interruption
        frames += 1
        cam = rec.get("camera")
        if cam is not None:
            texts[f"frame_{index}"] = json.dumps(cam).encode()
    if not frames:
        raise DiscoveryError(
            f"{path} holds no frame records (expected the cameras.jsonl of `pitchcal video`)"
        )
    if gt_ids is None:
        preds = {name[len("frame_") :]: name for name in texts}
    else:
        preds = {g: f"frame_{int(g)}" for g in gt_ids if g.isdigit() and f"frame_{int(g)}" in texts}
    return Source(path, False, "", texts), preds


def evaluate_sources(
    gt: Source,
    gt_id: str,
    pred: Source | None,
    pred_name: str | None,
    image_wh: tuple[int, int] = (960, 540),
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
) -> FrameRecord:
    """Read and score one frame; never raises (unreadable files become reasoned records)."""
    return evaluate_sources_batch(gt, [(gt_id, pred_name)], pred, image_wh, thresholds)[0]


def evaluate_sources_batch(
    gt: Source,
    frames: Sequence[tuple[str, str | None]],
    pred: Source | None,
    image_wh: tuple[int, int] = (960, 540),
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
) -> list[FrameRecord]:
    """Read and score ``(GT id, prediction file name or None)`` frames, in order; never raises."""
    out: list[FrameRecord | None] = []
    batch: list[tuple[str, bytes | str, bytes | str | None]] = []
    slots: list[int] = []
    for gt_id, pred_name in frames:
        try:
            gt_text = gt.read(f"{gt_id}.json")
        except (OSError, KeyError, zipfile.BadZipFile) as e:
            out.append(FrameRecord(gt_id, error=f"ground truth: cannot read ({e})", gt_error=True))
            continue
        pred_text: bytes | None = None
        if pred is not None and pred_name is not None:
            try:
                pred_text = pred.read(pred_name)
            except (OSError, KeyError, zipfile.BadZipFile) as e:
                out.append(FrameRecord(gt_id, error=f"prediction: cannot read ({e})"))
                continue
        slots.append(len(out))
        out.append(None)
        batch.append((gt_id, gt_text, pred_text))
    for k, rec in zip(slots, evaluate_json_batch(batch, image_wh, thresholds), strict=True):
        out[k] = rec
    return [r for r in out if r is not None]


def evaluate_folder(
    gt_path: str | Path,
    pred_path: str | Path,
    image_wh: tuple[int, int] = (960, 540),
    thresholds: Sequence[float] = DEFAULT_THRESHOLDS,
) -> tuple[Summary, list[FrameRecord]]:
    """In-process evaluation of a GT folder/zip against a prediction folder/zip (the CLI without workers)."""
    th = normalise_thresholds(thresholds)
    gt_src, ids = find_ground_truth(gt_path)
    pred_src, preds = find_predictions(pred_path, gt_src.prefix.rstrip("/") or None)
    records: list[FrameRecord] = []
    for k in range(0, len(ids), BATCH_FRAMES):
        chunk = [(i, preds.get(i)) for i in ids[k : k + BATCH_FRAMES]]
        records.extend(evaluate_sources_batch(gt_src, chunk, pred_src, image_wh, th))
    return aggregate(records, th, image_wh), records


def normalise_thresholds(thresholds: Iterable[float] | None) -> tuple[float, ...]:
    """Sorted unique positive thresholds, always including 5 px (the Score's).

    >>> normalise_thresholds([20, 10])
    (5.0, 10.0, 20.0)
    """
    ts = {float(t) for t in (thresholds or DEFAULT_THRESHOLDS)}
    bad = [t for t in ts if not (t > 0 and math.isfinite(t))]
    if bad:
        raise ValueError(f"thresholds must be positive pixels, got {sorted(bad)}")
    ts.add(SCORE_THRESHOLD)
    return tuple(sorted(ts))


# ----------------------------------------------------------------------------------------- keypoint metric
@dataclass
class KeypointMetrics:
    """The paper's keypoint metric over a set of images.

    Attributes:
        threshold: confidence at or above which a predicted keypoint counts as detected.
        images: images scored; missing_predictions: truth images with no prediction (all their points missed).
        true_points: keypoints present in the truth; predicted_points: detected keypoints.
        matched: present in both (the L2 sample); misses: in the truth, not detected; false_points: detected,
            absent from the truth.
        mean_l2_px, median_l2_px: over the matched points (None when there are none).
        precision = matched / predicted_points; recall = matched / true_points (None when undefined).
        per_keypoint: (57,) arrays ``matched``, ``misses``, ``false_points`` (int) and ``mean_l2_px`` (NaN if none).
    """

    threshold: float
    images: int
    missing_predictions: int
    true_points: int
    predicted_points: int
    matched: int
    misses: int
    false_points: int
    mean_l2_px: float | None
    median_l2_px: float | None
    precision: float | None
    recall: float | None
    per_keypoint: dict[str, np.ndarray]

    def to_dict(self) -> dict[str, Any]:
        d: dict[str, Any] = {
            k: getattr(self, k)
            for k in (
                "threshold", "images", "missing_predictions", "true_points", "predicted_points", "matched",
                "misses", "false_points", "mean_l2_px", "median_l2_px", "precision", "recall",
            )
        }  # fmt: skip
        d["per_keypoint"] = {
            k: [None if isinstance(x, float) and math.isnan(x) else x for x in v.tolist()]
            for k, v in self.per_keypoint.items()
        }
        return d


def keypoint_errors(
    truth: npt.ArrayLike, pred: npt.ArrayLike, confidence: npt.ArrayLike | None = None, threshold: float = 0.5
) -> tuple[FloatArray, npt.NDArray[np.bool_], npt.NDArray[np.bool_]]:
    """Per-keypoint comparison of one image.

    Args:
        truth: (57, 2) px, NaN = absent. pred: (57, 2) px, NaN = not predicted. confidence: (57,) or None (= 1).
        threshold: a predicted point is detected when its confidence is >= threshold and its position finite.

    Returns:
        ``(l2, present, detected)``: (57,) L2 px (NaN unless both present), (57,) truth present, (57,) detected.

    >>> t = np.full((57, 2), np.nan); t[0] = (10, 10); t[1] = (0, 0)
    >>> p = np.full((57, 2), np.nan); p[0] = (13, 14); p[2] = (5, 5)
    >>> l2, present, detected = keypoint_errors(t, p)
    >>> float(l2[0]), int(present.sum()), int(detected.sum())
    (5.0, 2, 2)
    """
    t = np.asarray(truth, dtype=np.float64)
    p = np.asarray(pred, dtype=np.float64)
    if t.shape != (NUM_KEYPOINTS, 2) or p.shape != (NUM_KEYPOINTS, 2):
        raise ValueError(f"expected truth and pred of shape (57, 2), got {t.shape} and {p.shape}")
    c = np.ones(NUM_KEYPOINTS) if confidence is None else np.asarray(confidence, dtype=np.float64)
    if c.shape != (NUM_KEYPOINTS,):
        raise ValueError(f"expected confidence of shape (57,), got {c.shape}")
    present = np.asarray(np.isfinite(t).all(axis=1), dtype=bool)
    with np.errstate(invalid="ignore"):
        detected = np.asarray(np.isfinite(p).all(axis=1) & (c >= threshold), dtype=bool)
    both = present & detected
    l2 = np.full(NUM_KEYPOINTS, np.nan)
    l2[both] = np.hypot(*(p[both] - t[both]).T)
    return l2, present, detected


def evaluate_keypoints(
    pairs: Iterable[tuple[npt.ArrayLike, npt.ArrayLike | None, npt.ArrayLike | None]], threshold: float = 0.5
) -> KeypointMetrics:
    """The keypoint metric over images given as ``(truth (57,2), pred (57,2) or None, confidence (57,) or None)``.

    A ``None`` prediction is an image the detector gave nothing for: all its true points are misses.
    """
    n_img = n_missing = 0
    matched = np.zeros(NUM_KEYPOINTS, dtype=np.int64)
    misses = np.zeros(NUM_KEYPOINTS, dtype=np.int64)
    false_pts = np.zeros(NUM_KEYPOINTS, dtype=np.int64)
    l2_sum = np.zeros(NUM_KEYPOINTS)
    all_l2: list[FloatArray] = []
    for truth, pred, conf in pairs:
        n_img += 1
        if pred is None:
            n_missing += 1
            pred = np.full((NUM_KEYPOINTS, 2), np.nan)
        l2, present, detected = keypoint_errors(truth, pred, conf, threshold)
        both = present & detected
        matched += both
        misses += present & ~detected
        false_pts += detected & ~present
        l2_sum[both] += l2[both]
        all_l2.append(l2[both])
    l2s = np.concatenate(all_l2) if all_l2 else np.zeros(0)
    m, mi, fa = int(matched.sum()), int(misses.sum()), int(false_pts.sum())
    with np.errstate(invalid="ignore", divide="ignore"):
        per_mean = np.where(matched > 0, l2_sum / matched, np.nan)
    return KeypointMetrics(
        threshold=float(threshold),
        images=n_img,
        missing_predictions=n_missing,
        true_points=m + mi,
        predicted_points=m + fa,
        matched=m,
        misses=mi,
        false_points=fa,
        mean_l2_px=float(l2s.mean()) if len(l2s) else None,
        median_l2_px=float(np.median(l2s)) if len(l2s) else None,
        precision=m / (m + fa) if m + fa else None,
        recall=m / (m + mi) if m + mi else None,
        per_keypoint={
            "matched": matched,
            "misses": misses,
            "false_points": false_pts,
            "mean_l2_px": per_mean,
        },
    )


def keypoints_from_record(record: Mapping[str, Any]) -> tuple[FloatArray, FloatArray | None]:
    """A keypoints JSONL record -> ``((57, 2) px with NaN for null, (57,) confidence or None)``.

    Raises:
        ValueError: no ``keypoints`` list of 57 entries, or a malformed entry / confidence list.
    """
    kps = record.get("keypoints")
    if not isinstance(kps, list) or len(kps) != NUM_KEYPOINTS:
        raise ValueError(f"'keypoints' must be a list of {NUM_KEYPOINTS} entries")
    out = np.full((NUM_KEYPOINTS, 2), np.nan)
    for i, kp in enumerate(kps):
        if kp is None:
            continue
        if not isinstance(kp, (list, tuple)) or len(kp) < 2:
            raise ValueError(f"keypoint {i}: expected [x, y] or null, got {kp!r}")
        try:
            out[i] = float(kp[0]), float(kp[1])
        except (TypeError, ValueError):
            raise ValueError(f"keypoint {i}: non-numeric {kp!r}") from None
    conf_raw = record.get("confidence")
    if conf_raw is None:
        return out, None
    if not isinstance(conf_raw, list) or len(conf_raw) != NUM_KEYPOINTS:
        raise ValueError(f"'confidence' must be a list of {NUM_KEYPOINTS} numbers")
    try:
        conf = np.array([np.nan if c is None else float(c) for c in conf_raw])
    except (TypeError, ValueError):
        raise ValueError("'confidence' holds a non-number") from None
    return out, conf
