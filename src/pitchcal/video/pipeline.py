"""The resumable video run: decode, calibrate per frame, stabilise, check by the images, write the files."""

from __future__ import annotations

import functools
import json
import logging
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

import numpy as np
import numpy.typing as npt

from pitchcal._io import atomic_write
from pitchcal.run import batched, ordered_map
from pitchcal.video.check import check_with_images
from pitchcal.video.config import VideoConfig
from pitchcal.video.cuts import frame_signature
from pitchcal.video.follow import FollowConfig, KeyframeDetector
from pitchcal.video.io import VideoError, VideoInfo, iter_video, probe_video
from pitchcal.video.overlay import write_overlay_video
from pitchcal.video.records import FrameCalibration, Shot, StableFrame
from pitchcal.video.shots import stabilise
from pitchcal.video.timeline import write_timeline

log = logging.getLogger(__name__)

__all__ = ["Detector", "RAW_NAME", "VideoSummary", "process_video"]


Detector = Callable[[list[np.ndarray]], list[FrameCalibration]]
"""Calibrates a batch of BGR frames; returns one result per frame (index/timestamp are set by the caller)."""


@dataclass
class VideoSummary:
    """What :func:`process_video` did (written as ``summary.json``)."""

    input: str
    frames_decoded: int = 0
    frames_header: int = 0
    frames_processed: int = 0
    frames_resumed: int = 0
    every: int = 1
    fps: float = 0.0
    image_wh: tuple[int, int] = (0, 0)
    truncated: bool = False
    error: str | None = None
    with_camera_per_frame: int = 0
    with_camera: int = 0
    filled: int = 0
    shots: list[dict[str, Any]] = field(default_factory=list)
    reasons: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0
    frames_per_second: float = 0.0
    smoothed: bool = True
    config: dict[str, Any] = field(default_factory=dict)
    image_check: dict[str, Any] | None = None
    keyframes: dict[str, int] | None = None

    def to_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["image_wh"] = list(self.image_wh)
        return d


RAW_NAME = "raw.jsonl"


def _load_raw(path: Path, meta: dict[str, Any]) -> tuple[dict[int, FrameCalibration], dict[int, list[float]]]:
    """Results and signatures of an interrupted run (only when its meta line matches ours)."""
    results: dict[int, FrameCalibration] = {}
    sigs: dict[int, list[float]] = {}
    if not path.exists():
        return results, sigs
    lines = path.read_text().splitlines()
    if not lines:
        return results, sigs
    try:
        head = json.loads(lines[0])
    except json.JSONDecodeError:
        return results, sigs
    if head.get("meta") != meta:
        log.warning("%s belongs to another run (%s); starting again", path, head.get("meta"))
        return results, sigs
    for line in lines[1:]:
        try:
            rec = json.loads(line)
            r = FrameCalibration.from_record(rec)
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            continue  # a line cut by the interruption
        results[r.index] = r
        sigs[r.index] = rec.get("signature")
    return results, sigs


