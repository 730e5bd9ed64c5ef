"""IoU_part and IoU_whole of predicted field homographies, as the WorldCup 2014 (WC14) benchmark reports them.

Definitions (Jiang et al., "Optimizing Through Learned Errors for Accurate Sports Field Registration", WACV 2020,
and the published evaluation code the field's papers use), with ``G`` the true and ``P`` the predicted homography,
both ``template_H_image`` (image pixels -> the WC14 field template in yards):

- **IoU_part**: in the template plane, the IoU of the frame's area mapped by ``P`` and by ``G``, counted on the
  template's 115 x 74 raster of 1-yard cells (sample points at whole yards, x = 0..114, y = 0..73). A sample is in a
  frame's area when its image point (the inverse homography, dehomogenised as OpenCV's ``warpPerspective`` does)
  lies in ``(-1, W) x (-1, H)``: where a bilinear sample of the frame is non-zero, as the published code warps an
  all-white frame into the template and keeps every non-zero pixel.
- **IoU_whole**: the whole template mapped into the image by ``G`` and back by ``P`` (``P G⁻¹``), against the
  template; counted on a canvas 4 x the template's length and width around its centre (the published code's
  zoom-out of 4), 460 x 296 points spaced as the template's 115 x 74 samples. Where the mapped template leaves the
  canvas it counts as far as the canvas reaches, as in the published code.

Both are 1.0 for a perfect prediction. The template (``TEMPLATE_YD``): 114.83 x 74.37 yd (105 x 68 m), origin at
the far-left corner, x along the length, y across towards the main camera; SoccerNet metres (origin at the centre
mark) are ``x_m = 0.9144 X_yd - 52.5``, ``y_m = 0.9144 Y_yd - 34``. A camera's homography is its pinhole part
(lens distortion is left out: a homography cannot express it).
"""

from __future__ import annotations

import csv
import io
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pitchcal.camera import Camera

FloatArray = np.ndarray

YARD_M = 0.9144
"""Metres per yard."""
TEMPLATE_YD = (114.83, 74.37)
"""The WC14 template's length and width in yards (105 x 68 m)."""
FRAME_WH = (1280, 720)
"""The WC14 frames' size in pixels."""
PART_GRID = (115, 74)
"""IoU_part's template raster (cells of 1 yard), as the published code's ``template_w, template_h``."""
WHOLE_ZOOM_OUT = 4
"""IoU_whole's canvas is this many template lengths and widths, centred on the template."""

_CHUNK = 16
"""Frames mapped at once (IoU_whole maps 136,160 canvas points per frame)."""


def template_H_pitch() -> FloatArray:  # noqa: N802 - a_H_b names the frames
    """(3, 3) SoccerNet ground-plane metres (origin at the centre mark) -> WC14 template yards (corner origin)."""
    s = 1.0 / YARD_M
    return np.array([[s, 0.0, 52.5 * s], [0.0, s, 34.0 * s], [0.0, 0.0, 1.0]])


def template_H_image_from_camera(camera: Camera, image_wh: tuple[int, int] = FRAME_WH) -> FloatArray | None:  # noqa: N802
    """A camera's ground-plane homography as ``template_H_image`` in pixels of ``image_wh`` (the camera is first
    rescaled from the size its principal point implies, ``2·cx x 2·cy``); None when it is singular.

    >>> cam = Camera.from_pan_tilt_roll(0.0, 80.0, 0.0, [0.0, 60.0, -15.0], 1500.0, image_wh=(1280, 720))
    >>> h = template_H_image_from_camera(cam)
    >>> p = h @ np.array([640.0, 360.0, 1.0]); bool(abs(p[0] / p[2] - 57.415) < 0.01)
    True
    """
    cam = camera.rescaled(image_wh)
    img_h_pitch = cam.homography()
    if not np.all(np.isfinite(img_h_pitch)) or abs(np.linalg.det(img_h_pitch)) < 1e-12:
        return None
    return normalised(template_H_pitch() @ np.linalg.inv(img_h_pitch))


def normalised(h: FloatArray) -> FloatArray:
    """A homography scaled so that its last element is 1 (kept as it is when that element is about 0)."""
    h = np.asarray(h, dtype=np.float64)
    return h / h[2, 2] if abs(h[2, 2]) > 1e-12 else h


