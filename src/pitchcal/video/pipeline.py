"""The resumable video run: decode, calibrate per frame, stabilise, check by the images, write the files.

The video is decoded once for the run (one :class:`~pitchcal.video.io.VideoReader` pass): each processed frame is
calibrated, signed (cuts) and its marking evidence kept for the image check (:class:`EvidenceStore`), which runs
once the stabiliser has the whole video. Only ``overlay.mp4`` reads the frames again, to draw on them: keeping
them for it costs more than decoding them again (a JPEG spool of a 1280x720 frame: 2.8-5.8 ms to encode and
5.6-11.9 ms to decode, 131 kB, against 5.0-11.0 ms to decode it from the H.264 video; two runs on this project's
shared 2-core machine).
"""

from __future__ import annotations

import functools
import json
import logging
import os
import time
from collections.abc import Callable, Iterator
from contextlib import nullcontext
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

import numpy as np
import numpy.typing as npt

from pitchcal._io import atomic_write, iter_jsonl, open_append
from pitchcal.evidence import MarkingEvidence
from pitchcal.pipeline.runs import RunKey, digest
from pitchcal.run import batched, bound_heap, one_thread_per_call, ordered_map, read_ahead
from pitchcal.video.check import EvidenceStore, check_evidence
from pitchcal.video.config import VideoConfig
from pitchcal.video.cuts import frame_signature
from pitchcal.video.follow import FollowConfig, KeyframeDetector
from pitchcal.video.io import VideoError, VideoInfo, VideoReader, probe_video
from pitchcal.video.narrow import stabilise_checked
from pitchcal.video.overlay import write_overlay_video
from pitchcal.video.records import FrameCalibration, Shot, StableFrame, takes_evidence, takes_signatures
from pitchcal.video.shots import stabilise
from pitchcal.video.timeline import write_timeline

log = logging.getLogger(__name__)

__all__ = ["Detector", "RAW_NAME", "VideoSummary", "process_video"]


Detector = Callable[[list[np.ndarray]], list[FrameCalibration]]
"""Calibrates a batch of BGR frames; returns one result per frame (index/timestamp are set by the caller). A
detector whose ``takes_evidence`` attribute is true is called as ``detect(frames, evidence)`` with each frame's
marking evidence (:func:`pitchcal.video.check.check_evidence`), which the pipeline makes once per frame for the
image check: the Calibrator's image refinement and the keyframe follower use it instead of making it again; one
whose ``takes_signatures`` is true too (the follower) is called as ``detect(frames, evidence, signatures)`` with
their cut signatures (:func:`pitchcal.video.cuts.frame_signature`, made for ``raw.jsonl`` anyway). One
whose ``concurrent`` attribute is true may be called from two threads at once (the keyframe follower splits its
model calls then)."""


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


