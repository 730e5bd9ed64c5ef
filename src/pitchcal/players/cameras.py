"""The cameras that pixels are projected with: one camera file, or a video's ``cameras.jsonl`` with its gaps filled.

Reading checks what is easy to get wrong without noticing: a summary.json or the video itself given for the
cameras, another video's cameras (the video fingerprint the records carry against ``--video``), and cameras made
for another image size (the caller rescales them with ``image_wh``).
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pitchcal._io import iter_jsonl
from pitchcal.camera import Camera, CameraFormatError
from pitchcal.players.detections import PlayersInputError
from pitchcal.video.interpolate import MAX_GAP, interpolate_cameras

log = logging.getLogger(__name__)

__all__ = ["CameraSeries", "check_same_video", "load_camera", "load_cameras", "video_fingerprint"]

VIDEO_SUFFIXES = {".mp4", ".mov", ".mkv", ".avi", ".ts", ".webm", ".m4v", ".mpg", ".mpeg", ".mts"}


@dataclass
class CameraSeries:
    """Cameras per video frame (0-based), with the frames between calibrated ones interpolated.

    Attributes:
        cameras: frame -> camera (None: the frame is known to have none). sources: frame -> ``"measured"``,
            ``"filled"``, ``"interpolated"`` or ``"none"``. fingerprint: the video the cameras were made from
            (``{"path", "size_bytes", "frames", "frame_wh"}``, any of them may be missing), or None.
        image_wh: the cameras' image size. interpolated: frames added by interpolation. max_gap: the longest
            gap (frames) that was filled.
    """

    cameras: dict[int, Camera | None]
    sources: dict[int, str] = field(default_factory=dict)
    fingerprint: dict[str, Any] | None = None
    image_wh: tuple[int, int] | None = None
    interpolated: int = 0
    max_gap: int = MAX_GAP

    def get(self, frame: int) -> Camera | None:
        return self.cameras.get(frame)

    def source(self, frame: int) -> str:
        return self.sources.get(frame, "missing") if frame in self.cameras else "missing"

    @property
    def frame_range(self) -> tuple[int, int] | None:
        return (min(self.cameras), max(self.cameras)) if self.cameras else None

    def rescaled(self, image_wh: tuple[int, int]) -> CameraSeries:
        """The same cameras for pixels of another image size."""
        src = self.image_wh
        cams = {f: (None if c is None else c.rescaled(image_wh, src)) for f, c in self.cameras.items()}
        return CameraSeries(cams, self.sources, self.fingerprint, image_wh, self.interpolated, self.max_gap)


def load_camera(path: str | Path) -> Camera:
    """One SoccerNet camera JSON; a cameras.jsonl or a video is refused with what to give instead."""
    p = Path(path)
    _refuse_video(p)
    if p.suffix.lower() == ".jsonl":
        raise PlayersInputError(f"{p} is a cameras.jsonl (one camera per frame): give it with --cameras")
    try:
        return Camera.from_json(p)
    except (OSError, CameraFormatError, UnicodeDecodeError, ValueError) as e:
        raise PlayersInputError(f"cannot read camera {p}: {e}") from None


def _refuse_video(p: Path) -> None:
    if not p.exists():
        raise PlayersInputError(f"no such file: {p}")
    head = b""
    if p.is_file():
        with open(p, "rb") as f:
            head = f.read(12)  # a video's container signature; never the whole (possibly huge) file
    if p.suffix.lower() in VIDEO_SUFFIXES or head[4:8] == b"ftyp":
        raise PlayersInputError(
            f"{p} is a video, not cameras: run `pitchcal video {p} --out DIR` and give DIR/cameras.jsonl"
        )


def _records(p: Path) -> list[dict[str, Any]]:
    """The JSON objects of a cameras.jsonl (lines that are no camera record are passed over with a warning); a
    file with none (a summary.json, a single camera, a file that is not JSON Lines) is refused with what it is."""
    recs, bad = [], 0
    for _n, rec, _why in iter_jsonl(p):
        if isinstance(rec, dict) and "index" in rec:
            recs.append(rec)
        else:
            bad += 1
    if not recs:
        _refuse_other_file(p)
        raise PlayersInputError(f"{p} has no camera records (lines with an index): not a cameras.jsonl")
    if bad:
        log.warning("%s: %d lines are not camera records; skipped", p, bad)
    return recs


def _refuse_other_file(p: Path) -> None:
    """A file without camera records that is something else users give by mistake: say which."""
    try:
        stripped = p.read_bytes().decode("utf-8").strip()
    except UnicodeDecodeError:
        raise PlayersInputError(f"{p} is not a cameras.jsonl (not text)") from None
    try:
        whole = json.loads(stripped)
    except json.JSONDecodeError:
        return
    if isinstance(whole, dict) and "index" not in whole:
        if "frames_processed" in whole or "shots" in whole:
            raise PlayersInputError(f"{p} is a run's summary: give the cameras.jsonl beside it")
        raise PlayersInputError(f"{p} is a single camera, not a cameras.jsonl: give it with --camera")


def _fingerprint(recs: list[dict[str, Any]], p: Path) -> dict[str, Any] | None:
    """The video fingerprint, from the records or the summary.json beside them (read tolerantly)."""
    for r in recs:
        v = r.get("video")
        if isinstance(v, dict):
            return v
    summ = p.parent / "summary.json"
    if summ.is_file():
        try:
            v = json.loads(summ.read_text()).get("video")
        except (OSError, ValueError, AttributeError):
            v = None
        if isinstance(v, dict):
            return v
    return None


def _wh(v: Any) -> tuple[int, int] | None:
    try:
        w, h = (int(x) for x in v)
    except (TypeError, ValueError):
        return None
    return (w, h) if w > 1 and h > 1 else None


def load_cameras(path: str | Path, max_gap: int = MAX_GAP) -> CameraSeries:
    """A ``cameras.jsonl`` of ``pitchcal video`` (or its folder) -> :class:`CameraSeries`, frames between two
    cameras of one shot up to ``max_gap`` frames apart interpolated (0: none)."""
    p = Path(path)
    if p.is_dir():
        p = p / "cameras.jsonl"
    _refuse_video(p)
    recs = _records(p)
    entries: dict[int, tuple[Camera | None, dict[str, Any]]] = {}
    for n, rec in enumerate(recs, 1):
        try:
            idx = int(rec["index"])
            cam = rec.get("camera")
            entries[idx] = (None if cam is None else Camera.from_dict(cam), rec)
        except (TypeError, ValueError, KeyError, CameraFormatError) as e:
            raise PlayersInputError(f"{p} record {n}: not a camera record ({e})") from None
    filled = interpolate_cameras(entries, max_gap) if max_gap > 1 else entries
    cams = {f: c for f, (c, _r) in filled.items()}
    sources = {
        f: str(r.get("source") or ("measured" if c is not None else "none")) for f, (c, r) in filled.items()
    }
    fp = _fingerprint(recs, p)
    wh = _wh(fp.get("frame_wh")) if fp else None
    if wh is None:
        first = next((c for c in cams.values() if c is not None), None)
        wh = first.image_wh if first is not None else None
    return CameraSeries(cams, sources, fp, wh, len(filled) - len(entries), max_gap)


def video_fingerprint(video: str | Path) -> dict[str, Any]:
    """What identifies a video file cheaply: ``{"path", "size_bytes", "frames", "frame_wh", "fps"}`` (frames and
    frame size from its header; left out when it cannot be opened)."""
    v = Path(video)
    facts: dict[str, Any] = {"path": v.name, "size_bytes": os.path.getsize(v)}
    try:
        from pitchcal.video import probe_video

        info = probe_video(v)
    except Exception as e:  # noqa: BLE001 - any decoder failure: keep what is known
        log.debug("cannot probe %s: %s", v, e)
        return facts
    facts["frames"] = int(info.frame_count) if info.frame_count > 0 else None
    facts["frame_wh"] = [int(info.width), int(info.height)]
    facts["fps"] = round(float(info.fps), 4) if info.fps else None
    return facts


def check_same_video(series: CameraSeries, video: str | Path) -> str | None:
    """Refuse cameras made from another video than ``video`` (size, frame count, frame size of the fingerprint).

    Returns a warning when the cameras carry no fingerprint (nothing to compare), else None."""
    v = Path(video)
    if not v.is_file():
        raise PlayersInputError(f"no such file: {v}")
    fp: Mapping[str, Any] | None = series.fingerprint
    if not fp:
        return "the cameras carry no video fingerprint (made by an older pitchcal): not checked against the video"
    facts = video_fingerprint(v)
    for key, what in (("size_bytes", "bytes"), ("frames", "frames"), ("frame_wh", "frame size")):
        a, b = fp.get(key), facts.get(key)
        if a is None or b is None:
            continue
        if (list(a) if isinstance(a, list | tuple) else a) != b:
            raise PlayersInputError(
                f"the cameras were made from another video ({fp.get('path', '?')}: {what} {a}; {v}: {b}); give "
                "the video they were made from, or leave out --video to skip this check"
            )
    return None