def part_axes() -> tuple[FloatArray, FloatArray]:
    """IoU_part's template sample axes in yards: x = 0..114 (115 values), y = 0..73 (74 values)."""
    return np.arange(PART_GRID[0], dtype=np.float64), np.arange(PART_GRID[1], dtype=np.float64)


def whole_axes() -> tuple[FloatArray, FloatArray]:
    """IoU_whole's canvas axes in template yards: 460 x values and 296 y values over 4 x the template, centred."""
    nx, ny = PART_GRID[0] * WHOLE_ZOOM_OUT, PART_GRID[1] * WHOLE_ZOOM_OUT
    length, width = TEMPLATE_YD
    xs = length / 2 + WHOLE_ZOOM_OUT * length * np.linspace(-0.5, 0.5, nx)
    ys = width / 2 + WHOLE_ZOOM_OUT * width * np.linspace(-0.5, 0.5, ny)
    return xs, ys


def _map_grid(h: FloatArray, xs: FloatArray, ys: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(B, 3, 3) homographies applied to the grid ``xs x ys`` -> x, y each (B, len(ys), len(xs)), dehomogenised
    as OpenCV does (w = 0 -> 0). The grid is separable, so each coordinate is an outer sum (no (B, M, 3) product).
    """

    def row(r: int) -> FloatArray:
        return (
            h[:, r, 0, None, None] * xs[None, None, :]
            + (h[:, r, 1, None] * ys[None, :] + h[:, r, 2, None])[..., None]
        )

    w = row(2)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_w = np.where(w != 0.0, 1.0 / w, 0.0)
    return row(0) * inv_w, row(1) * inv_w


def _iou(a: FloatArray, b: FloatArray) -> FloatArray:
    """(B, M) bool masks -> (B,) IoU (0 where the union is empty, as the published code)."""
    inter = np.count_nonzero(a & b, axis=1)
    union = np.count_nonzero(a | b, axis=1)
    return np.where(union > 0, inter / np.maximum(union, 1), 0.0)


def _in_frame(xy: tuple[FloatArray, FloatArray], image_wh: tuple[int, int]) -> FloatArray:
    """Where a bilinear sample of an all-ones frame is non-zero: x in (-1, W), y in (-1, H), flattened (B, M)."""
    (x, y), (w, h) = xy, image_wh
    inside = (x > -1.0) & (x < w) & (y > -1.0) & (y < h)
    return inside.reshape(len(inside), -1)


def _in_template(xy: tuple[FloatArray, FloatArray]) -> FloatArray:
    """Inside the template rectangle (edges included), flattened (B, M)."""
    x, y = xy
    inside = (x >= 0.0) & (x <= TEMPLATE_YD[0]) & (y >= 0.0) & (y <= TEMPLATE_YD[1])
    return inside.reshape(len(inside), -1)


def homography_ious(
    pred: FloatArray, truth: FloatArray, image_wh: tuple[int, int] = FRAME_WH
) -> tuple[FloatArray, FloatArray]:
    """IoU_part and IoU_whole of each predicted homography against its true one (module docstring).

    Args:
        pred: (N, 3, 3) or (3, 3) predicted ``template_H_image`` (image pixels of ``image_wh`` -> template yards).
        truth: the true ones, the same shape.
        image_wh: the frames' (W, H) in pixels.

    Returns:
        ``(iou_part, iou_whole)``, each (N,) float64 in [0, 1]; NaN for a pair with a non-finite or singular
        matrix.

    >>> h = np.array([[0.1, 0.0, 5.0], [0.0, 0.1, 30.0], [0.0, 0.0, 1.0]])
    >>> [float(v[0]) for v in homography_ious(h, h)]
    [1.0, 1.0]
    """
    p = np.asarray(pred, dtype=np.float64).reshape(-1, 3, 3)
    g = np.asarray(truth, dtype=np.float64).reshape(-1, 3, 3)
    if p.shape != g.shape:
        raise ValueError(f"pred and truth must have the same shape (N, 3, 3), got {p.shape} and {g.shape}")
    n = len(p)
    part = np.full(n, np.nan)
    whole = np.full(n, np.nan)
    ok = np.all(np.isfinite(p), axis=(1, 2)) & np.all(np.isfinite(g), axis=(1, 2))
    ok &= np.abs(np.linalg.det(np.where(ok[:, None, None], p, 1.0))) > 1e-300
    ok &= np.abs(np.linalg.det(np.where(ok[:, None, None], g, 1.0))) > 1e-300
    idx = np.flatnonzero(ok)
    pa, wa = part_axes(), whole_axes()
    target = _in_template(_map_grid(np.eye(3)[None], *wa))
    for k in range(0, len(idx), _CHUNK):
        sel = idx[k : k + _CHUNK]
        p_inv, g_inv = np.linalg.inv(p[sel]), np.linalg.inv(g[sel])
        part[sel] = _iou(
            _in_frame(_map_grid(p_inv, *pa), image_wh), _in_frame(_map_grid(g_inv, *pa), image_wh)
        )
        whole_mask = _in_template(_map_grid(g[sel] @ p_inv, *wa))  # y is in P G^-1 (T) iff G P^-1 y is in T
        whole[sel] = _iou(whole_mask, np.broadcast_to(target, whole_mask.shape))
    return part, whole


def _polygon_area(poly: FloatArray) -> float:
    """Unsigned shoelace area of a (K, 2) polygon."""
    if len(poly) < 3:
        return 0.0
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))


def _clip_to_box(poly: FloatArray, x1: float, y1: float) -> FloatArray:
    """Sutherland-Hodgman: a simple polygon (K, 2) clipped to the box [0, x1] x [0, y1] (the clip region is
    convex, so the area of the result is the intersection's)."""
    # each edge of the box as (axis, bound, keep-below)
    for axis, bound, below in ((0, 0.0, False), (0, x1, True), (1, 0.0, False), (1, y1, True)):
        if len(poly) == 0:
            break
        v = poly[:, axis] - bound
        inside = v <= 0.0 if below else v >= 0.0
        out: list[FloatArray] = []
        for k in range(len(poly)):
            a, b = poly[k - 1], poly[k]
            ia, ib = inside[k - 1], inside[k]
            if ib != ia:  # the edge crosses the boundary
                t = (bound - a[axis]) / (b[axis] - a[axis])
                out.append(a + t * (b - a))
            if ib:
                out.append(b)
        poly = np.array(out).reshape(-1, 2)
    return poly


def _segments_cross(p: FloatArray, q: FloatArray, r: FloatArray, s: FloatArray) -> bool:
    """Whether the segments pq and rs properly intersect."""

    def orient(a: FloatArray, b: FloatArray, c: FloatArray) -> float:
        return float((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))

    d1, d2, d3, d4 = orient(p, q, r), orient(p, q, s), orient(r, s, p), orient(r, s, q)
    return d1 * d2 < 0 and d3 * d4 < 0


def iou_whole_image(pred: FloatArray, truth: FloatArray, image_wh: tuple[int, int] = FRAME_WH) -> FloatArray:
    """The image-space whole IoU that KpSFR's ``calc_iou_whole_with_poly`` computes (NBJW's ``eval_wc14.py`` imports
    it): the frame's corners ``(0, 0) .. (W-1, H-1)`` mapped by the true homography into the
    template and back by the predicted one (``P^-1 G``), as a polygon, IoU'd exactly with the frame. 0 where the
    mapped quadrilateral crosses itself (shapely's invalid polygon) or misses the frame; NaN for a non-finite or
    singular pair. Jiang et al.'s released code, read with its frame -> template homographies, measures the same
    region on a rasterised, 4x zoomed-out canvas; :func:`homography_ious`' IoU_whole is the template-space reading.

    Args:
        pred, truth: (N, 3, 3) or (3, 3) ``template_H_image``.

    Returns:
        (N,) float64.

    >>> h = np.array([[0.1, 0.0, 5.0], [0.0, 0.1, 30.0], [0.0, 0.0, 1.0]])
    >>> float(iou_whole_image(h, np.array([[1.0, 0, 0], [0, 1, 0], [0, 0, 1]]) @ h)[0])
    1.0
    """
    p = np.asarray(pred, dtype=np.float64).reshape(-1, 3, 3)
    g = np.asarray(truth, dtype=np.float64).reshape(-1, 3, 3)
    if p.shape != g.shape:
        raise ValueError(f"pred and truth must have the same shape (N, 3, 3), got {p.shape} and {g.shape}")
    w, h = image_wh[0] - 1.0, image_wh[1] - 1.0
    corners = np.array([[0.0, 0.0, 1.0], [w, 0.0, 1.0], [w, h, 1.0], [0.0, h, 1.0]])
    frame_area = w * h
    out = np.full(len(p), np.nan)
    for i in range(len(p)):
        if not (np.all(np.isfinite(p[i])) and np.all(np.isfinite(g[i]))) or abs(np.linalg.det(p[i])) < 1e-300:
            continue
        q = corners @ (np.linalg.inv(p[i]) @ g[i]).T
        with np.errstate(divide="ignore", invalid="ignore"):
            quad = q[:, :2] / q[:, 2:]
        if not np.all(np.isfinite(quad)) or _segments_cross(quad[0], quad[1], quad[2], quad[3]) or \
                _segments_cross(quad[1], quad[2], quad[3], quad[0]):  # fmt: skip
            out[i] = 0.0
            continue
        inter = _polygon_area(_clip_to_box(quad, w, h))
        union = frame_area + _polygon_area(quad) - inter
        out[i] = inter / union if union > 0 and inter > 0 else 0.0
    return out


# ---------------------------------------------------------------------------------------------- files and folders
GT_SUFFIXES = (".homographyMatrix", "_homography.npy")
"""Ground-truth file names: ``<id>.homographyMatrix`` (text, 3 x 3) or ``<id>_homography.npy``."""
PRED_PATTERNS = ("camera_{}.json", "{}.json", "{}_homography.npy", "{}.homographyMatrix")
"""Prediction file names for frame ``<id>``, the first one present wins."""


class HomographyFileError(ValueError):
    """A homography or camera file that cannot be read, or holds no usable 3 x 3 matrix."""


def read_homography(path: str | Path) -> FloatArray:
    """A ``.homographyMatrix`` (9 numbers as text, row by row) or ``.npy`` (3 x 3) file -> (3, 3) float64.

    Raises:
        HomographyFileError: unreadable, not 9 numbers, non-finite or singular.
    """
    p = Path(path)
    try:
        h = (
            np.load(p, allow_pickle=False)
            if p.suffix == ".npy"
            else np.array(p.read_text().split(), dtype=float)
        )
        h = np.asarray(h, dtype=np.float64)
    except (OSError, ValueError, UnicodeDecodeError) as e:
        raise HomographyFileError(f"{p.name}: cannot read a homography: {e}") from None
    if h.size != 9:
        raise HomographyFileError(f"{p.name}: expected 9 numbers (3 x 3), got {h.size}")
    h = h.reshape(3, 3)
    if not np.all(np.isfinite(h)) or abs(np.linalg.det(h)) < 1e-300:
        raise HomographyFileError(f"{p.name}: the homography is not finite or singular")
    return normalised(h)


def prediction_homography(path: str | Path, image_wh: tuple[int, int] = FRAME_WH) -> FloatArray:
    """A prediction file -> (3, 3) ``template_H_image``: a SoccerNet camera JSON (its ground-plane homography,
    the camera rescaled to ``image_wh``) or a homography file in the ground truth's convention.

    Raises:
        HomographyFileError: unreadable, or a camera without a ground-plane homography.
    """
    p = Path(path)
    if p.suffix != ".json":
        return read_homography(p)
    try:
        cam = Camera.from_json(p)
    except (OSError, ValueError) as e:
        raise HomographyFileError(f"{p.name}: not a camera JSON: {e}") from None
    h = template_H_image_from_camera(cam, image_wh)
    if h is None:
        raise HomographyFileError(f"{p.name}: the camera has no ground-plane homography")
    return h


def find_truth(folder: str | Path) -> dict[str, Path]:
    """Frame id -> ground-truth file in ``folder`` (``GT_SUFFIXES``), ids in natural order (2 before 10).

    Raises:
        HomographyFileError: not a folder, or no ground-truth file in it.
    """
    d = Path(folder)
    if not d.is_dir():
        raise HomographyFileError(f"ground truth {d} is not a folder")
    out: dict[str, Path] = {}
    for f in d.iterdir():
        for suffix in GT_SUFFIXES:
            if f.name.endswith(suffix) and len(f.name) > len(suffix):
                out.setdefault(f.name[: -len(suffix)], f)
    if not out:
        raise HomographyFileError(f"no <id>.homographyMatrix or <id>_homography.npy in {d}")
    return {k: out[k] for k in sorted(out, key=_natural)}


def find_prediction(folder: Path, frame_id: str) -> Path | None:
    """The prediction file of one frame (``PRED_PATTERNS``, first present), or None."""
    for pattern in PRED_PATTERNS:
        f = folder / pattern.format(frame_id)
        if f.is_file():
            return f
    return None


def _natural(key: str) -> tuple[int, int | str]:
    return (0, int(key)) if key.isdigit() else (1, key)


@dataclass
class FrameIou:
    """One ground-truth frame: its IoUs, or why it has none (``missing``: no prediction file; ``error``)."""

    id: str
    iou_part: float | None = None
    iou_whole: float | None = None
    iou_whole_image: float | None = None
    prediction: str | None = None
    missing: bool = False
    error: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class IouSummary:
    """Figures over the frames with a prediction (``predicted``); completeness = predicted / frames."""

    frames: int
    predicted: int
    iou_part_mean: float | None
    iou_part_median: float | None
    iou_whole_mean: float | None
    iou_whole_median: float | None
    iou_whole_image_mean: float | None = None
    iou_whole_image_median: float | None = None
    errors: list[dict[str, str]] = field(default_factory=list)

    @property
    def completeness(self) -> float:
        return self.predicted / self.frames if self.frames else 0.0

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["completeness"] = self.completeness
        return d


def summarise(frames: list[FrameIou]) -> IouSummary:
    """Mean and median of IoU_part, IoU_whole and the image-space IoU_whole over the frames that have them."""
    part = np.array([f.iou_part for f in frames if f.iou_part is not None], dtype=np.float64)
    whole = np.array([f.iou_whole for f in frames if f.iou_whole is not None], dtype=np.float64)
    whole_img = np.array(
        [f.iou_whole_image for f in frames if f.iou_whole_image is not None], dtype=np.float64
    )

    def stat(a: FloatArray, fn: Any) -> float | None:
        return float(fn(a)) if a.size else None

    return IouSummary(
        frames=len(frames),
        predicted=int(part.size),
        iou_part_mean=stat(part, np.mean),
        iou_part_median=stat(part, np.median),
        iou_whole_mean=stat(whole, np.mean),
        iou_whole_median=stat(whole, np.median),
        iou_whole_image_mean=stat(whole_img, np.mean),
        iou_whole_image_median=stat(whole_img, np.median),
        errors=[{"id": f.id, "error": f.error} for f in frames if f.error is not None],
    )


def evaluate_homography_folders(
    truth: str | Path, pred: str | Path, image_wh: tuple[int, int] = FRAME_WH
) -> tuple[list[FrameIou], IouSummary]:
    """Every ground-truth frame of ``truth`` against its prediction in ``pred`` -> per-frame results (in the
    ground truth's order) and the summary. A file that cannot be read is that frame's error, never the batch's.

    Raises:
        HomographyFileError: no ground truth to read, or ``pred`` is not a folder.
    """
    gt_files = find_truth(truth)
    pred_dir = Path(pred)
    if not pred_dir.is_dir():
        raise HomographyFileError(f"predictions {pred_dir} is not a folder")
    frames: list[FrameIou] = []
    pairs: list[tuple[int, FloatArray, FloatArray]] = []
    for fid, gt_file in gt_files.items():
        rec = FrameIou(fid)
        frames.append(rec)
        f = find_prediction(pred_dir, fid)
        if f is None:
            rec.missing = True
            continue
        rec.prediction = f.name
        try:
            g = read_homography(gt_file)
            p = prediction_homography(f, image_wh)
        except HomographyFileError as e:
            rec.error = str(e)
            continue
        pairs.append((len(frames) - 1, p, g))
    if pairs:
        ps, gs = np.stack([q[1] for q in pairs]), np.stack([q[2] for q in pairs])
        part, whole = homography_ious(ps, gs, image_wh)
        whole_img = iou_whole_image(ps, gs, image_wh)
        for (i, _, _), vp, vw, vi in zip(pairs, part, whole, whole_img, strict=True):
            frames[i].iou_part, frames[i].iou_whole, frames[i].iou_whole_image = (
                float(vp),
                float(vw),
                float(vi),
            )
    return frames, summarise(frames)


def frames_csv(frames: list[FrameIou]) -> str:
    """Per-frame CSV: id, iou_part, iou_whole, iou_whole_image, prediction, status (ok, missing or the error)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["id", "iou_part", "iou_whole", "iou_whole_image", "prediction", "status"])
    for f in frames:
        status = "missing" if f.missing else (f.error or "ok")
        cells = ["" if v is None else f"{v:.6f}" for v in (f.iou_part, f.iou_whole, f.iou_whole_image)]
        w.writerow([f.id, *cells, f.prediction or "", status])
    return buf.getvalue()