def _load_raw(path: Path, key: RunKey) -> tuple[dict[int, FrameCalibration], dict[int, list[float]]]:
    """Results and signatures of an interrupted run (only when ``key`` owns its meta line: the same settings)."""
    results: dict[int, FrameCalibration] = {}
    sigs: dict[int, list[float]] = {}
    if not path.exists():
        return results, sigs
    lines = iter_jsonl(path)  # a corrupt byte spoils its line only
    first = next(lines, None)
    if first is None or first[2] is not None:
        return results, sigs
    meta = first[1].get("meta") if isinstance(first[1], dict) else None
    if not isinstance(meta, dict) or not key.owns(digest(meta)):
        log.warning("%s belongs to another run; starting again", path)
        return results, sigs
    for _n, rec, _why in lines:
        try:
            r = FrameCalibration.from_record(rec)
        except (KeyError, TypeError, ValueError, AttributeError):  # not JSON (None), not an object, incomplete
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
    run_key: RunKey | str = "",
    workers: int = 1,
    keyframes: FollowConfig | None = None,
) -> VideoSummary:
    """Calibrate a video frame by frame, stabilise the cameras and write ``cameras.jsonl`` and ``summary.json``.

    Per-frame results are appended to ``out_dir/raw.jsonl`` as batches finish, so an interrupted run resumes
    where it stopped (frames already there are not calibrated again). A video whose data is cut short or
    corrupt is reported (``truncated``, :class:`~pitchcal.video.io.VideoReader`) and everything decoded before
    the damage is kept; a header that overstates the frames is not damage. With ``overlay``, ``overlay.mp4``
    shows the stabilised pitch on each processed frame.

    Args:
        input_path: the video. out_dir: output folder. detect: the per-frame calibrator (a batch of BGR frames ->
            results). every: process every N-th frame. batch: frames per detector call. progress: called with
            (frames processed, expected total or None) after each batch. run_key: what the per-frame results
            depend on (the weights, the Calibrator's settings, the version: ``pitchcal calibrate``'s
            :func:`~pitchcal.pipeline.runs.run_key`; a string is taken as a key of its own); a resumed run
            reuses ``raw.jsonl`` only when its meta line holds the same, with the input, its size and ``every``. workers: batches in flight (:func:`pitchcal.run.ordered_map`): above 1, ``detect`` runs in
            that many threads (it must allow it, as :class:`pitchcal.Calibrator` does) while this
            thread decodes the next frames and writes the results in frame order; the files are the same.
        keyframes: run ``detect`` on keyframes only and follow the camera on the marking pixels in between
            (:class:`pitchcal.video.follow.KeyframeDetector`; None or ``every`` 1: every frame). The frames are
            then calibrated one batch at a time, in order.

    Returns:
        The summary (also written to ``summary.json``).

    Raises:
        VideoError: the video cannot be opened or no frame of it decodes (``summary.json`` holds the error).
    """
    t0 = time.perf_counter()
    bound_heap()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = VideoSummary(
        input=str(input_path), every=every, smoothed=config.smooth, config=dict(config.__dict__)
    )
    info = _probe(input_path, out, summary)
    st = os.stat(input_path)
    # raw.jsonl's meta line is the run's settings document, the Calibrator's key as "detector" (its name since the
    # first version: old runs resume); the run key is its digest (pipeline.runs)
    calibrator_key = run_key if isinstance(run_key, RunKey) else RunKey(run_key)
    meta = {"input": os.path.abspath(input_path), "size": st.st_size, "every": every, "detector": calibrator_key.value}
    follower = None
    if keyframes is not None and keyframes.every > 1:
        follower = KeyframeDetector(detect, keyframes)
        detect, workers = follower, 1  # stateful: the frames in order, one batch at a time
        meta["keyframes"] = dict(keyframes.__dict__)
    raw = _RawLog.open(out / RAW_NAME, meta, calibrator_key.holding(meta, "detector"))
    summary.frames_resumed = len(raw.results)
    reader = VideoReader(input_path, info)
    with one_thread_per_call(), EvidenceStore(out) if config.check_images and config.smooth else nullcontext() as store:
        try:
            order = _calibrate_frames(reader, every, batch, detect, raw, workers, progress, store,
                                      stateful=follower is not None)
        except VideoError as e:
            summary.error = str(e)
            atomic_write(out / "summary.json", json.dumps(summary.to_dict(), indent=2))
            raise
        summary.frames_decoded = reader.decoded
        if follower is not None:
            summary.keyframes = {"model": follower.keyframes, "followed": follower.followed, "skipped": follower.skipped,
                                 "mirror_first": follower.mirror_first}  # fmt: skip
        _note_truncation(summary, reader)
        results = [raw.results[i] for i in order if i in raw.results]
        sig_arr = (np.array([raw.signatures[i] for i in order if i in raw.results], dtype=np.float64)
                   if results else None)  # fmt: skip
        summary.frames_processed = len(results)
        frames, shots = _stabilise_and_check(info, results, sig_arr, config, summary, store)
    atomic_write(out / "cameras.jsonl", "".join(json.dumps(f.to_record()) + "\n" for f in frames))
    _count(summary, results, frames, shots, order)
    if overlay and frames:
        write_overlay_video(input_path, out / "overlay.mp4", frames, every,
                            info.fps / every if info.fps else 25.0, images=reader.frames(every))  # fmt: skip
    summary.seconds = time.perf_counter() - t0
    new = summary.frames_processed - summary.frames_resumed
    summary.frames_per_second = new / summary.seconds if summary.seconds > 0 else 0.0
    atomic_write(out / "summary.json", json.dumps(summary.to_dict(), indent=2))
    if frames:  # after the timing: frames_per_second is the calibration's and the stabiliser's
        write_timeline(out / "timeline.png", frames, results, shots, summary.image_wh, info.fps / every)
    return summary


