"""The labelled-point metric of real frames: predicted cameras against hand-labelled pitch keypoints.

For every labelled frame with a ``camera_<id>.json`` in the prediction folder, each labelled point's pitch
position (z = 0, distortion included) is projected with the camera and its pixel distance to the label taken;
a point behind the camera (or a camera that cannot be read) is a miss at infinite distance. Keys of the summary:

- ``frames``, ``predicted``, ``completeness`` (= predicted / frames);
- ``pck@t``: labelled points within t px, over the frames with a camera;
- ``acc@t``: frames with a camera whose every labelled point is within t px, over the frames with a camera;
- ``all@t``: the same, over all frames (a frame without a camera counts as wrong);
- ``median_px``: the median, over the frames with a camera, of each frame's median distance.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pitchcal.camera import Camera, CameraFormatError
from pitchcal.datasets.kp32 import pitch_points

__all__ = ["DEFAULT_THRESHOLDS", "frame_distances", "evaluate_points", "summarise"]

DEFAULT_THRESHOLDS: tuple[float, ...] = (5.0, 10.0, 20.0)


def frame_distances(camera: Camera, record: Mapping[str, Any]) -> np.ndarray:
    """(N,) float64 px distances of a ``labels.jsonl`` record's points to the camera's projections (inf = miss).

    The camera is rescaled to the record's ``image_wh`` when it was made for another size."""
    pts = np.asarray(record["points"], dtype=np.float64).reshape(-1, 3)
    if len(pts) == 0:
        return np.zeros(0)
    wh = tuple(int(v) for v in record.get("image_wh", camera.image_wh))
    if wh != camera.image_wh:
        camera = camera.rescaled((wh[0], wh[1]))
    world = pitch_points(str(record.get("format", "yolo-pose-32")))[pts[:, 0].astype(int)]
    return camera.reprojection_errors(world, pts[:, 1:])


def _key(t: float) -> str:
    return f"{t:g}"


def summarise(per_frame: Sequence[Mapping[str, Any]], thresholds: Iterable[float]) -> dict[str, Any]:
    """The summary (module docstring) of per-frame rows ``{"predicted": bool, "distances": [...]}``."""
    ts = [float(t) for t in thresholds]
    n = len(per_frame)
    pred = [r for r in per_frame if r["predicted"]]
    dists = [np.asarray(r["distances"], dtype=np.float64) for r in pred]
    all_d = np.concatenate(dists) if dists else np.zeros(0)
    out: dict[str, Any] = {"frames": n, "predicted": len(pred), "completeness": len(pred) / n if n else 0.0}
    for t in ts:
        ok = [bool(np.all(d <= t)) for d in dists]
        out[f"pck@{_key(t)}"] = float(np.mean(all_d <= t)) if len(all_d) else 0.0
        out[f"acc@{_key(t)}"] = float(np.mean(ok)) if ok else 0.0
        out[f"all@{_key(t)}"] = float(sum(ok) / n) if n else 0.0
    medians = [float(np.median(d)) for d in dists if len(d)]
    out["median_px"] = float(np.median(medians)) if medians else float("nan")
    return out


def evaluate_points(
    labels: Sequence[Mapping[str, Any]],
    pred_dir: str | Path,
    thresholds: Iterable[float] = DEFAULT_THRESHOLDS,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Score the cameras in ``pred_dir`` (``camera_<id>.json``) against labelled frames.

    Returns:
        (summary, per-frame rows ``{"id", "clip", "predicted", "distances", "median_px", "max_px", "error"?}``).
    """
    pred_dir = Path(pred_dir)
    rows: list[dict[str, Any]] = []
    for rec in labels:
        fid = str(rec["id"])
        row: dict[str, Any] = {"id": fid, "clip": rec.get("clip"), "predicted": False, "distances": []}
        path = pred_dir / f"camera_{fid}.json"
        if path.is_file():
            try:
                cam = Camera.from_json(path)
            except (OSError, ValueError, CameraFormatError, json.JSONDecodeError) as e:
                row["error"] = f"{type(e).__name__}: {e}"
            else:
                d = frame_distances(cam, rec)
                row.update(predicted=True, distances=[float(v) for v in d])
                if len(d):
                    row["median_px"] = float(np.median(d))
                    row["max_px"] = float(np.max(d))
        rows.append(row)
    return summarise(rows, thresholds), rows