def process_video(
    input_path: str | Path,
    out_dir: str | Path,
    detect: Detector,
    config: VideoConfig = VideoConfig(),
    every: int = 1,
    batch: int = 8,
    overlay: bool = False,
    progress: Callable[[int, int | None], None] | None = None,
    run_key: str = "",
    workers: int = 1,
    keyframes: FollowConfig | None = None,
) -> VideoSummary:
    """Calibrate a video frame by frame, stabilise the cameras and write ``cameras.jsonl`` and ``summary.json``.

    Per-frame results are appended to ``out_dir/raw.jsonl`` as batches finish, so an interrupted run resumes
    where it stopped (frames already there are not calibrated again). A video that stops decoding early is
    reported (``truncated``) and everything decoded is kept. With ``overlay``, ``overlay.mp4`` shows the
    stabilised pitch on each processed frame.

    Args:
        input_path: the video. out_dir: output folder. detect: the per-frame calibrator (a batch of BGR frames ->
            results). every: process every N-th frame. batch: frames per detector call. progress: called with
            (frames processed, expected total or None) after each batch. run_key: what the per-frame results
            depend on (the weights, the Calibrator's settings, the version: ``pitchcal calibrate``'s
            :func:`~pitchcal.cli.inference_cmd.run_key`); a resumed run reuses ``raw.jsonl`` only when it
            matches, with the input, its size and ``every``. workers: batches in flight (:func:`pitchcal.run.ordered_map`): above 1, ``detect`` runs in
            that many threads (it must allow it, as :class:`pitchcal.inference.Calibrator` does) while this
            thread decodes the next frames and writes the results in frame order; the files are the same.
        keyframes: run ``detect`` on keyframes only and follow the camera on the marking pixels in between
            (:class:`pitchcal.video.follow.KeyframeDetector`; None or ``every`` 1: every frame). The frames are
            then calibrated one batch at a time, in order.

    Returns:
        The summary (also written to ``summary.json``).
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = VideoSummary(
        input=str(input_path), every=every, smoothed=config.smooth, config=dict(config.__dict__)
    )
    info = _probe(input_path, out, summary)
    st = os.stat(input_path)
    # the run key is "detector" in raw.jsonl's meta line (its name since the first version: old runs resume)
    meta = {"input": os.path.abspath(input_path), "size": st.st_size, "every": every, "detector": run_key}
    follower = None
    if keyframes is not None and keyframes.every > 1:
        follower = KeyframeDetector(detect, keyframes)
        detect, workers = follower, 1  # stateful: the frames in order, one batch at a time
        meta["keyframes"] = dict(keyframes.__dict__)
    raw = _RawLog.open(out / RAW_NAME, meta)
    summary.frames_resumed = len(raw.results)
    order, decoded = _calibrate_frames(input_path, info, every, batch, detect, raw, workers, progress)
    summary.frames_decoded = decoded
    if follower is not None:
        summary.keyframes = {"model": follower.keyframes, "followed": follower.followed}
    _note_truncation(summary, info, decoded, every, len(order))
    results = [raw.results[i] for i in order if i in raw.results]
    sig_arr = np.array([raw.signatures[i] for i in order if i in raw.results], dtype=np.float64) if results else None
    summary.frames_processed = len(results)
    frames, shots = _stabilise_and_check(input_path, info, every, results, sig_arr, config, summary)
    atomic_write(out / "cameras.jsonl", "".join(json.dumps(f.to_record()) + "\n" for f in frames))
    _count(summary, results, frames, shots, order)
    if overlay and frames:
        write_overlay_video(
            input_path, out / "overlay.mp4", frames, every, info.fps / every if info.fps else 25.0
        )
    summary.seconds = time.perf_counter() - t0
    new = summary.frames_processed - summary.frames_resumed
    summary.frames_per_second = new / summary.seconds if summary.seconds > 0 else 0.0
    atomic_write(out / "summary.json", json.dumps(summary.to_dict(), indent=2))
    if frames:  # after the timing: frames_per_second is the calibration's and the stabiliser's
        write_timeline(out / "timeline.png", frames, results, shots, summary.image_wh, info.fps / every)
    return summary


def _probe(input_path: str | Path, out: Path, summary: VideoSummary) -> VideoInfo:
    """The video's header into ``summary``; a video OpenCV cannot open still gets a summary.json (its error)."""
    try:
        info = probe_video(input_path)
    except VideoError as e:
        summary.error = str(e)
        atomic_write(out / "summary.json", json.dumps(summary.to_dict(), indent=2))
        raise
    summary.fps, summary.frames_header, summary.image_wh = (
        info.fps,
        info.frame_count,
        (info.width, info.height),
    )
    return info


@dataclass
class _RawLog:
    """``raw.jsonl``: a meta line (what the results depend on), then one line per calibrated frame (its result
    and signature), appended and flushed to disk batch by batch, so that an interrupted run resumes."""

    path: Path
    results: dict[int, FrameCalibration]
    signatures: dict[int, list[float]]

    @classmethod
    def open(cls, path: Path, meta: dict[str, Any]) -> _RawLog:
        """The frames of an interrupted run with the same ``meta``; a new log (the meta line only) otherwise."""
        results, sigs = _load_raw(path, meta)
        if not results:
            atomic_write(path, json.dumps({"meta": meta}) + "\n")
        return cls(path, results, sigs)

    def has(self, index: int) -> bool:
        return index in self.results and self.signatures.get(index) is not None

    def append(self, raw: IO[str], result: FrameCalibration, image: np.ndarray) -> None:
        self.results[result.index] = result
        sig = frame_signature(image)
        self.signatures[result.index] = [round(float(v), 5) for v in sig]
        raw.write(json.dumps({**result.to_record(), "signature": self.signatures[result.index]}) + "\n")


Pending = list[tuple[int, float, np.ndarray]]
"""A batch of decoded frames: (index, timestamp s, BGR image)."""