def _probe(input_path: str | Path, out: Path, summary: VideoSummary) -> VideoInfo:
    """The video's header into ``summary``; a video FFmpeg cannot open still gets a summary.json (its error)."""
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
    def open(cls, path: Path, meta: dict[str, Any], key: RunKey) -> _RawLog:
        """The frames of an interrupted run ``key`` owns; a new log (the meta line, this run's ``meta``, only)
        otherwise."""
        results, sigs = _load_raw(path, key)
        if not results:
            atomic_write(path, json.dumps({"meta": meta}) + "\n")
        return cls(path, results, sigs)

    def has(self, index: int) -> bool:
        return index in self.results and self.signatures.get(index) is not None

    def append(self, raw: IO[str], result: FrameCalibration, sig: npt.NDArray[np.float32]) -> None:
        """Log ``result`` and its frame's signature (:func:`pitchcal.video.cuts.frame_signature`); this run goes on
        with the result as the log holds it (read back from its record), so that a resumed run, which reads it
        from there, writes the same files to the last bit."""
        self.signatures[result.index] = [round(float(v), 5) for v in sig]
        rec = result.to_record()
        self.results[result.index] = FrameCalibration.from_record(json.loads(json.dumps(rec)))
        raw.write(json.dumps({**rec, "signature": self.signatures[result.index]}) + "\n")


Pending = list[tuple[int, float, np.ndarray]]
"""A batch of decoded frames: (index, timestamp s, BGR image)."""


def _calibrate_frames(
    reader: VideoReader,
    every: int,
    batch: int,
    detect: Detector,
    raw: _RawLog,
    workers: int,
    progress: Callable[[int, int | None], None] | None,
    store: EvidenceStore | None = None,
    stateful: bool = False,
) -> list[int]:
    """Decode every ``every``-th frame (one pass of ``reader``) and calibrate those not in ``raw`` yet, ``batch``
    at a time, ``workers`` batches in flight; the results go to ``raw.jsonl`` in frame order and, with ``store``,
    every processed frame's marking evidence to it (the image check's input: the frames are not decoded again).
    A ``stateful`` detector (the keyframe follower: the frames in order, one batch at a time) runs in this thread,
    while a worker thread makes the next batch's evidence and signatures.

    Returns:
        The indices of the decoded sampled frames, in order (``reader.decoded``: all frames decoded).
    """
    info = reader.info
    expected = (info.frame_count + every - 1) // every if info.frame_count > 0 else None
    order: list[int] = []

    def fresh() -> Iterator[tuple[int, float, np.ndarray]]:
        """The decoded frames not in ``raw`` yet (the evidence of those already there is made here)."""
        for idx, ts, img in read_ahead(reader.frames(every), batch):  # decoding beside this thread's work
            order.append(idx)
            if not raw.has(idx):
                yield idx, ts, img
            elif store is not None:
                store.append(idx, check_evidence(img))

    needs_evidence = store is not None or takes_evidence(detect)
    batches = batched(fresh(), batch)
    prepare = functools.partial(_prepare, needs_evidence, store is not None)
    if stateful:
        ready = ordered_map(prepare, batches, 2)
        done: Iterator[_Done] = (_detect_batch(detect, p) for p in ready)
    else:
        done = ordered_map(functools.partial(_detect_prepared, detect, prepare), batches, workers)
    with open_append(raw.path) as f:
        for prep, res in done:
            for (idx, ts, _), r, sig in zip(prep.frames, res, prep.signatures, strict=True):
                raw.append(f, replace(r, index=idx, timestamp=ts), sig)
            if store is not None:
                for record in prep.records:
                    store.append_record(record)
            f.flush()
            os.fsync(f.fileno())
            if progress is not None:
                progress(len(raw.results), expected)
    return order


