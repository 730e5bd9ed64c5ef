"""32-keypoint pitch datasets (YOLOv8-pose exports, the roboflow/sports layout) -> pitchcal training folders.

Most open pitch-keypoint projects and Roboflow exports label the 32 vertices of roboflow/sports'
``SoccerPitchConfiguration``. Each of them is one of the 57 keypoints of :mod:`pitchcal.pitch`
(:data:`KP32_KEYPOINTS`), so their metres come from the pitch model, never from a second table. The four points
where the penalty arc meets the box line (10, 11, 18, 19) are the arc intersections, as the annotators clicked
them (roboflow/sports places them at the goal-box width, 13 px off on real frames).

A label line is ``0 cx cy w h`` then 32 triplets ``x y v`` normalised to the (often stretched 640x640) exported
image, ``v`` = 0 for an unlabelled point. Normalised coordinates do not depend on the stretch, so a frame is
restored to its 16:9 broadcast aspect by resizing the image to the target size and mapping the labels with the
project's convention ``(x·(W−1), y·(H−1))``.

:func:`import_frame` fits a full camera to one frame's labels with the calibration engine (every point is on the
ground) and keeps it only when it explains every label to ``max_rmse_px``; :func:`write_frame` writes the frame
the way :mod:`pitchcal.synth.writer` writes synthetic ones (image, SoccerNet polylines of the markings the camera
sees, the camera) plus the labels, so ``pitchcal train --data DIR`` reads it with no special case.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import shutil
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from pitchcal._io import atomic_write, iter_jsonl
from pitchcal.calibrate import SolverConfig, calibrate
from pitchcal.camera import Camera
from pitchcal.pipeline.images import read_image
from pitchcal.pitch import NUM_KEYPOINTS, SOCCERNET_PITCH, Keypoint
from pitchcal.synth.annotator import simulate_annotation

log = logging.getLogger(__name__)

__all__ = [
    "FORMATS",
    "KP32_KEYPOINTS",
    "ImportedFrame",
    "LabelError",
    "clip_of",
    "find_frames",
    "import_frame",
    "label_points",
    "labels_record",
    "parse_yolo_pose",
    "pitch_points",
    "read_labels",
    "split_by_clip",
    "valid_clip",
    "write_frame",
]

K = Keypoint
KP32_KEYPOINTS: tuple[Keypoint, ...] = (
    # 0-5: left goal line, far corner to near corner
    K.TL_PITCH_CORNER, K.L_PENALTY_AREA_TL_CORNER, K.L_GOAL_AREA_TL_CORNER,
    K.L_GOAL_AREA_BL_CORNER, K.L_PENALTY_AREA_BL_CORNER, K.BL_PITCH_CORNER,
    # 6, 7: left goal-box front corners; 8: left penalty mark
    K.L_GOAL_AREA_TR_CORNER, K.L_GOAL_AREA_BR_CORNER, K.L_PENALTY_MARK,
    # 9-12: left penalty-box front line: corner, arc, arc, corner
    K.L_PENALTY_AREA_TR_CORNER, K.TL_16M_LINE_AND_PENALTY_ARC_INTERSECTION,
    K.BL_16M_LINE_AND_PENALTY_ARC_INTERSECTION, K.L_PENALTY_AREA_BR_CORNER,
    # 13-16: halfway line: far end, circle (far), circle (near), near end
    K.T_TOUCH_AND_HALFWAY_LINES_INTERSECTION, K.T_HALFWAY_LINE_AND_CENTER_CIRCLE_INTERSECTION,
    K.B_HALFWAY_LINE_AND_CENTER_CIRCLE_INTERSECTION, K.B_TOUCH_AND_HALFWAY_LINES_INTERSECTION,
    # 17-20: right penalty-box front line: corner, arc, arc, corner
    K.R_PENALTY_AREA_TL_CORNER, K.TR_16M_LINE_AND_PENALTY_ARC_INTERSECTION,
    K.BR_16M_LINE_AND_PENALTY_ARC_INTERSECTION, K.R_PENALTY_AREA_BL_CORNER,
    # 21: right penalty mark; 22, 23: right goal-box front corners
    K.R_PENALTY_MARK, K.R_GOAL_AREA_TL_CORNER, K.R_GOAL_AREA_BL_CORNER,
    # 24-29: right goal line, far to near
    K.TR_PITCH_CORNER, K.R_PENALTY_AREA_TR_CORNER, K.R_GOAL_AREA_TR_CORNER,
    K.R_GOAL_AREA_BR_CORNER, K.R_PENALTY_AREA_BR_CORNER, K.BR_PITCH_CORNER,
    # 30, 31: centre circle on the long axis, left and right
    K.CENTER_CIRCLE_L, K.CENTER_CIRCLE_R,
)  # fmt: skip
"""Keypoint ``k`` of the 32-point layout is ``KP32_KEYPOINTS[k]`` of the pitch model."""
del K

FORMATS: dict[str, tuple[Keypoint, ...]] = {"yolo-pose-32": KP32_KEYPOINTS}
"""Label layouts by the name ``--format`` and ``labels.jsonl``'s ``format`` key use."""

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")
JPEG_QUALITY = 95
DEFAULT_MAX_RMSE_PX = 4.0
"""Labels are consistent to ~1.3 px RMS (median; p95 2.3 px); 4 px keeps the wide, high views whose clicks are
coarser and rejects frames with a mislabelled point (those miss by 10 px and more)."""

