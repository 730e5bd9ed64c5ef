"""Video I/O on PyAV (FFmpeg's own demuxers, decoders and muxers): real frame counts, timestamps, fast-start mp4s.

A container header's frame count is often an estimate (OpenCV's ``CAP_PROP_FRAME_COUNT`` is the duration times a
frame rate or the ``stts`` total, which an edit list or a muxer can overstate), so it never decides whether a file
was cut short. The data does: :class:`VideoReader` reports damage when the demuxer meets a packet whose data the
file does not hold whole (FFmpeg flags it corrupt), a read or decode error, or a file shorter than its container
says: an mp4/mov that ends inside one of its top-level boxes (a cut between two frames, in the audio between them,
ends FFmpeg's demuxing silently: measured on 15-20% of random cuts of the shared real clips with sound), a
Matroska file that ends before its Segment's stated size, a transport stream that ends inside a packet. Decoding
stops before the damaged frame (a decoder would return it half grey or smeared); the frames before are kept.

:class:`VideoWriter` writes H.264 mp4s (MPEG-4 part 2 where the FFmpeg build has no libx264) fast-start: the index
first, through the muxer's ``movflags=+faststart``, so a copy cut short still decodes up to where it ends; written
to a temp file and renamed (:mod:`pitchcal._io`).
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import cv2
import numpy as np

from pitchcal._io import commit, temp_beside

log = logging.getLogger(__name__)

__all__ = [
    "VideoError",
    "VideoInfo",
    "VideoReader",
    "VideoWriter",
    "h264_encoder",
    "iter_video",
    "probe_video",
]

BOXED_FORMATS = ("mov", "mp4")
"""FFmpeg demuxer names of ISO base media files (mp4, mov): top-level boxes with their sizes in their headers."""

_ERRORS = (av.FFmpegError, OSError, ValueError, EOFError)

TICK = Fraction(1, 60000)
"""The time base of written mp4s: whole ticks for 24, 25, 30, 50, 60 and 30000/1001 frames/s, and within MPEG-4
part 2's limit of 65535 ticks a second."""


@dataclass
class VideoInfo:
    """What the container says about a video before decoding it.

    Attributes:
        frame_count: the header's frame count (0 when it has none): an estimate, not the frames decoded.
        fps: the average frame rate (frames / duration; a variable-rate video's mean).
        format, codec: FFmpeg's names of the container and of the video codec.
        boxed: an ISO base media file (mp4, mov): one that ends inside a box was cut short.
        size_bytes: the file's size when probed.
    """

    path: str
    fps: float
    frame_count: int
    width: int
    height: int
    format: str = ""
    codec: str = ""
    boxed: bool = False
    size_bytes: int = 0


class VideoError(RuntimeError):
    """The video cannot be opened, holds no video stream, or no frame of it can be decoded."""


def _top_level_boxes(p: Path) -> list[tuple[bytes, int]]:
    """An mp4's top-level boxes as (kind, end offset) from their 8-16 byte headers (empty for other files)."""
    boxes: list[tuple[bytes, int]] = []
    size = p.stat().st_size
    with open(p, "rb") as f:
        off = 0
        while off + 8 <= size and len(boxes) < 100_000:
            f.seek(off)
            n, kind = struct.unpack(">I4s", f.read(8))
            if n == 1:
                head = f.read(8)
                if len(head) < 8:
                    break
                n = struct.unpack(">Q", head)[0]
            if not kind.isalnum() or (n < 8 and n != 0):
                break
            off = size if n == 0 else off + n  # size 0: the box runs to the end of the file
            boxes.append((kind, off))
    return boxes if boxes[:1] and boxes[0][0] == b"ftyp" else []


def _cut_box(p: Path) -> str | None:
    """The kind of an mp4's last top-level box when the file ends inside it (the file was cut short), else None."""
    try:
        boxes = _top_level_boxes(p)
        size = p.stat().st_size
    except (OSError, struct.error):
        return None
    if boxes and boxes[-1][1] > size:
        return boxes[-1][0].decode("ascii", "replace")
    return None


