"""Video I/O: probe and decode with OpenCV, stopping before the damage of an mp4 cut short; fast-start mp4 output.

:func:`iter_video` decodes and, for an mp4 cut short, stops before the first frame whose data is not complete
(:mod:`pitchcal.mp4`); :class:`VideoWriter` writes fast-start mp4s, so that a copy of one cut short still decodes.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from pitchcal._io import commit, temp_beside
from pitchcal.mp4 import Mp4Error, complete_video_frames, faststart, read_atoms

log = logging.getLogger(__name__)

__all__ = ["VideoError", "VideoInfo", "VideoWriter", "finish_mp4", "iter_video", "probe_video"]


@dataclass
class VideoInfo:
    """What OpenCV (and, for an mp4, its index) says about a video before decoding it.

    Attributes:
        frame_count: from the container header (may be wrong or 0).
        complete_frames: for an mp4 with a readable index, the frames (from the start) whose data lies wholly in
            the file: fewer than ``frame_count`` when the file was cut short; None for other containers.
    """

    path: str
    fps: float
    frame_count: int
    width: int
    height: int
    complete_frames: int | None = None


class VideoError(RuntimeError):
    """The video cannot be opened at all."""


def _unopenable_reason(p: Path) -> str:
    """Why OpenCV could not open ``p``: a clearer message for an mp4 cut before its index was written."""
    try:
        atoms = read_atoms(p, allow_truncated=True)
    except (OSError, Mp4Error):
        atoms = []
    kinds = [a.kind for a in atoms]
    size = p.stat().st_size
    if atoms and atoms[0].kind == b"ftyp" and b"mdat" in kinds and b"moov" not in kinds:
        cut = " (the file ends inside its media data)" if atoms[-1].end > size else ""
        return (
            f"cannot open video {p}: the mp4 has no index (moov atom){cut}; it was cut short and was not written "
            "fast-start, so no frame can be located. pitchcal writes its mp4s fast-start, which keeps the "
            "complete frames of a cut file decodable"
        )
    return f"cannot open video {p} (not a video, or a codec OpenCV lacks)"


def probe_video(path: str | Path) -> VideoInfo:
    """Open a video and read its header. Raises :class:`VideoError` when OpenCV cannot open it."""
    p = Path(path)
    if not p.is_file():
        raise VideoError(f"no such file: {p}")
    cap = cv2.VideoCapture(str(p))
    try:
        if not cap.isOpened():
            raise VideoError(_unopenable_reason(p))
        info = VideoInfo(
            str(p),
            float(cap.get(cv2.CAP_PROP_FPS) or 0.0),
            int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0),
            int(cap.get(cv2.CAP_PROP_FRAME_WIDTH) or 0),
            int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT) or 0),
        )
    finally:
        cap.release()
    if info.width <= 0 or info.height <= 0:
        raise VideoError(f"video {p} reports no frame size")
    extent = complete_video_frames(p)
    # trust the index only when it lists the frames the decoder announces (a fragmented mp4 keeps its sample
    # tables elsewhere and lists none)
    if extent is not None and extent[1] > 0 and extent[1] == info.frame_count:
        info.complete_frames = extent[0]
    return info


def iter_video(
    path: str | Path, every: int = 1, info: VideoInfo | None = None
) -> Iterator[tuple[int, float, np.ndarray]]:
    """Decode a video: ``(index, timestamp_s, frame BGR (H, W, 3))`` for every ``every``-th frame.

    Decoding stops quietly at the first frame OpenCV cannot read, and, for an mp4 cut short, before the first
    frame whose data is not wholly in the file (the decoder would return it half grey or smeared); the caller
    compares the count with the header to report truncation.
    """
    info = info if info is not None else probe_video(path)
    stop = info.complete_frames
    cap = cv2.VideoCapture(str(path))
    try:
        idx = 0
        while stop is None or idx < stop:
            if idx % every == 0:
                ok, img = cap.read()
            else:
                ok = cap.grab()
                img = None
            if not ok:
                break
            if img is not None:
                ts = idx / info.fps if info.fps > 0 else float(cap.get(cv2.CAP_PROP_POS_MSEC)) / 1000.0
                yield idx, ts, img
            idx += 1
    finally:
        cap.release()


class VideoWriter:
    """An mp4 writer (``mp4v``) that writes to a temp file, makes it fast-start and renames it on :meth:`close`.

    Fast-start (the index before the media data, :func:`pitchcal.mp4.faststart`) keeps a copy that gets cut short
    decodable up to where it ends; the rename makes the output atomic (:mod:`pitchcal._io`); :meth:`abort`
    removes the temp file.
    """

    def __init__(self, path: str | Path, fps: float, size_wh: tuple[int, int]) -> None:
        self.path = Path(path)
        self.tmp = temp_beside(self.path, suffix=".tmp" + self.path.suffix)  # OpenCV picks the container by name
        self.size_wh = size_wh
        self._w = cv2.VideoWriter(str(self.tmp), cv2.VideoWriter.fourcc(*"mp4v"), fps or 25.0, size_wh)
        if not self._w.isOpened():
            self.tmp.unlink(missing_ok=True)
            raise VideoError(f"cannot write video {self.path}")

    def write(self, frame: np.ndarray) -> None:
        if (frame.shape[1], frame.shape[0]) != self.size_wh:
            frame = cv2.resize(frame, self.size_wh, interpolation=cv2.INTER_AREA)
        self._w.write(np.ascontiguousarray(frame))

    def close(self) -> None:
        self._w.release()
        finish_mp4(self.tmp, self.path)

    def abort(self) -> None:
        self._w.release()
        self.tmp.unlink(missing_ok=True)


def finish_mp4(tmp: Path, path: Path) -> None:
    """Make the mp4 ``tmp`` fast-start and rename it to ``path`` (a failed rewrite keeps the file as written)."""
    try:
        faststart(tmp)
    except (Mp4Error, OSError) as e:
        log.warning("%s: not made fast-start (%s)", path, e)
    commit(tmp, path)
