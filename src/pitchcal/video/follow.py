"""Keyframes: the keypoint model on some frames, the camera followed on the marking pixels in between.

A broadcast camera moves a few pixels from one frame to the next, and the per-frame calibration ends with a
refinement against the frame's own marking pixels anyway (:func:`pitchcal.evidence.refine_with_image`).
So between keyframes the previous frame's camera is refined on the new frame's markings, with no keypoint model
and no solver: a fraction of a model pass. A frame is a keyframe (the detector runs on it) when

- it is the first one, or ``every`` frames have passed since the last keyframe,
- its signature is far from the previous frame's (a cut: :func:`pitchcal.video.cuts.signature_distance`),
- the previous frame has no camera, or its camera is a model camera less confident than ``min_confidence``
  (such cameras are mostly wrong: following one keeps a wrong camera on the frames the model would have given
  none or a better one); when that is so at the start of a batch, every frame of the batch is a keyframe, or
- following fails: the followed camera's share of markings on marking pixels drops more than ``max_drop`` below
  the last keyframe's, or it sees fewer than ``min_samples`` marking samples.

A stretch without a pitch (close-ups, crowds, replays' graphics: ``no_pitch_after`` model frames in a row
without a plausible camera) is sampled instead: the model runs on every ``no_pitch_every``-th frame of a batch,
and on the whole batch again as soon as one of those finds a plausible camera or the batch holds a cut; the
frames between get no camera, with the reason ``SKIPPED_NO_PITCH``. On such views most model passes find nothing,
and every frame of them was a keyframe.

Followed frames carry no keypoints (the stabiliser fits pseudo-points from their cameras), the reason
``"followed"``, the share they were judged by (``on_marking``) and the keyframe's confidence scaled by how much of
its share they keep. The image check puts a followed camera in place of a stabilised one only when the stabilised
one is far off the markings (:attr:`pitchcal.video.check.ImageCheckConfig.followed_margin`): fitted to one
frame's markings alone, it always fits them a little better, and it is no independent measurement.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from pitchcal.camera import Camera
from pitchcal.evidence import (
    ImageRefineConfig,
    MarkingEvidence,
    calibration_size,
    refine_with_image,
)
from pitchcal.video.check import check_evidence
from pitchcal.video.config import VideoConfig
from pitchcal.video.cuts import frame_signature, signature_distance
from pitchcal.video.records import FrameCalibration, runs_concurrently, takes_evidence

__all__ = ["SKIPPED_NO_PITCH", "FollowConfig", "KeyframeDetector"]

SKIPPED_NO_PITCH = "SKIPPED_NO_PITCH: not calibrated, inside a stretch where the model found no plausible camera"
"""The reason of a frame the model skipped in a stretch without a pitch (module docstring)."""

_NO_KEYPOINTS = np.full((57, 3), np.nan)


@dataclass(frozen=True)
class FollowConfig:
    """Keyframe settings.

    Attributes:
        every: at most this many frames from one keyframe to the next (1: the model on every frame).
        max_drop: a followed camera whose share of markings on marking pixels is lower than the last keyframe's
            by more is not kept; the frame becomes a keyframe.
        min_samples: ... and so is one with fewer projected marking samples in view.
        cut_distance: a signature distance to the previous frame above this makes a keyframe (a cut).
        max_shift_px: how far (calibration-frame px, median over the view) the refinement may move the pitch in one
            frame.
        min_confidence: a keyframe's camera less confident than this is not followed (the default is the
            stabiliser's :attr:`pitchcal.video.VideoConfig.plausible_confidence`: below it the default model's
            cameras are mostly wrong).
        hold_lens: followed frames keep the keyframe's k1 (:attr:`pitchcal.evidence.ImageRefineConfig.hold_k1`)
            and refine pose and focal only. A narrow view bends the markings too little to tell k1 from the focal
            length: left free, k1 drifted from frame to frame (0 to 1.5 in one frame, then to 2.5 over six on a
            real zoomed-in main camera), the followed track switched lens modes, and the image check put those
            cameras into the stabilised track (``bench/results/real_video.md``).
        no_pitch_after, no_pitch_every: after this many model frames in a row without a plausible camera
            (``min_confidence``), the model runs on every ``no_pitch_every``-th frame only, until one finds a
            plausible camera or a cut comes (module docstring); ``no_pitch_every=1``: on every frame.
        mirror_first_after: after this many model frames in a row that the detector's adaptive flip test doubts
            (a detector with ``in_doubt``, :meth:`pitchcal.Calibrator.in_doubt`: no camera, or one below
            ``flip_below``), the next model frames are sent with ``mirror_first``
            (:meth:`pitchcal.Calibrator.calibrate_batch`: those with enough keypoints get the flip test at once and
            one solve), until one is not in doubt; 0: never. On hard views nearly every keyframe is doubted (338 of the 344 of a real clip
            with enough keypoints), and the solve of the direct pass, which the doubt throws away, took 14% of
            the run's CPU time (``bench/results/real_video.md``).
    """

    every: int = 8
    max_drop: float = 0.05
    min_samples: int = 30
    cut_distance: float = 0.25
    max_shift_px: float = 30.0
    min_confidence: float = VideoConfig.plausible_confidence
    hold_lens: bool = True
    no_pitch_after: int = 8
    no_pitch_every: int = 4
    mirror_first_after: int = 8


@dataclass
class _State:
    camera: Camera | None = None
    key_share: float = 0.0
    key_confidence: float = 0.0
    since_key: int = 0
    signature: np.ndarray | None = None
    without_pitch: int = 0  # model frames in a row without a plausible camera (skipped ones included)


class KeyframeDetector:
    """A video detector (:data:`pitchcal.video.Detector`) that runs ``detect`` on keyframes only (module
    docstring). Stateful: it must see the frames in order, one batch at a time. A batch's keyframes go through
    the model together, and so do the frames where following failed (a view without pitch stays batched); a
    ``concurrent`` detector gets such a call in two halves, one in a second thread (:meth:`_model`)."""

    takes_evidence = True  # the video pipeline's marking evidence of each frame (pitchcal.video.pipeline.Detector)
    takes_signatures = True  # ... and its cut signatures (made for raw.jsonl anyway: not made twice)

    def __init__(self, detect: Callable[[list[np.ndarray]], list[FrameCalibration]], config: FollowConfig) -> None:
        self.detect = detect
        self.config = config
        self.refine = ImageRefineConfig(max_shift_px=config.max_shift_px, min_gain=0.0, hold_k1=config.hold_lens)
        self.state = _State()
        self.keyframes = 0
        self.followed = 0
        self.skipped = 0
        self.mirror_first = 0  # model frames sent with mirror_first
        self._doubts: deque[bool] = deque(maxlen=max(1, config.mirror_first_after))

    def __call__(
        self,
        frames: list[np.ndarray],
        evidence: list[MarkingEvidence] | None = None,
        signatures: list[np.ndarray] | None = None,
    ) -> list[FrameCalibration]:
        """One batch, in order: the model on its scheduled keyframes in one call, the others followed; the
        frames where following fails (and those after them up to the next keyframe) in a second model call.
        ``evidence``: each frame's marking evidence (:func:`pitchcal.video.check.check_evidence`) and
        ``signatures`` its :func:`~pitchcal.video.cuts.frame_signature`, made here when not given."""
        ev = list(evidence) if evidence else [check_evidence(f) for f in frames]
        sigs = list(signatures) if signatures else [frame_signature(f) for f in frames]
        st, cfg = self.state, self.config
        sampled = st.without_pitch >= cfg.no_pitch_after and cfg.no_pitch_every > 1
        keys, cut = self._schedule(sigs)
        out: list[FrameCalibration | None] = [None] * len(frames)
        if sampled and not cut and len(keys) == len(frames):  # a stretch without a pitch goes on: sample it
            keys = self._sample(frames, ev, out)
        for k, kr in zip(keys, self._model(frames, ev, keys), strict=True):
            out[k] = kr
        late: list[int] = []
        for i, img in enumerate(frames):
            r = out[i]
            if r is not None:  # a keyframe (or a frame skipped in a stretch without a pitch)
                self._start_from(r, img, ev[i])
                continue
            followed = self._follow(st.camera, img, ev[i]) if st.camera is not None else None
            if followed is None:
                late.append(i)
                st.camera = None  # the frames up to the next keyframe go to the model too
            else:
                st.camera = followed.camera
                self.followed += 1
                out[i] = followed
        for i, lr in zip(late, self._model(frames, ev, late), strict=True):
            out[i] = lr
        if late and late[-1] == len(frames) - 1:
            self._start_from(out[-1], frames[-1], ev[-1])  # type: ignore[arg-type]
        done = [r for r in out if r is not None]
        for r in done:  # the stretch without a plausible camera, in frame order
            st.without_pitch = 0 if self._plausible(r) or r.reason == "followed" else st.without_pitch + 1
        return done

    def _plausible(self, r: FrameCalibration) -> bool:
        """A model camera confident enough to follow (``min_confidence``)."""
        return r.camera is not None and r.confidence >= self.config.min_confidence

    def _sample(self, frames: list[np.ndarray], ev: list[MarkingEvidence], out: list[FrameCalibration | None]) -> list[int]:
        """A batch inside a stretch without a pitch: the model on every ``no_pitch_every``-th frame; when none of
        them finds a plausible camera the others are skipped (written into ``out``), else they are keyframes
        too -> the positions still to run through the model."""
        cfg = self.config
        probe = list(range(cfg.no_pitch_every - 1, len(frames), cfg.no_pitch_every)) or [len(frames) - 1]
        rest = [i for i in range(len(frames)) if i not in probe]
        found = self._model(frames, ev, probe)
        for k, r in zip(probe, found, strict=True):
            out[k] = r
        if any(self._plausible(r) for r in found):
            return rest
        for i in rest:
            out[i] = FrameCalibration(-1, None, 0.0, None, SKIPPED_NO_PITCH)
        self.skipped += len(rest)
        return []

    def _schedule(self, signatures: list[np.ndarray]) -> tuple[list[int], bool]:
        """Positions of the batch's keyframes, and whether the batch holds a cut: the video's first frame, every
        ``every``-th since the last keyframe and cuts (a signature jump from the previous frame); all of them when
        there is no camera to follow into the batch (a stretch the model gave no confident camera on mostly goes
        on: one model call for the batch, whose halves overlap, instead of its first frame alone and then the
        rest)."""
        st, cfg = self.state, self.config
        keys = []
        since = st.since_key
        lost = st.camera is None and st.signature is not None  # the video's first frame: nothing is known yet
        any_cut = False
        for i, sig in enumerate(signatures):
            cut = st.signature is not None and signature_distance(st.signature, sig) > cfg.cut_distance
            any_cut |= cut
            st.signature = sig
            since += 1
            if lost or (i == 0 and st.camera is None) or cut or since >= cfg.every:
                keys.append(i)
                since = 0
        st.since_key = since
        return keys, any_cut

    def _model(self, frames: list[np.ndarray], evidence: list[MarkingEvidence], which: list[int]) -> list[FrameCalibration]:
        """The model's results for ``frames[which]`` (given their evidence when the detector takes it). Several
        frames for a detector that may be called from two threads at once (``concurrent``, as the Calibrator's is)
        go in two halves, one in a second thread, so that one half's model pass overlaps the other's calibration
        (what two batches in flight do for a run without keyframes). After ``mirror_first_after`` model frames in
        doubt, the detector is told to expect doubt (``mirror_first``, :class:`FollowConfig`)."""
        if not which:
            return []
        self.keyframes += len(which)
        first = self._expect_doubt()
        self.mirror_first += len(which) if first else 0
        if len(which) < 2 or not runs_concurrently(self.detect):
            out = self._call(frames, evidence, which, first)
        else:
            half = (len(which) + 1) // 2
            with ThreadPoolExecutor(1, thread_name_prefix="pitchcal-keyframes") as ex:
                second = ex.submit(self._call, frames, evidence, which[half:], first)
                out = self._call(frames, evidence, which[:half], first) + second.result()
        self._note_doubts(out)
        return out

    def _call(
        self, frames: list[np.ndarray], evidence: list[MarkingEvidence], which: list[int], mirror_first: bool = False
    ) -> list[FrameCalibration]:
        images = [frames[i] for i in which]
        kwargs: dict[str, object] = {"mirror_first": True} if mirror_first else {}
        if takes_evidence(self.detect):
            return self.detect(images, [evidence[i] for i in which], **kwargs)  # type: ignore[call-arg]
        return self.detect(images, **kwargs)  # type: ignore[call-arg]

    def _expect_doubt(self) -> bool:
        """Whether the last ``mirror_first_after`` model frames judged by the flip test were all in doubt."""
        n = self.config.mirror_first_after
        return n > 0 and len(self._doubts) == n and all(self._doubts)

    def _note_doubts(self, results: list[FrameCalibration]) -> None:
        """The flip test's doubt about each model result, in frame order, as the detector judges it (its
        ``in_doubt``: :meth:`pitchcal.Calibrator.in_doubt`); results it does not judge are passed over, and a
        detector without the method is never told."""
        judge = getattr(self.detect, "in_doubt", None)
        if judge is None:
            return
        for r in results:
            doubt = judge(r)
            if doubt is not None:
                self._doubts.append(bool(doubt))

    def _start_from(self, r: FrameCalibration, image: np.ndarray, ev: MarkingEvidence) -> None:
        """A model result becomes what the next frames follow (with its share on the markings)."""
        st = self.state
        st.camera = r.camera if self._plausible(r) else None
        st.key_confidence = r.confidence
        st.key_share = r.on_marking if r.on_marking is not None else 0.0
        if r.camera is not None and r.on_marking is None:  # a detector that does not say: measure it
            wh = (image.shape[1], image.shape[0])
            calib_wh = calibration_size(wh)
            out = refine_with_image(r.camera.rescaled(calib_wh, from_wh=wh), _NO_KEYPOINTS, evidence=ev,
                                    config=replace(self.refine, windows_px=()))  # fmt: skip
            st.key_share = out.final.on_marking if out.final is not None else 0.0

    def _follow(self, prev: Camera, image: np.ndarray, ev: MarkingEvidence) -> FrameCalibration | None:
        """``prev`` refined on ``image``'s marking pixels (``ev``), or None when that does not hold (a keyframe
        is due)."""
        wh = (image.shape[1], image.shape[0])
        calib_wh = calibration_size(wh)
        out = refine_with_image(prev.rescaled(calib_wh, from_wh=wh), _NO_KEYPOINTS, evidence=ev, config=self.refine)
        final = out.final
        st, cfg = self.state, self.config
        if final is None or final.samples < cfg.min_samples or final.on_marking < st.key_share - cfg.max_drop:
            return None
        keep = min(1.0, final.on_marking / st.key_share) if st.key_share > 0 else 1.0
        return FrameCalibration(-1, out.camera.rescaled(wh, from_wh=calib_wh), st.key_confidence * keep,
                                None, "followed", on_marking=final.on_marking)  # fmt: skip
