"""A whole video in one Python call: its cameras per frame index, every frame, and the file that carries them.

``pitchcal video`` and :func:`calibrate_video` run the same steps: :func:`pitchcal.video.process_video` with a
detector around :class:`pitchcal.Calibrator` (:func:`calibrator_detector`), then :func:`complete_cameras_file`,
which gives ``cameras.jsonl`` a line for every frame between calibrated ones (``--every N``, short gaps; marked
``"source": "interpolated"``) and the video's fingerprint (file size, frame count, frame size), so that
``pitchcal project`` can refuse another video's cameras instead of answering with plausible wrong metres.
"""

from __future__ import annotations

import json
import logging
import tempfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from pitchcal._io import atomic_write, read_jsonl
from pitchcal.camera import Camera
from pitchcal.players.cameras import CameraSeries, load_cameras, video_fingerprint
from pitchcal.video.follow import FollowConfig
from pitchcal.video.interpolate import MAX_GAP, interpolate_cameras

if TYPE_CHECKING:
    from pitchcal.pipeline.runs import RunKey

log = logging.getLogger(__name__)

__all__ = ["VideoCameras", "calibrate_video", "calibrator_detector", "complete_cameras_file"]


def complete_cameras_file(
    out_dir: str | Path, video: str | Path, every: int = 1, max_gap: int = MAX_GAP
) -> int:
    """Rewrite ``out_dir/cameras.jsonl`` with the frames between calibrated ones interpolated and the video's
    fingerprint on its first line (``"video": {...}``). Gaps up to ``max(max_gap, every)`` frames are filled
    (an ``--every`` run always gets every frame inside a shot). ``summary.json`` beside it gets the count
    (``"interpolated"``) and the fingerprint. Returns the number of interpolated frames in the file (a second call
    adds none and returns the same)."""
    path = Path(out_dir) / "cameras.jsonl"
    if not path.is_file():  # a run that wrote none (nothing decoded)
        return 0
    from pitchcal.video import read_cameras_jsonl

    entries = read_cameras_jsonl(path)
    filled = interpolate_cameras(entries, max(max_gap, every))
    fingerprint = video_fingerprint(video)
    lines = []
    for n, f in enumerate(sorted(filled)):
        cam, rec = filled[f]
        rec = dict(rec)
        if rec.get("source") == "interpolated" and rec.get("camera") is None and cam is not None:
            fa, fb = rec["interpolated_from"]
            ta, tb = entries[fa][1].get("timestamp"), entries[fb][1].get("timestamp")
            if ta is not None and tb is not None:
                rec["timestamp"] = round(ta + (tb - ta) * (f - fa) / (fb - fa), 6)
            rec["camera"] = cam.to_dict()
        if n == 0:
            rec["video"] = fingerprint
        else:
            rec.pop("video", None)
        lines.append(json.dumps(rec) + "\n")
    atomic_write(path, "".join(lines))
    added = sum(r.get("source") == "interpolated" for _c, r in filled.values())  # this call's and an earlier one's
    summary = Path(out_dir) / "summary.json"
    if summary.is_file():  # the run's counts say how many frames got a camera this way
        d = json.loads(summary.read_text())
        d["interpolated"] = added
        d["video"] = fingerprint
        atomic_write(summary, json.dumps(d, indent=2))
    return added


def _on_marking(refinement: dict[str, Any] | None) -> float | None:
    """The returned camera's share on the marking pixels, from an ImageResult's ``image_refinement`` (the video
    stabiliser weights each frame by it)."""
    final = (refinement or {}).get("final")
    return None if not final else float(final["on_marking"])


def calibrator_detector(calibrator: Any, workers: int = 1) -> CalibratorDetector:
    """A :data:`pitchcal.video.Detector` around a :class:`pitchcal.Calibrator`: a batch of BGR frames -> one
    :class:`pitchcal.video.FrameCalibration` each. With ``workers`` > 1 the per-frame solves run in that many
    processes (:class:`pitchcal.run.SolvePool`); the detector may then be called from several threads."""
    pool = None
    if workers > 1:
        from pitchcal.run import SolvePool

        pool = SolvePool(calibrator, workers)
    return CalibratorDetector(calibrator, pool)


@dataclass
class CalibratorDetector:
    """:func:`calibrator_detector`'s detector. It takes the frames' marking evidence when the video pipeline has
    made it (``takes_evidence``), so the image refinement does not make it again, and it may be called from
    several threads at once (``concurrent``: :meth:`pitchcal.Calibrator.calibrate_batch`)."""

    calibrator: Any
    pool: Any = None
    takes_evidence: bool = True
    concurrent: bool = True

    def in_doubt(self, result: Any) -> bool | None:
        """The adaptive flip test's doubt about a result (:meth:`pitchcal.Calibrator.in_doubt`; what the keyframe
        follower's ``mirror_first_after`` counts), None where it does not judge it or the flip test is not
        adaptive."""
        return self.calibrator.in_doubt(result) if self.calibrator.flip_adaptive else None

    def __call__(self, frames: list[Any], evidence: list[Any] | None = None, mirror_first: bool = False) -> list[Any]:
        from pitchcal.video import FrameCalibration

        return [
            FrameCalibration(
                index=-1,
                camera=r.camera,
                confidence=r.confidence,
                keypoints=r.keypoints_used,
                reason=None if r.camera is not None else r.reason,
                on_marking=_on_marking(r.image_refinement),
            )  # fmt: skip
            for r in self.calibrator.calibrate_batch(frames, solve_pool=self.pool, evidence=evidence,
                                                     mirror_first=mirror_first)  # fmt: skip
        ]