@dataclass
class _Prepared:
    """A batch of decoded frames with what the pipeline makes of each before the detector: the cut signature
    and (for the image check and the detector) the marking evidence."""

    frames: Pending
    signatures: list[npt.NDArray[np.float32]]
    evidence: list[MarkingEvidence]
    records: list[bytes]  # the evidence as the store keeps it (EvidenceStore.record), when there is a store


_Done = tuple[_Prepared, list[FrameCalibration]]


def _prepare(with_evidence: bool, for_store: bool, pending: Pending) -> _Prepared:
    """Signatures, evidence and its store records of a batch: in a worker thread, beside the detector's thread."""
    evidence = [check_evidence(p[2]) for p in pending] if with_evidence else []
    records = [EvidenceStore.record(p[0], ev) for p, ev in zip(pending, evidence, strict=True)] if for_store else []
    return _Prepared(pending, [frame_signature(p[2]) for p in pending], evidence, records)


def _detect_prepared(detect: Detector, prepare: Callable[[Pending], _Prepared], pending: Pending) -> _Done:
    """``prepare`` and :func:`_detect_batch` of one batch in one worker thread."""
    return _detect_batch(detect, prepare(pending))


def _detect_batch(detect: Detector, prep: _Prepared) -> _Done:
    """``detect`` on one batch (given the frames' evidence when it takes it); a batch it fails on (or answers with
    the wrong count) gets ``UNEXPECTED`` results instead of ending the video."""
    pending = prep.frames
    frames = [p[2] for p in pending]
    try:
        if takes_signatures(detect):  # the keyframe follower: its cuts from the same signatures
            res = detect(frames, prep.evidence, prep.signatures)  # type: ignore[call-arg]
        else:
            res = detect(frames, prep.evidence) if takes_evidence(detect) else detect(frames)  # type: ignore[call-arg]
    except Exception as e:  # noqa: BLE001 - one failing batch must not lose the video
        log.exception("detector failed on frames %d..%d", pending[0][0], pending[-1][0])
        res = [
            FrameCalibration(p[0], None, 0.0, None, f"UNEXPECTED: {type(e).__name__}: {e}") for p in pending
        ]
    if len(res) != len(pending):
        log.error("detector returned %d results for %d frames", len(res), len(pending))
        res = [FrameCalibration(p[0], None, 0.0, None, "UNEXPECTED: detector result count") for p in pending]
    return prep, res


def _note_truncation(summary: VideoSummary, reader: VideoReader) -> None:
    """Mark ``summary`` truncated when the reader met damage (the data cut short or corrupt). The header's frame
    count is not the test: it is an estimate, which a complete file may overstate."""
    if reader.damage is None:
        return
    summary.truncated = True
    summary.error = f"truncated or corrupt video: {reader.damage}"
    log.warning("%s: %s", summary.input, summary.error)


def _stabilise_and_check(
    info: VideoInfo,
    results: list[FrameCalibration],
    signatures: npt.NDArray[np.float64] | None,
    config: VideoConfig,
    summary: VideoSummary,
    store: EvidenceStore | None,
) -> tuple[list[StableFrame], list[Shot]]:
    """Stabilise the frames, then (``store``: ``check_images``, when smoothing) judge them by the evidence kept
    from their images."""
    wh = (info.width, info.height)
    if store is not None and results:
        frames, shots, checked = stabilise_checked(results, signatures, wh, store.items, config)
        summary.image_check = checked.to_dict()
        for s in shots:
            if s.id in checked.parameter_shots:
                s.smoothing = "parameters: that track fits the markings better than the ground track"
    else:
        frames, shots = stabilise(results, signatures, wh, config) if results else ([], [])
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
