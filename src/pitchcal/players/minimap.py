"""Minimaps of players and the camera's view: one PNG, one PNG per frame in a folder, or an mp4.

What the output is follows the path and nothing else: ``x.png`` is one PNG file (a chosen frame, or every
frame's points on one diagram), ``x.mp4`` a video with one diagram per frame, and a folder (an existing one, or
a name without an extension, or a path ending with ``/``) one PNG per frame.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pitchcal.camera import Camera
from pitchcal.players.cameras import CameraSeries
from pitchcal.players.detections import PlayersInputError

__all__ = ["MinimapPoints", "minimap_target", "render_minimaps"]

FloatArray = np.ndarray


@dataclass
class MinimapPoints:
    """Points to draw: (N, 2) pitch metres, their frames (None: one picture), colour groups and labels."""

    xy: FloatArray
    frame: np.ndarray | None = None
    groups: list[str] | None = None
    labels: list[str] | None = None


def minimap_target(out: str) -> tuple[str, Path]:
    """``("png" | "mp4" | "folder", path)`` for an ``--out`` value; anything else is refused."""
    p = Path(out)
    if out.endswith(("/", os.sep)) or p.is_dir():
        return "folder", p
    suffix = p.suffix.lower()
    if suffix in (".png", ".mp4"):
        return suffix[1:], p
    if not suffix:
        return "folder", p
    raise PlayersInputError(
        f"--out {out}: expected a .png file, a .mp4 file or a folder (a name without an extension, or ending with /)"
    )


def _write_png(path: Path, image: np.ndarray) -> None:
    import cv2

    from pitchcal._io import atomic_write

    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise PlayersInputError(f"cannot encode {path}")
    atomic_write(path, buf.tobytes())


def _write_mp4(path: Path, fps: float, wh: tuple[int, int], frames: Any) -> int:
    """Encode the diagrams (an iterable of BGR images) as a fast-start mp4; the only place that opens a writer."""
    from pitchcal.video import VideoWriter

    writer = VideoWriter(path, fps, wh)
    n = 0
    try:
        for img in frames:
            writer.write(img)
            n += 1
    except BaseException:
        writer.abort()
        raise
    writer.close()
    return n


def _even(img: np.ndarray) -> np.ndarray:
    """Pad to even width and height (what H.264 encoders ask for)."""
    h, w = img.shape[:2]
    return np.pad(img, ((0, h % 2), (0, w % 2), (0, 0))) if h % 2 or w % 2 else img


def _beside_video(video: str | Path, draw: Callable[[int], np.ndarray]) -> tuple[float, Any]:
    """(fps, the video's frames each side by side with its minimap): the one decoding loop of the picture-in-
    video output."""
    from pitchcal.draw import side_by_side
    from pitchcal.video import VideoError, iter_video, probe_video

    try:
        info = probe_video(video)
    except VideoError as e:
        raise PlayersInputError(f"cannot open {video}: {e}") from None
    frames = (_even(side_by_side(img, draw(idx))) for idx, _ts, img in iter_video(video, 1, info))
    return (info.fps or 25.0), frames


def render_minimaps(
    out: str,
    points: MinimapPoints | None = None,
    camera: Camera | None = None,
    cameras: CameraSeries | None = None,
    frame: int | None = None,
    fps: float = 25.0,
    px_per_m: float = 8.0,
    write_png: Callable[[Path, np.ndarray], None] | None = None,
    video: str | Path | None = None,
) -> str:
    """Draw the minimaps to ``out`` (see the module docstring); returns what was written, in words.

    With ``video`` (an mp4 ``out`` only) every frame of the video is written beside its minimap, at the video's
    frame rate; cameras carrying another video's fingerprint are refused."""
    from pitchcal.draw import Minimap, MinimapStyle
    from pitchcal.players.cameras import check_same_video

    kind, path = minimap_target(out)
    if video is not None and kind != "mp4":
        raise PlayersInputError(f"--video writes a video beside the minimaps: give an .mp4 --out, not {out}")
    if video is not None and cameras is not None:
        check_same_video(cameras, video)
    png = write_png or _write_png
    mm = Minimap(style=MinimapStyle(px_per_m=px_per_m))
    per_frame: dict[int, np.ndarray] = {}
    if points is not None and points.frame is not None and len(points.frame):  # a header alone: no frames
        order = np.argsort(points.frame, kind="stable")
        keys, starts = np.unique(points.frame[order], return_index=True)
        per_frame = {int(k): i for k, i in zip(keys, np.split(order, starts[1:]), strict=True)}
    has_frames = cameras is not None or bool(per_frame)
    frames = sorted(set(per_frame) | (set(cameras.cameras) if cameras is not None else set())) or [0]

    def cam_at(f: int) -> Camera | None:
        return camera if cameras is None else cameras.get(f)

    def draw(f: int | None) -> np.ndarray:
        if points is None:
            idx = np.zeros(0, int)
        elif f is None or points.frame is None:
            idx = np.arange(len(points.xy))
        else:
            idx = per_frame.get(f, np.zeros(0, int))
        cf = f if f is not None else next((g for g in frames if cam_at(g) is not None), frames[0])
        xy = points.xy[idx] if points is not None else None
        groups = [points.groups[i] for i in idx] if points is not None and points.groups is not None else None
        labels = [points.labels[i] for i in idx] if points is not None and points.labels is not None else None
        cap = None
        if has_frames:
            cap = f"frame {f}" if f is not None else f"frames {frames[0]}-{frames[-1]}"
        return mm.draw(
            cam_at(cf), xy, groups, labels if f is not None or not has_frames else None, caption=cap
        )

    if kind == "png":
        if frame is not None and has_frames and frame not in frames:
            raise PlayersInputError(
                f"frame {frame} has neither points nor a camera (frames {frames[0]}-{frames[-1]})"
            )
        path.parent.mkdir(parents=True, exist_ok=True)
        png(path, draw(frame if has_frames else None))
        return f"wrote {path}"
    if kind == "mp4" and video is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        vfps, composed = _beside_video(video, draw)
        first = next(composed, None)
        if first is None:
            raise PlayersInputError(f"{video} has no frame that decodes")
        n = _write_mp4(path, vfps, (first.shape[1], first.shape[0]), itertools.chain([first], composed))
        return f"wrote {path} ({n} frames of {video} beside their minimaps)"
    if kind == "mp4":
        path.parent.mkdir(parents=True, exist_ok=True)
        n = _write_mp4(path, fps, mm.size_wh, (draw(f) for f in range(frames[0], frames[-1] + 1)))
        return f"wrote {path} ({n} frames)"
    path.mkdir(parents=True, exist_ok=True)
    for f in frames:
        png(path / f"minimap_{f:06d}.png", draw(f))
    return f"wrote {len(frames)} minimaps to {path}"