def _read_raw(out: Path) -> dict[int, Any]:
    """The per-frame calibrations of ``out``'s raw.jsonl (after its meta line), by frame index."""
    from pitchcal.video import RAW_NAME, FrameCalibration

    res: dict[int, Any] = {}
    path = out / RAW_NAME
    if not path.is_file():
        return res
    for rec in read_jsonl(path, bad_lines="skip"):  # a line cut by an interruption is passed over
        if "meta" in rec:
            continue
        try:
            r = FrameCalibration.from_record(rec)
        except (KeyError, TypeError, ValueError):
            continue
        res[r.index] = r
    return res


@dataclass
class VideoCameras:
    """A video's cameras by frame index (0-based, every decoded frame): ``vc[frame]`` is a camera or None.

    Attributes:
        series: the cameras with their sources (``measured``, ``filled``, ``interpolated``, ``none``) and the
            video's fingerprint. summary: the run's summary.json as a dict. out_dir: where cameras.jsonl and
            summary.json were written (None: a temporary folder, removed). per_frame: frame index -> the
            single-frame calibration (:class:`pitchcal.video.FrameCalibration`) of each calibrated frame,
            before stabilising.
    """

    series: CameraSeries
    summary: dict[str, Any]
    out_dir: Path | None
    per_frame: dict[int, Any] = field(default_factory=dict)

    def image_results(self) -> dict[int, Any]:
        """The single-frame calibrations as :class:`pitchcal.ImageResult`, one per calibrated frame, each with
        ``id`` its frame index (as text, the type of ``ImageResult.id``) and the keypoints its camera used."""
        from pitchcal.pipeline import ImageResult

        out = {}
        for f, r in sorted(self.per_frame.items()):
            inl = None if r.keypoints is None else np.isfinite(r.keypoints[:, 0])
            out[f] = ImageResult(id=str(f), camera=r.camera, confidence=r.confidence, keypoints=r.keypoints,
                                 inliers=inl, reason=r.reason, image_wh=self.series.image_wh)  # fmt: skip
        return out

    def __getitem__(self, frame: int) -> Camera | None:
        return self.series.get(frame)

    def __len__(self) -> int:
        return len(self.series.cameras)

    def __iter__(self) -> Iterator[int]:
        return iter(sorted(self.series.cameras))

    def source(self, frame: int) -> str:
        return self.series.source(frame)


def calibrate_video(
    path: str | Path,
    out_dir: str | Path | None = None,
    *,
    every: int = 1,
    batch: int = 8,
    smooth: bool = True,
    window: int = 8,
    overlay: bool = False,
    calibrator: Any = None,
    detector: Callable[[list[Any]], list[Any]] | None = None,
    workers: int = 1,
    max_gap: int = MAX_GAP,
    progress: Callable[[int, int | None], None] | None = None,
    keyframes: int = FollowConfig.every,
) -> VideoCameras:
    """Calibrate a video as ``pitchcal video`` does; the cameras per frame index, frames between calibrated ones
    interpolated.

    Args:
        path: the video. out_dir: where to write cameras.jsonl, summary.json, raw.jsonl (a rerun resumes
            there); None: a temporary folder. every, batch, smooth, window, overlay: as the CLI's options.
        calibrator: a :class:`pitchcal.Calibrator` (default: one with the embedded model on the CPU).
        detector: instead of a calibrator, any :data:`pitchcal.video.Detector` (frames -> FrameCalibration).
        workers: per-frame solves in that many processes. max_gap: the longest gap filled (at least ``every``).
        keyframes: the model at least every K-th frame, the camera followed on the marking pixels in between
            (``--keyframes``; :class:`pitchcal.video.FollowConfig`); 1: the model on every frame.

    Raises:
        pitchcal.video.VideoError: the video cannot be opened.
    """
    from pitchcal.video import VideoConfig, process_video

    key: RunKey | str = ""  # a detector of the caller's: no key of its settings
    if detector is None:
        if calibrator is None:
            from pitchcal.pipeline import Calibrator

            calibrator = Calibrator()
        from pitchcal.pipeline.runs import run_key  # the one definition of what a resumed run may reuse

        detector, key = calibrator_detector(calibrator, workers), run_key(calibrator, None)
    cfg = VideoConfig(smooth=smooth, window=window)
    with tempfile.TemporaryDirectory(prefix="pitchcal-video-") as tmp:
        out = Path(out_dir) if out_dir is not None else Path(tmp)
        summary = process_video(path, out, detector, cfg, every=every, batch=batch, overlay=overlay,
                                progress=progress, run_key=key, keyframes=FollowConfig(every=keyframes))  # fmt: skip
        n = complete_cameras_file(out, path, every, max_gap)
        series = load_cameras(out / "cameras.jsonl", max(max_gap, every))
        per_frame = _read_raw(out)
    summ = {**summary.to_dict(), "interpolated": n, "video": series.fingerprint}
    return VideoCameras(series, summ, Path(out_dir) if out_dir is not None else None, per_frame)