def _calibrate_frames(
    input_path: str | Path,
    info: VideoInfo,
    every: int,
    batch: int,
    detect: Detector,
    raw: _RawLog,
    workers: int,
    progress: Callable[[int, int | None], None] | None,
) -> tuple[list[int], int]:
    """Decode every ``every``-th frame and calibrate those not in ``raw`` yet, ``batch`` at a time, ``workers``
    batches in flight; the results go to ``raw.jsonl`` in frame order.

    Returns:
        (the indices of the decoded sampled frames, in order; the frames decoded up to the last one read).
    """
    expected = (info.frame_count + every - 1) // every if info.frame_count > 0 else None
    order: list[int] = []
    decoded = 0

    def fresh() -> Iterator[tuple[int, float, np.ndarray]]:
        """The decoded frames not in ``raw`` yet (every decoded frame counts in ``order`` and ``decoded``)."""
        nonlocal decoded
        for idx, ts, img in iter_video(input_path, every, info):
            decoded = idx + 1
            order.append(idx)
            if not raw.has(idx):
                yield idx, ts, img

    with open(raw.path, "a") as f:
        for pending, res in ordered_map(functools.partial(_detect_batch, detect), batched(fresh(), batch), workers):
            for (idx, ts, img), r in zip(pending, res, strict=True):
                raw.append(f, replace(r, index=idx, timestamp=ts), img)
            f.flush()
            os.fsync(f.fileno())
            if progress is not None:
                progress(len(raw.results), expected)
    return order, decoded


def _detect_batch(detect: Detector, pending: Pending) -> tuple[Pending, list[FrameCalibration]]:
    """``detect`` on one batch; a batch it fails on (or answers with the wrong count) gets ``UNEXPECTED``
    results instead of ending the video."""
    try:
        res = detect([p[2] for p in pending])
    except Exception as e:  # noqa: BLE001 - one failing batch must not lose the video
        log.exception("detector failed on frames %d..%d", pending[0][0], pending[-1][0])
        res = [
            FrameCalibration(p[0], None, 0.0, None, f"UNEXPECTED: {type(e).__name__}: {e}") for p in pending
        ]
    if len(res) != len(pending):
        log.error("detector returned %d results for %d frames", len(res), len(pending))
        res = [FrameCalibration(p[0], None, 0.0, None, "UNEXPECTED: detector result count") for p in pending]
    return pending, res


def _note_truncation(summary: VideoSummary, info: VideoInfo, decoded: int, every: int, n_frames: int) -> None:
    """Mark ``summary`` truncated when the mp4's index lists fewer complete frames than its header, or when
    decoding stopped before the header's count (``decoded``: frames up to the last one read)."""
    seen = decoded  # with --every, up to the last sampled one
    complete = info.complete_frames
    if complete is not None and complete < info.frame_count:
        summary.truncated = True
        summary.error = (
            f"truncated video: the file holds the data of {complete} of its {info.frame_count} frames; "
            f"decoded {n_frames} processed frames up to frame {max(seen - 1, 0)}, and kept them"
        )
    elif info.frame_count > 0 and seen + every - 1 < info.frame_count:
        summary.truncated = True
        summary.error = (
            f"decoding stopped at frame {seen} of {info.frame_count} (truncated or corrupt video); "
            "the frames decoded before are kept"
        )
    if summary.truncated:
        log.warning("%s: %s", summary.input, summary.error)


def _stabilise_and_check(
    input_path: str | Path,
    info: VideoInfo,
    every: int,
    results: list[FrameCalibration],
    signatures: npt.NDArray[np.float64] | None,
    config: VideoConfig,
    summary: VideoSummary,
) -> tuple[list[StableFrame], list[Shot]]:
    """Stabilise the frames, then (``check_images``, when smoothing) judge them by the decoded images again."""
    wh = (info.width, info.height)
    frames, shots = stabilise(results, signatures, wh, config) if results else ([], [])
    if config.check_images and config.smooth and frames:
        decoded_again = ((idx, img) for idx, _, img in iter_video(input_path, every, info))
        frames, checked = check_with_images(frames, results, decoded_again, wh)
        summary.image_check = checked.to_dict()
        for s in shots:
            if s.id in checked.parameter_shots:
                s.smoothing = "parameters: that track fits the markings better than the ground track"
    else:
        frames = [replace(f, alternative=None) for f in frames]
    for s in shots:
        if s.smoothing == "ground":  # the written cameras are free: no shared centre to report
            s.centre, s.fixed_centre = None, False
    return frames, shots


def _count(
    summary: VideoSummary,
    results: list[FrameCalibration],
    frames: list[StableFrame],
    shots: list[Shot],
    order: list[int],
) -> None:
    """The summary's counts: cameras per frame and after stabilising, fills, shots, reasons for no camera."""
    summary.with_camera_per_frame = sum(r.camera is not None for r in results)
    summary.with_camera = sum(f.camera is not None for f in frames)  # after the image check
    summary.filled = sum(f.source == "filled" for f in frames)
    summary.shots = [s.to_dict(order) for s in shots]
    reasons: dict[str, int] = {}
    for r in results:
        if r.camera is None:
            key = (r.reason or "unknown").split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
    summary.reasons = reasons