def _vint(f: Any) -> tuple[int, bool]:
    """An EBML variable-size integer from ``f``: (value, all value bits set: an "unknown size")."""
    first = f.read(1)
    if not first or first[0] == 0:
        raise ValueError("not an EBML number")
    n = 9 - first[0].bit_length()  # length from the leading zeros
    rest = f.read(n - 1)
    if len(rest) < n - 1:
        raise ValueError("cut inside an EBML number")
    value = first[0] & (0xFF >> n)
    for b in rest:
        value = (value << 8) | b
    return value, value == (1 << (7 * n)) - 1


def _cut_segment(p: Path) -> bool:
    """A Matroska/WebM file that ends before its Segment's stated size (a live recording's unknown size: no)."""
    try:
        size = p.stat().st_size
        with open(p, "rb") as f:
            if f.read(4) != b"\x1a\x45\xdf\xa3":
                return False
            n, _ = _vint(f)
            f.seek(n, 1)
            if f.read(4) != b"\x18\x53\x80\x67":
                return False
            n, unknown = _vint(f)
            return not unknown and f.tell() + n > size
    except (OSError, ValueError):
        return False


TS_PACKET_SIZES = (188, 192, 204)
"""MPEG-TS packet sizes (plain, M2TS with a 4-byte time code, DVB with FEC): a whole file holds whole packets."""


def _cut_reason(p: Path, fmt: str) -> str | None:
    """Where a container says how long it is: the sentence that says it was cut short, else None."""
    names = fmt.split(",")
    if any(k in names for k in BOXED_FORMATS):
        box = _cut_box(p)
        return None if box is None else f"the file ends inside its {box} box (cut short)"
    if "matroska" in names or "webm" in names:
        return "the file ends before its Segment's stated size (cut short)" if _cut_segment(p) else None
    if "mpegts" in names:
        size = p.stat().st_size
        if all(size % k for k in TS_PACKET_SIZES):
            return "the file ends inside a transport-stream packet (cut short)"
    return None


def _unopenable_reason(p: Path, why: str) -> str:
    """Why no frame of ``p`` can be located: clearer messages for an mp4 cut short or written without an index."""
    try:
        kinds = [k for k, _ in _top_level_boxes(p)]
    except (OSError, struct.error):
        kinds = []
    if p.stat().st_size == 0:
        return f"cannot open video {p}: the file is empty"
    if kinds and b"mdat" in kinds and b"moov" not in kinds:
        return (
            f"cannot open video {p}: the mp4 has no index (moov box); it was cut short and was not written "
            "fast-start, so no frame can be located. pitchcal writes its mp4s fast-start, which keeps the "
            "complete frames of a cut file decodable"
        )
    cut = _cut_box(p)
    if cut is not None:
        return f"cannot open video {p}: the mp4 ends inside its {cut} box (the file was cut short): {why}"
    if _cut_segment(p):
        return f"cannot open video {p}: the file ends before its Segment's stated size (cut short): {why}"
    return f"cannot open video {p}: {why}"


def _open(p: Path) -> Any:
    """The opened container of ``p``, with a video stream; :class:`VideoError` otherwise."""
    if not p.is_file():
        raise VideoError(f"no such file: {p}")
    try:
        container = av.open(str(p), "r")
    except _ERRORS as e:
        raise VideoError(_unopenable_reason(p, f"not a video, or a codec FFmpeg lacks ({e})")) from None
    if not container.streams.video:
        container.close()
        raise VideoError(_unopenable_reason(p, "it holds no video stream"))
    return container


