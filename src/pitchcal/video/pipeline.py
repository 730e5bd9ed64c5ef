"""The resumable video run: decode, calibrate per frame, stabilise, check by the images, write the files."""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from pitchcal._io import atomic_write
from pitchcal.run import ordered_map
from pitchcal.video.check import check_with_images
from pitchcal.video.config import VideoConfig
from pitchcal.video.cuts import frame_signature
from pitchcal.video.io import VideoError, iter_video, probe_video
from pitchcal.video.overlay import write_overlay_video
from pitchcal.video.records import FrameResult
from pitchcal.video.shots import stabilise

log = logging.getLogger(__name__)

__all__ = ["Detector", "RAW_NAME", "VideoSummary", "process_video"]


Detector = Callable[[list[np.ndarray]], list[FrameResult]]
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
    image_check: dict[str, int] | None = None

    def to_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["image_wh"] = list(self.image_wh)
        return d


RAW_NAME = "raw.jsonl"


def _load_raw(path: Path, meta: dict[str, Any]) -> tuple[dict[int, FrameResult], dict[int, list[float]]]:
    """Results and signatures of an interrupted run (only when its meta line matches ours)."""
    results: dict[int, FrameResult] = {}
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
            r = FrameResult.from_record(rec)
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
    detector: str = "",
    workers: int = 1,
) -> VideoSummary:
    """Calibrate a video frame by frame, stabilise the cameras and write ``cameras.jsonl`` and ``summary.json``.

    Per-frame results are appended to ``out_dir/raw.jsonl`` as batches finish, so an interrupted run resumes
    where it stopped (frames already there are not calibrated again). A video that stops decoding early is
    reported (``truncated``) and everything decoded is kept. With ``overlay``, ``overlay.mp4`` shows the
    stabilised pitch on each processed frame.

    Args:
        input_path: the video. out_dir: output folder. detect: the per-frame calibrator (a batch of BGR frames ->
            results). every: process every N-th frame. batch: frames per detector call. progress: called with
            (frames processed, expected total or None) after each batch. detector: what the per-frame results
            depend on (the weights, the Calibrator's settings, the version: ``pitchcal calibrate``'s run
            signature); a resumed run reuses ``raw.jsonl`` only when it matches, with the input, its size and
            ``every``. workers: batches in flight (:func:`pitchcal.run.ordered_map`): above 1, ``detect`` runs in
            that many threads (it must allow it, as :class:`pitchcal.inference.Calibrator` does) while this
            thread decodes the next frames and writes the results in frame order; the files are the same.

    Returns:
        The summary (also written to ``summary.json``).
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = VideoSummary(
        input=str(input_path), every=every, smoothed=config.smooth, config=dict(config.__dict__)
    )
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
    st = os.stat(input_path)
    meta = {"input": os.path.abspath(input_path), "size": st.st_size, "every": every, "detector": detector}
    raw_path = out / RAW_NAME
    done, sigs = _load_raw(raw_path, meta)
    summary.frames_resumed = len(done)
    if not done:
        atomic_write(raw_path, json.dumps({"meta": meta}) + "\n")
    expected = (info.frame_count + every - 1) // every if info.frame_count > 0 else None
    order: list[int] = []
    timestamps: dict[int, float] = {}
    decoded = 0

    def batches() -> Iterator[list[tuple[int, float, np.ndarray]]]:
        nonlocal decoded
        pending: list[tuple[int, float, np.ndarray]] = []
        for idx, ts, img in iter_video(input_path, every, info):
            decoded = idx + 1
            order.append(idx)
            timestamps[idx] = ts
            if idx in done and sigs.get(idx) is not None:
                continue
            pending.append((idx, ts, img))
            if len(pending) >= batch:
                yield pending
                pending = []
        if pending:
            yield pending

    def run(
        pending: list[tuple[int, float, np.ndarray]],
    ) -> tuple[list[tuple[int, float, np.ndarray]], list[FrameResult]]:
        try:
            res = detect([p[2] for p in pending])
        except Exception as e:  # noqa: BLE001 - one failing batch must not lose the video
            log.exception("detector failed on frames %d..%d", pending[0][0], pending[-1][0])
            res = [
                FrameResult(p[0], None, 0.0, None, f"UNEXPECTED: {type(e).__name__}: {e}") for p in pending
            ]
        if len(res) != len(pending):
            log.error("detector returned %d results for %d frames", len(res), len(pending))
            res = [FrameResult(p[0], None, 0.0, None, "UNEXPECTED: detector result count") for p in pending]
        return pending, res

    with open(raw_path, "a") as raw:
        for pending, res in ordered_map(run, batches(), workers):
            for (idx, ts, img), r in zip(pending, res, strict=True):
                r = replace(r, index=idx, timestamp=ts)
                done[idx] = r
                sig = frame_signature(img)
                sigs[idx] = [round(float(v), 5) for v in sig]
                raw.write(json.dumps({**r.to_record(), "signature": sigs[idx]}) + "\n")
            raw.flush()
            os.fsync(raw.fileno())
            if progress is not None:
                progress(len(done), expected)
    summary.frames_decoded = decoded
    # ``decoded`` counts frames up to the last one read (with --every, up to the last sampled one)
    seen = decoded
    complete = info.complete_frames
    if complete is not None and complete < info.frame_count:
        summary.truncated = True
        summary.error = (
            f"truncated video: the file holds the data of {complete} of its {info.frame_count} frames; "
            f"decoded {len(order)} processed frames up to frame {max(seen - 1, 0)}, and kept them"
        )
    elif info.frame_count > 0 and seen + every - 1 < info.frame_count:
        summary.truncated = True
        summary.error = (
            f"decoding stopped at frame {seen} of {info.frame_count} (truncated or corrupt video); "
            "the frames decoded before are kept"
        )
    if summary.truncated:
        log.warning("%s: %s", input_path, summary.error)
    results = [done[i] for i in order if i in done]
    sig_arr = np.array([sigs[i] for i in order if i in done], dtype=np.float64) if results else None
    summary.frames_processed = len(results)
    cfg = config
    frames, shots = stabilise(results, sig_arr, (info.width, info.height), cfg) if results else ([], [])
    if cfg.check_images and cfg.smooth and frames:
        decoded_again = ((idx, img) for idx, _, img in iter_video(input_path, every, info))
        frames, checked = check_with_images(frames, results, decoded_again, (info.width, info.height))
        summary.image_check = checked.to_dict()
    atomic_write(out / "cameras.jsonl", "".join(json.dumps(f.to_record()) + "\n" for f in frames))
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
    if overlay and frames:
        write_overlay_video(
            input_path, out / "overlay.mp4", frames, every, info.fps / every if info.fps else 25.0
        )
    summary.seconds = time.perf_counter() - t0
    new = summary.frames_processed - summary.frames_resumed
    summary.frames_per_second = new / summary.seconds if summary.seconds > 0 else 0.0
    atomic_write(out / "summary.json", json.dumps(summary.to_dict(), indent=2))
    return summary