IMPORT_SOLVER = SolverConfig(repair_reflected=False, symmetric_conflict_px=0.0)
"""The engine's annotation settings, without the detector repairs: a hand label is never relabelled (the
top/bottom repair turned one consistent frame into a 236 px miss)."""


class LabelError(ValueError):
    """A label file that cannot be read as the format says (the message names the file and the problem)."""


def pitch_points(fmt: str = "yolo-pose-32") -> np.ndarray:
    """(P, 3) float64 world metres of a layout's points (SoccerNet frame, z = 0 for all 32)."""
    return SOCCERNET_PITCH.keypoints[np.array([int(k) for k in _layout(fmt)])]


def _layout(fmt: str) -> tuple[Keypoint, ...]:
    try:
        return FORMATS[fmt]
    except KeyError:
        raise ValueError(f"unknown keypoint format {fmt!r}; known: {', '.join(FORMATS)}") from None


def clip_of(name: str) -> str:
    """The source clip of a dataset frame name: its first ``_`` token, or the first two when the first has no
    digit (``42ba34_1_4_png_jpg.rf.<hash>`` -> ``42ba34``; ``video_3_120_jpg.rf.<hash>`` -> ``video_3``).

    Frames of one clip are near-duplicates: validation splits are made by clip, never by frame."""
    tokens = Path(name).name.split("_")
    if len(tokens) > 1 and not any(c.isdigit() for c in tokens[0]):
        return "_".join(tokens[:2])
    return tokens[0]


def frame_id_of(name: str) -> str:
    """A file-system and URL safe id of a frame from its image name (letters, digits, ``_`` and ``-``)."""
    return re.sub(r"[^A-Za-z0-9_-]", "_", Path(name).stem)