def _info(p: Path, container: Any) -> VideoInfo:
    s = container.streams.video[0]
    cc = s.codec_context
    if cc is None:  # a video stream FFmpeg has no decoder for (seen on a corrupt Matroska file)
        raise VideoError(_unopenable_reason(p, "its video stream has no codec FFmpeg can decode"))
    rate = s.average_rate or s.guessed_rate or s.base_rate
    fmt = container.format.name or ""
    return VideoInfo(str(p), float(rate) if rate else 0.0, int(s.frames or 0), int(cc.width or 0),
                     int(cc.height or 0), fmt, cc.name or "", any(k in fmt.split(",") for k in BOXED_FORMATS),
                     p.stat().st_size)  # fmt: skip


def probe_video(path: str | Path) -> VideoInfo:
    """Open a video and read its header. Raises :class:`VideoError` when FFmpeg cannot open it."""
    p = Path(path)
    container = _open(p)
    try:
        info = _info(p, container)
    finally:
        container.close()
    if info.width <= 0 or info.height <= 0:
        raise VideoError(_unopenable_reason(p, "it reports no frame size"))
    return info


class VideoReader:
    """Decode a video once, frame by frame, and say afterwards whether its data ended cleanly.

    After :meth:`frames` is exhausted: ``decoded`` holds the frames decoded (in presentation order; frames an
    edit list hides not counted) and ``damage`` None for a file that ended cleanly, else what was wrong (the file
    cut short, a read or decode error) in one sentence. The header's frame count plays no part in it for an mp4.
    Frame ``index`` counts decoded frames from 0; ``timestamp_s`` is the frame's presentation time from the
    stream's start (variable frame rates keep their real times).
    """

    def __init__(self, path: str | Path, info: VideoInfo | None = None) -> None:
        self.path = Path(path)
        self.info = info if info is not None else probe_video(self.path)
        self.decoded = 0
        self.damage: str | None = None
        self._next_pts: tuple[int, int] | None = None  # where the last frame shown ends, and its duration

    @property
    def truncated(self) -> bool:
        return self.damage is not None

    def frames(self, every: int = 1) -> Iterator[tuple[int, float, np.ndarray]]:
        """``(index, timestamp_s, BGR (H, W, 3) uint8)`` for every ``every``-th frame; the others are decoded
        (the codec needs them) but not converted. Raises :class:`VideoError` when no frame can be decoded."""
        self.decoded, self.damage = 0, None
        container = _open(self.path)
        try:
            s = container.streams.video[0]
            s.thread_type = "AUTO"
            start = s.start_time or 0
            for frame in self._decoded(container, s):
                idx = self.decoded
                self.decoded += 1
                if idx % every == 0:
                    yield idx, self._timestamp(frame, s, start, idx), frame.to_ndarray(format="bgr24")
        finally:
            container.close()
        if self.decoded == 0:
            raise VideoError(
                _unopenable_reason(self.path, f"no frame can be decoded ({self.damage or 'no data'})")
            )

    def _timestamp(self, frame: Any, s: Any, start: int, idx: int) -> float:
        if frame.pts is None or s.time_base is None:
            return idx / self.info.fps if self.info.fps > 0 else 0.0
        return float((frame.pts - start) * s.time_base)

    def _decoded(self, container: Any, s: Any) -> Iterator[Any]:
        """The decoded frames in presentation order, stopping before the first damaged packet (``damage``).

        A transport stream known to be cut short (:func:`_cut_reason`) has its last packet held back: its demuxer
        returns the part the file holds unflagged, which decodes damaged (measured on 29 of 30 random cuts;
        Matroska's drops it: 0 of 30).

        After damage, the decoder's last frames stop at a gap in presentation order: with B-frames a cut can leave
        a later reference frame decodable while frames shown before it were never stored (an mp4 cut after frame
        4's data, before frames 1 and 3's, decoded as 0, 2, 4)."""
        self._next_pts = None
        cut = _cut_reason(self.path, self.info.format)  # an mp4's is reported after the flush (_check_end)
        hold = cut is not None and "mpegts" in self.info.format.split(",")
        last_end, stop_pts, held = -1, None, None
        for pkt in self._packets(container, s):
            if pkt.is_corrupt:
                self.damage = "the data of a frame is cut short or corrupt"
                stop_pts = pkt.pts
                break
            if pkt.pos is not None and pkt.pos >= 0:
                last_end = max(last_end, pkt.pos + pkt.size)
            pkt, held = (held, pkt) if hold else (pkt, None)
            if pkt is None:
                continue
            try:
                for frame in s.codec_context.decode(pkt):
                    self._shown(frame)
                    yield frame
            except _ERRORS as e:
                self.damage = f"decoding failed ({e})"
                stop_pts = pkt.pts
                break
        if held is not None and self.damage is None:
            stop_pts = held.pts
        if not self.info.boxed:
            self.damage = self.damage or cut
        # an mp4 whose data ends inside a box is cut too, though its packets all read clean
        yield from self._flush(s, stop_pts, self.damage is not None or cut is not None)
        self._check_end(last_end, cut)
        if self.damage is not None:
            self.damage = f"{self.damage}; the {self.decoded} frames before it are kept"

    def _packets(self, container: Any, s: Any) -> Iterator[Any]:
        """The demuxed packets of ``s`` up to the end or a read error (``damage``)."""
        it = container.demux(s)
        while True:
            try:
                pkt = next(it)
            except StopIteration:
                return
            except _ERRORS as e:
                self.damage = f"reading failed ({e})"
                return
            if pkt.size == 0:  # the demuxer's end
                return
            yield pkt

    def _flush(self, s: Any, stop_pts: int | None, cut_short: bool) -> Iterator[Any]:
        """The decoder's last frames; after damage only those shown before the damaged one, and in a file cut short
        (``cut_short``) only those before the first gap (a frame more than half a frame's duration later than the
        previous one's end: frames are missing)."""
        try:
            for frame in s.codec_context.decode(None):
                if stop_pts is not None and frame.pts is not None and frame.pts >= stop_pts:
                    break
                if cut_short and self._after_gap(frame):
                    break
                self._shown(frame)
                yield frame
        except _ERRORS as e:
            self.damage = self.damage or f"decoding failed ({e})"

    def _shown(self, frame: Any) -> None:
        """Note where ``frame`` ends in presentation order (its pts plus its duration), when both are known."""
        pts, dur = frame.pts, getattr(frame, "duration", None)
        self._next_pts = (pts + dur, dur) if pts is not None and dur else None

    def _after_gap(self, frame: Any) -> bool:
        if self._next_pts is None or frame.pts is None:
            return False
        end, dur = self._next_pts
        return bool(frame.pts - end > dur // 2)

    def _check_end(self, last_end: int, cut: str | None) -> None:
        """A clean end that is still a cut: an mp4 that ends inside a box (between two frames' data: ``cut``,
        :func:`_cut_reason`), or, for containers that state no size (not mp4, Matroska, MPEG-TS), data short of the
        header's count that runs to the file's last byte (a whole file ends with its index or trailer, as an avi
        does)."""
        if self.damage is not None:
            return
        info = self.info
        if info.boxed:
            self.damage = cut
        elif 0 < self.decoded < info.frame_count and last_end >= self.path.stat().st_size:
            self.damage = (f"the file ends inside its data, short of the {info.frame_count} frames its header "
                           "announces")  # fmt: skip


def iter_video(
    path: str | Path, every: int = 1, info: VideoInfo | None = None
) -> Iterator[tuple[int, float, np.ndarray]]:
    """Decode a video: ``(index, timestamp_s, frame BGR (H, W, 3))`` for every ``every``-th frame, stopping
    before damage (a :class:`VideoReader`; use one directly to learn what stopped it)."""
    yield from VideoReader(path, info).frames(every)


def h264_encoder() -> str:
    """``libx264`` where this FFmpeg build has it, else ``mpeg4`` (MPEG-4 part 2, in every build)."""
    try:
        av.codec.Codec("libx264", "w")
    except _ERRORS:
        return "mpeg4"
    return "libx264"


class VideoWriter:
    """An mp4 writer: H.264 (or MPEG-4 part 2, :func:`h264_encoder`) to a temp file, fast-start through the
    muxer, renamed on :meth:`close`.

    Fast-start (the index before the media data) keeps a copy that gets cut short decodable up to where it ends;
    the rename makes the output atomic (:mod:`pitchcal._io`); :meth:`abort` removes the temp file. Frames of
    another size are resized to ``size_wh``; an odd side is padded by one pixel (4:2:0 needs even sides).
    """

    def __init__(self, path: str | Path, fps: float, size_wh: tuple[int, int], crf: int = 18) -> None:
        self.path = Path(path)
        self.tmp = temp_beside(self.path, suffix=".tmp.mp4")
        self.size_wh = (int(size_wh[0]), int(size_wh[1]))
        self._even = (self.size_wh[0] + self.size_wh[0] % 2, self.size_wh[1] + self.size_wh[1] % 2)
        self.rate = Fraction(float(fps) if fps and fps > 0 else 25.0).limit_denominator(1001)
        self.codec = h264_encoder()
        self._last_pts = -1
        self._s: Any = None
        try:
            self._c = av.open(str(self.tmp), "w", format="mp4", options={"movflags": "+faststart"})
            s: Any = self._c.add_stream(self.codec, rate=self.rate)
            s.width, s.height = self._even
            s.pix_fmt = "yuv420p"
            s.codec_context.time_base = s.time_base = TICK  # the frames' own times, finer than the rate
            if self.codec == "libx264":
                s.options = {"crf": str(crf), "preset": "veryfast"}
            else:  # no constant-quality mode is set here: 0.3 bits a pixel
                s.bit_rate = int(0.3 * self._even[0] * self._even[1] * float(self.rate))
            self._s = s
        except _ERRORS as e:
            self.tmp.unlink(missing_ok=True)
            raise VideoError(f"cannot write video {self.path}: {e}") from None

    def write(self, frame: np.ndarray, timestamp_s: float | None = None) -> None:
        """One BGR (H, W, 3) uint8 frame, at ``timestamp_s`` (a variable-rate source keeps its timing, to 1/60000 s)
        or one frame (at ``fps``) after the previous one."""
        if (frame.shape[1], frame.shape[0]) != self.size_wh:
            frame = cv2.resize(frame, self.size_wh, interpolation=cv2.INTER_AREA)
        if self._even != self.size_wh:
            pad_r, pad_b = self._even[0] - self.size_wh[0], self._even[1] - self.size_wh[1]
            frame = cv2.copyMakeBorder(frame, 0, pad_b, 0, pad_r, cv2.BORDER_REPLICATE)
        vf = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="bgr24")
        step = 1 / (self.rate * TICK)  # ticks a frame at the nominal rate
        nxt = self._last_pts + max(1, int(round(step))) if self._last_pts >= 0 else 0
        at = nxt if timestamp_s is None else int(round(timestamp_s / TICK))
        self._last_pts = vf.pts = max(at, self._last_pts + 1)
        vf.time_base = TICK
        self._c.mux(self._s.encode(vf))

    def close(self) -> None:
        """Flush the encoder, write the index first and rename the file into place."""
        try:
            self._c.mux(self._s.encode(None))
            self._c.close()
        except BaseException:
            self.tmp.unlink(missing_ok=True)
            raise
        commit(self.tmp, self.path)

    def abort(self) -> None:
        """Drop the file (an error while writing: no half video is left)."""
        try:
            self._c.close()
        except _ERRORS:
            pass
        self.tmp.unlink(missing_ok=True)
