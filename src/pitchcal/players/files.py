"""The file-to-file steps of ``pitchcal project``, ``minimap`` and ``tracks``: read, check, compute, write a table.

Each returns the output text and a one-line report, so that the commands only parse options and print.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pitchcal.camera import Camera
from pitchcal.players.cameras import CameraSeries, check_same_video, load_camera, load_cameras
from pitchcal.players.detections import Detections, PlayersInputError, read_detections, read_table
from pitchcal.players.minimap import MinimapPoints, render_minimaps
from pitchcal.players.project import (
    OFF_PITCH_MARGIN_M,
    check_metres,
    check_pixels_fit,
    inverse_points,
    project_detections,
)
from pitchcal.players.tracks import TrackConfig, Tracks, smooth_tracks
from pitchcal.video.interpolate import MAX_GAP

__all__ = [
    "MinimapRequest",
    "ProjectRequest",
    "load_any_cameras",
    "minimap_file",
    "minimap_points",
    "project_file",
    "tracks_file",
]

FLAG_COLUMNS = ["camera", "outside_image", "off_pitch", "no_camera"]


def _fmt(v: float, nd: int) -> str:
    return "" if not math.isfinite(v) else f"{v:.{nd}f}"


def _csv_text(fields: list[str], rows: list[dict[str, Any]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n", extrasaction="ignore")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def load_any_cameras(
    camera: str | Path | None, cameras: str | Path | None, max_gap: int = MAX_GAP
) -> Camera | CameraSeries:
    """Exactly one of a single camera file and a cameras.jsonl, loaded."""
    if (camera is None) == (cameras is None):
        raise PlayersInputError("give exactly one of --camera and --cameras")
    return load_camera(camera) if camera is not None else load_cameras(cameras, max_gap)  # type: ignore[arg-type]


@dataclass
class ProjectRequest:
    """What ``pitchcal project`` was asked (see its options)."""

    points: Path
    camera: Path | None = None
    cameras: Path | None = None
    format: str = "csv"
    frame_base: int | None = None
    inverse: bool = False
    z: float = 0.0
    image_wh: tuple[int, int] | None = None
    video: Path | None = None
    max_gap: int = MAX_GAP
    margin_m: float = OFF_PITCH_MARGIN_M
    columns: dict[str, str] = field(
        default_factory=lambda: {"x": "x", "y": "y", "frame": "frame", "id": "id"}
    )


def _scaled(cams: Camera | CameraSeries, wh: tuple[int, int] | None) -> Camera | CameraSeries:
    if wh is None:
        return cams
    return cams.rescaled(wh) if isinstance(cams, CameraSeries) else cams.rescaled(wh)


def _check_frames(det: Detections, cams: CameraSeries) -> None:
    """Refuse detections whose frames mostly lie outside the cameras' frames (another video's cameras)."""
    rng = cams.frame_range
    if det.frame is None or rng is None or not len(det.frame):
        return
    beyond = (det.frame < rng[0]) | (det.frame > rng[1] + cams.max_gap)
    if beyond.mean() > 0.5:
        raise PlayersInputError(
            f"{int(beyond.sum())} of {len(det.frame)} points are in frames {int(det.frame.min())}-"
            f"{int(det.frame.max())}, the cameras cover {rng[0]}-{rng[1]}: another video's cameras?"
        )


def project_file(req: ProjectRequest) -> tuple[str, str, list[str]]:
    """Run ``pitchcal project``: (output CSV text, the report line, warnings)."""
    cams = load_any_cameras(req.camera, req.cameras, req.max_gap)
    warnings: list[str] = []
    if req.video is not None and isinstance(cams, CameraSeries):
        w = check_same_video(cams, req.video)
        if w:
            warnings.append(w)
    c = req.columns
    if req.inverse:
        return _inverse_file(req, cams)
    det = read_detections(req.points, req.format, req.frame_base, c["x"], c["y"],
                          c["frame"] if isinstance(cams, CameraSeries) else None, c["id"])  # fmt: skip
    if isinstance(cams, CameraSeries) and det.frame is None:
        raise PlayersInputError(f"{req.points} has no frame column {c['frame']!r} (needed with --cameras)")
    if req.image_wh is None:
        check_pixels_fit(det.uv, cams.image_wh if isinstance(cams, CameraSeries) else cams.image_wh)
    if isinstance(cams, CameraSeries):
        _check_frames(det, cams)
    proj = project_detections(det, _scaled(cams, req.image_wh), z=req.z, margin_m=req.margin_m)
    new = ["pitch_x", "pitch_y", "pitch_z", *FLAG_COLUMNS]
    rows = []
    for i, r in enumerate(det.rows):
        rr: dict[str, Any] = dict(r)
        for k, name in enumerate(new[:3]):
            rr[name] = _fmt(float(proj.xyz[i, k]), 4)
        rr.update(camera=proj.source[i], outside_image=int(proj.outside_image[i]), off_pitch=int(proj.off_pitch[i]),
                  no_camera=int(proj.no_camera[i]))  # fmt: skip
        rows.append(rr)
    n_ok = int(proj.ok.sum())
    parts = [f"{int(proj.no_camera.sum())} without a camera"] if proj.no_camera.any() else []
    n_int = sum(s == "interpolated" for s in proj.source)
    if n_int:
        parts.append(f"{n_int} on interpolated cameras")
    if proj.outside_image.any():
        parts.append(f"{int(proj.outside_image.sum())} outside the image")
    if proj.off_pitch.any():
        parts.append(f"{int(proj.off_pitch.sum())} off the pitch")
    report = f"projected {n_ok} of {len(det)} points" + (f" ({'; '.join(parts)})" if parts else "")
    return _csv_text(det.fields + [n for n in new if n not in det.fields], rows), report, warnings


def _inverse_file(req: ProjectRequest, cams: Camera | CameraSeries) -> tuple[str, str, list[str]]:
    c = req.columns
    fields, rows = read_table(req.points)
    for col in (c["x"], c["y"]):
        if col not in fields:
            raise PlayersInputError(f"{req.points} has no column {col!r} (columns: {', '.join(fields)})")
    det = read_detections(req.points, "csv", req.frame_base, c["x"], c["y"],
                          c["frame"] if isinstance(cams, CameraSeries) else None, None)  # fmt: skip
    if isinstance(cams, CameraSeries) and det.frame is None:
        raise PlayersInputError(f"{req.points} has no frame column {c['frame']!r} (needed with --cameras)")
    zc = (
        np.array([float(r["z"]) if r.get("z") not in (None, "") else req.z for r in rows])
        if "z" in fields
        else np.full(len(rows), req.z)
    )
    uv = inverse_points(det.uv, zc, det.frame, _scaled(cams, req.image_wh))
    out = []
    for i, r in enumerate(rows):
        out.append({**r, "u": _fmt(float(uv[i, 0]), 2), "v": _fmt(float(uv[i, 1]), 2)})
    n_ok = int(np.all(np.isfinite(uv), axis=1).sum())
    return (
        _csv_text(fields + [n for n in ("u", "v") if n not in fields], out),
        f"projected {n_ok} of {len(rows)} points",
        [],
    )


def minimap_points(
    path: Path, pixels: bool, cams: Camera | CameraSeries | None, columns: dict[str, str | None]
) -> MinimapPoints:
    """The points of a minimap: pitch_x/pitch_y (``pitchcal project``'s output), x/y metres, or pixels with a
    camera (``pixels``). Pixels given as metres are refused."""
    fields, rows = read_table(path)
    fcol = columns.get("frame") or "frame"
    xc, yc = ("pitch_x", "pitch_y") if "pitch_x" in fields and not pixels else ("x", "y")
    det = read_detections(path, "csv", 0, xc, yc, fcol if fcol in fields else None, None)
    if pixels:
        if cams is None:
            raise PlayersInputError(
                "--pixels needs --camera or --cameras to project the pixels onto the pitch"
            )
        if isinstance(cams, CameraSeries) and det.frame is None:
            raise PlayersInputError(f"{path} has no frame column {fcol!r} (needed with --cameras)")
        xy = project_detections(det, cams).xyz[:, :2]
    else:
        xy = det.uv
        check_metres(xy, f"{path}'s {xc}, {yc}", "image pixels? give --pixels (with --camera or --cameras)")
    g, lab = columns.get("group"), columns.get("label")
    return MinimapPoints(
        xy, det.frame, [r.get(g, "") for r in rows] if g and g in fields else None,
        [r.get(lab, "") for r in rows] if lab and lab in fields else None,
    )  # fmt: skip


@dataclass
class MinimapRequest:
    """What ``pitchcal minimap`` was asked (see its options)."""

    out: str
    points: Path | None = None
    camera: Path | None = None
    cameras: Path | None = None
    pixels: bool = False
    frame: int | None = None
    video: Path | None = None
    max_gap: int = MAX_GAP
    fps: float = 25.0
    px_per_m: float = 8.0
    columns: dict[str, str | None] = field(
        default_factory=lambda: {"frame": "frame", "group": "team", "label": None}
    )


def minimap_file(req: MinimapRequest) -> str:
    """Run ``pitchcal minimap``: read the cameras and points, draw, write; returns what was written, in words."""
    if req.camera is not None and req.cameras is not None:
        raise PlayersInputError("give at most one of --camera and --cameras")
    if req.points is None and req.camera is None and req.cameras is None:
        raise PlayersInputError("nothing to draw: give --points and/or --camera/--cameras")
    if req.pixels and req.camera is None and req.cameras is None:
        raise PlayersInputError("--pixels needs --camera or --cameras to project the pixels onto the pitch")
    cams = load_any_cameras(req.camera, req.cameras, req.max_gap) if req.camera or req.cameras else None
    pts = minimap_points(req.points, req.pixels, cams, req.columns) if req.points is not None else None
    series = cams if isinstance(cams, CameraSeries) else None
    single = cams if isinstance(cams, Camera) else None
    return render_minimaps(req.out, pts, single, series, req.frame, req.fps, req.px_per_m, video=req.video)


def tracks_file(path: Path, config: TrackConfig, columns: dict[str, str | None]) -> Tracks:
    """``pitchcal project``'s output (or any CSV of id, frame and pitch metres) -> smoothed :class:`Tracks`.

    ``columns["x"]`` / ``["y"]`` None: ``pitch_x``, ``pitch_y`` when the file has them (``project`` keeps the
    input's pixel ``x``, ``y`` beside them), else ``x``, ``y``. Rows ``project`` flagged ``off_pitch`` are
    left out (gaps)."""
    fields, rows = read_table(path)
    auto = "pitch_x" in fields and "pitch_y" in fields
    xc = columns["x"] or ("pitch_x" if auto else "x")
    yc = columns["y"] or ("pitch_y" if auto else "y")
    fc, ic = columns["frame"] or "frame", columns["id"] or "id"
    for col in (xc, yc, fc, ic):
        if col not in fields:
            raise PlayersInputError(f"{path} has no column {col!r} (columns: {', '.join(fields)})")
    det = read_detections(path, "csv", 0, xc, yc, fc, ic)
    if "off_pitch" in fields:  # above the horizon or far off the pitch: not a position to smooth through
        det.uv[np.array([r.get("off_pitch") == "1" for r in det.rows], dtype=bool)] = np.nan
    check_metres(det.uv, f"{path}'s {xc}, {yc}", "pixels? run `pitchcal project` first")
    assert det.frame is not None and det.track_id is not None
    return smooth_tracks(det.track_id, det.frame, det.uv, config)