def parse_yolo_pose(text: str, n_points: int = 32, source: str = "label") -> np.ndarray:
    """A YOLOv8-pose label file -> (P, 3) float64: normalised x, y and visibility of the first object.

    Raises:
        LabelError: no object line, or a line whose field count is not ``5 + 3·P`` (or ``5 + 2·P``: no visibility,
            every point labelled), or a field that is not a number.
    """
    lines = [ln.split() for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise LabelError(f"{source}: no object line")
    fields = lines[0]
    with_v, without_v = 5 + 3 * n_points, 5 + 2 * n_points
    if len(fields) not in (with_v, without_v):
        raise LabelError(
            f"{source}: {len(fields)} fields in the first line, expected {with_v} (class, box, {n_points} x y v)"
        )
    try:
        values = np.array([float(v) for v in fields[5:]], dtype=np.float64)
    except ValueError:
        raise LabelError(f"{source}: a field is not a number") from None
    if len(fields) == with_v:
        return values.reshape(n_points, 3)
    return np.column_stack([values.reshape(n_points, 2), np.full(n_points, 2.0)])


def label_points(
    raw: np.ndarray, image_wh: tuple[int, int], tol: float = 1e-3
) -> tuple[list[tuple[int, float, float]], list[str]]:
    """Labelled points of :func:`parse_yolo_pose`'s output in pixels of ``image_wh`` -> ([(k, x, y)], warnings).

    A point with ``v > 0`` outside the normalised image (beyond ``tol``) is dropped with a warning; coordinates
    within ``tol`` of the border are clipped to it."""
    w, h = image_wh
    out: list[tuple[int, float, float]] = []
    warnings: list[str] = []
    for k, (x, y, v) in enumerate(raw):
        if not v > 0:
            continue
        if not (np.isfinite(x) and np.isfinite(y)) or min(x, y) < -tol or max(x, y) > 1 + tol:
            warnings.append(f"point {k} outside the image ({x:.4f}, {y:.4f}): dropped")
            continue
        out.append((k, float(np.clip(x, 0, 1) * (w - 1)), float(np.clip(y, 0, 1) * (h - 1))))
    return out, warnings


@dataclass
class ImportedFrame:
    """One dataset frame after the camera fit.

    Attributes:
        id, clip, source: frame id, source clip and the image path it came from.
        points: labelled points [(k, x, y)] in pixels of ``image_wh`` (k: index in the layout).
        camera: the fitted camera (pixels of ``image_wh``), or None with ``reason``.
        rmse_px, max_px: the camera's reprojection error over the labelled points.
        warnings: problems that did not stop the frame (points dropped).
    """

    id: str
    clip: str
    source: str
    image_wh: tuple[int, int]
    points: list[tuple[int, float, float]]
    camera: Camera | None = None
    reason: str | None = None
    rmse_px: float = float("nan")
    max_px: float = float("nan")
    warnings: list[str] = field(default_factory=list)
    fmt: str = "yolo-pose-32"

    @property
    def ok(self) -> bool:
        return self.camera is not None


def _keypoint_array(points: Iterable[tuple[int, float, float]], fmt: str) -> np.ndarray:
    layout = _layout(fmt)
    kp = np.full((NUM_KEYPOINTS, 3), np.nan)
    kp[:, 2] = 0.0
    for k, x, y in points:
        kp[int(layout[k])] = (x, y, 1.0)
    return kp


def fit_label_camera(
    points: list[tuple[int, float, float]],
    image_wh: tuple[int, int],
    fmt: str = "yolo-pose-32",
    max_rmse_px: float = DEFAULT_MAX_RMSE_PX,
    solver: SolverConfig = IMPORT_SOLVER,
) -> tuple[Camera | None, str | None, float, float]:
    """A camera that explains every labelled point -> (camera or None, reason, RMS px, max px)."""
    if len(points) < 4:
        return None, f"TOO_FEW_POINTS: {len(points)} labelled points (at least 4)", float("nan"), float("nan")
    res = calibrate(_keypoint_array(points, fmt), image_size=image_wh, config=solver)
    if res.camera is None:
        reason = res.reason.name if res.reason is not None else "NO_CAMERA"
        return None, reason, float("nan"), float("nan")
    err = reprojection_errors(res.camera, points, fmt)
    rmse, worst = float(np.sqrt(np.mean(err**2))), float(np.max(err))
    if not np.isfinite(rmse) or rmse > max_rmse_px:
        return None, f"RMSE_TOO_HIGH: {rmse:.2f} px over {len(points)} labels (--max-rmse {max_rmse_px:g})", rmse, worst
    return res.camera, None, rmse, worst


def reprojection_errors(
    camera: Camera, points: Iterable[tuple[int, float, float]], fmt: str = "yolo-pose-32"
) -> np.ndarray:
    """(N,) px distances between labels and the camera's projection of their pitch points (inf behind it)."""
    pts = list(points)
    world = pitch_points(fmt)[[k for k, _, _ in pts]]
    return camera.reprojection_errors(world, np.array([(x, y) for _, x, y in pts], dtype=np.float64).reshape(-1, 2))


def find_frames(dataset: Path) -> Iterator[tuple[Path, Path]]:
    """(image, label) pairs of a dataset folder: ``*/images/*`` + ``*/labels/*.txt`` of every split, or one
    split's ``images/`` + ``labels/``, or images and labels side by side. Images without a label are skipped."""
    dataset = Path(dataset)
    image_dirs = sorted(p for p in dataset.glob("*/images") if p.is_dir())
    if (dataset / "images").is_dir():
        image_dirs.insert(0, dataset / "images")
    if not image_dirs:
        image_dirs = [dataset]
    for images in image_dirs:
        labels = images.parent / "labels" if images.name == "images" else images
        for img in sorted(images.iterdir()):
            if img.suffix.lower() in IMAGE_SUFFIXES:
                yield img, labels / f"{img.stem}.txt"


def import_frame(
    image_path: Path,
    label_path: Path,
    image_wh: tuple[int, int] = (960, 540),
    fmt: str = "yolo-pose-32",
    max_rmse_px: float = DEFAULT_MAX_RMSE_PX,
) -> tuple[ImportedFrame, np.ndarray | None]:
    """Read one frame and its labels, fit the camera -> (frame, image resized to ``image_wh`` or None).

    Data problems (unreadable image or label, too few or inconsistent labels) give a frame with a ``reason``."""
    name = image_path.name
    frame = ImportedFrame(frame_id_of(name), clip_of(name), str(image_path), image_wh, [], fmt=fmt)
    try:
        raw = parse_yolo_pose(label_path.read_text(), len(_layout(fmt)), str(label_path))
    except FileNotFoundError:
        frame.reason = f"NO_LABEL: {label_path} does not exist"
        return frame, None
    except (OSError, UnicodeDecodeError, LabelError) as e:
        frame.reason = f"BAD_LABEL: {e}"
        return frame, None
    try:
        image = read_image(image_path)
    except ValueError:
        frame.reason = f"UNREADABLE_IMAGE: {image_path}"
        return frame, None
    frame.points, frame.warnings = label_points(raw, image_wh)
    frame.camera, frame.reason, frame.rmse_px, frame.max_px = fit_label_camera(
        frame.points, image_wh, fmt, max_rmse_px
    )
    resized = cv2.resize(image, image_wh, interpolation=cv2.INTER_AREA)
    return frame, resized


def labels_record(frame: ImportedFrame) -> dict[str, Any]:
    """The ``labels.jsonl`` record of a frame: id, clip, format and ``points`` [[k, x, y]] (written pixels)."""
    return {
        "id": frame.id,
        "clip": frame.clip,
        "format": frame.fmt,
        "image_wh": list(frame.image_wh),
        "points": [[k, round(x, 3), round(y, 3)] for k, x, y in frame.points],
    }


def write_frame(out: Path, frame: ImportedFrame, image: np.ndarray) -> None:
    """Write a fitted frame: ``<id>.jpg``, ``cameras/camera_<id>.json``, then ``<id>.json`` (polylines of the
    markings its camera sees, exact, as the synthetic writer makes them), each atomically, the annotation last."""
    if frame.camera is None:
        raise ValueError(f"frame {frame.id} has no camera")
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise RuntimeError(f"JPEG encoding failed for {frame.id}")
    atomic_write(out / f"{frame.id}.jpg", buf.tobytes())
    frame.camera.to_json(out / "cameras" / f"camera_{frame.id}.json")
    annotation = simulate_annotation(frame.camera, frame.image_wh, np.random.default_rng(0))
    atomic_write(out / f"{frame.id}.json", json.dumps(annotation))


def read_labels(path: Path) -> list[dict[str, Any]]:
    """``labels.jsonl`` -> records; a malformed line raises :class:`LabelError` naming its line number."""
    out = []
    for n, rec, why in iter_jsonl(path):
        if why is not None:
            raise LabelError(f"{path}:{n}: {why}")
        if not isinstance(rec, dict) or "id" not in rec or not isinstance(rec.get("points"), list):
            raise LabelError(f"{path}:{n}: needs 'id' and a 'points' list")
        out.append(rec)
    return out


def valid_clip(clip: str, every: int = 4) -> bool:
    """Whether a clip is held out: its SHA-1 is 0 modulo ``every`` (about 1 clip in ``every``). A fixed hash,
    so the split is the same on every machine and chosen by no score."""
    return int(hashlib.sha1(clip.encode()).hexdigest(), 16) % every == 0


def _link(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if dst.exists():
        dst.unlink()
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def split_by_clip(src: Path, dst: Path, every: int = 4) -> dict[str, list[str]]:
    """An imported folder -> ``dst/train`` and ``dst/valid`` (a SoccerNet-style root ``pitchcal train --data``
    reads), whole clips held out by :func:`valid_clip`; files are hard-linked. Returns split -> clips."""
    records = read_labels(src / "labels.jsonl")
    splits: dict[str, list[dict[str, Any]]] = {"train": [], "valid": []}
    for rec in records:
        splits["valid" if valid_clip(str(rec.get("clip")), every) else "train"].append(rec)
    for name, recs in splits.items():
        out = dst / name
        out.mkdir(parents=True, exist_ok=True)
        for rec in recs:
            fid = rec["id"]
            _link(src / f"{fid}.jpg", out / f"{fid}.jpg")
            _link(src / "cameras" / f"camera_{fid}.json", out / "cameras" / f"camera_{fid}.json")
            _link(src / f"{fid}.json", out / f"{fid}.json")
        atomic_write(out / "labels.jsonl", "".join(json.dumps(r) + "\n" for r in recs))
    return {k: sorted({str(r.get("clip")) for r in v}) for k, v in splits.items()}
