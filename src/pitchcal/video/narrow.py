"""Stabilise, then let the image judge, with the ground smoother narrowed where it cannot follow the camera.

The ground smoother (:mod:`pitchcal.video.ground`) fits a quadratic to each pitch point's image track over
``±window`` frames. A camera that whips round or zooms faster than such a quadratic over that span leaves the
smoothed pitch behind the markings, and the image check (:mod:`pitchcal.video.check`) then puts the frame's
own camera back: the written track jumps from the smooth camera to the jittery per-frame one and back (11 of
the 117 frames of one real main-camera clip, whose stabilised jitter p90 that held at half the per-frame one).

So :func:`stabilise_checked` checks, then, in each shot where the check replaced a camera of the ground track,
runs the ground step again with the smoother's half-width ``narrow_window`` within ``±window`` frames of each such
frame, over those frames and their context only (:func:`pitchcal.video.shots.restabilise_ground`), and checks the
frames it changed again; the rest of the shot keeps its cameras and verdicts. Shots the check gives the parameter track (a tripod's
fixed centre, which fits the synthetic sequences) are left as they are: narrowed, they lost accuracy there. A
half-width of 2 frames followed the per-frame cameras' own jitter on the real clips; the figures are in
``bench/results/real_video.md``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from pitchcal.evidence import MarkingEvidence
from pitchcal.video.check import ImageCheckConfig, ImageCheckSummary, check_with_evidence
from pitchcal.video.config import VideoConfig
from pitchcal.video.ground import ground_window
from pitchcal.video.records import FrameCalibration, Shot, StableFrame
from pitchcal.video.shots import restabilise_ground, stabilise

__all__ = ["narrowed_frames", "stabilise_checked"]

EvidenceSource = Callable[[frozenset[int]], Iterable[tuple[int, MarkingEvidence]]]
"""Gives the (frame index, marking evidence) pairs afresh each time it is called (the check reads them twice),
called with the indices of the frames the check will judge; it may give others too, which are passed over
(:meth:`pitchcal.video.check.EvidenceStore.items` skips them)."""


def narrowed_frames(n: int, positions: Iterable[int], config: VideoConfig) -> npt.NDArray[np.bool_]:
    """(n,) bool: the positions of a shot within ``±window`` of any of ``positions``, where the ground smoother
    uses ``narrow_window`` (:func:`pitchcal.video.ground.ground_window`)."""
    out = np.zeros(n, dtype=bool)
    reach = int(ground_window(config))
    for k in positions:
        out[max(0, k - reach) : min(n, k + reach + 1)] = True
    return out


def stabilise_checked(
    results: Sequence[FrameCalibration],
    signatures: npt.ArrayLike | None,
    image_wh: tuple[int, int],
    evidence: EvidenceSource,
    config: VideoConfig = VideoConfig(),
    check: ImageCheckConfig = ImageCheckConfig(),
) -> tuple[list[StableFrame], list[Shot], ImageCheckSummary]:
    """:func:`pitchcal.video.stabilise` and :func:`pitchcal.video.check_with_evidence`, narrowing the ground
    smoother where the check would put per-frame cameras back (module docstring).

    Args:
        results: the per-frame results in frame order. signatures: their (N, D) cut signatures, or None.
        evidence: the frames' marking evidence (:func:`pitchcal.video.check.check_evidence`), afresh per call
            (:data:`EvidenceSource`).

    Returns:
        (the checked frames, the shots (``Shot.narrowed``: frames smoothed with the narrow window), the check's
        summary).
    """
    frames, shots = stabilise(results, signatures, image_wh, config)
    if not frames:
        return frames, shots, ImageCheckSummary()
    checked, summary = check_with_evidence(frames, results, evidence(_judged(frames)), image_wh, check)
    if not (config.smooth and config.ground and 0 < config.narrow_window < int(ground_window(config))):
        return checked, shots, summary
    # the shots the check gives the parameter (tripod) track stay as they are: narrowing them cost the
    # synthetic tripod sequences accuracy
    shot_of = {f.index: f.shot for f in frames}
    replaced = [i for i in summary.replaced_frames if shot_of[i] not in summary.parameter_shots]
    if not replaced:
        return checked, shots, summary
    frames, shots, redo, whole = _narrow(results, frames, shots, replaced, image_wh, config)
    # only what was stabilised again is checked again; the rest keeps its verdicts
    sub = sorted(redo)
    again = [frames[k] for k in sub]
    rechecked, sub_summary = check_with_evidence(
        again, [results[k] for k in sub], evidence(_judged(again)), image_wh, check
    )
    for k, f in zip(sub, rechecked, strict=True):
        checked[k] = f
    return checked, shots, summary.merged(sub_summary, {results[k].index for k in sub}, whole)


def _judged(frames: Sequence[StableFrame]) -> frozenset[int]:
    """The indices of the frames the check judges: those with a camera."""
    return frozenset(f.index for f in frames if f.camera is not None)


def _narrow(
    results: Sequence[FrameCalibration],
    frames: list[StableFrame],
    shots: list[Shot],
    replaced: list[int],
    image_wh: tuple[int, int],
    config: VideoConfig,
) -> tuple[list[StableFrame], list[Shot], set[int], set[int]]:
    """The shots holding a ``replaced`` frame (frame indices) with the ground smoother narrowed around those
    frames (:func:`pitchcal.video.shots.restabilise_ground`) -> (frames, shots, the positions to check again,
    the ids of the shots stabilised again whole).
    Frames of a shot stabilised again whole keep their alternative track, so that the check chooses the shot's
    track again; the frames spliced into a shot lose it: the shot keeps the track the first check chose."""
    pos = {r.index: k for k, r in enumerate(results)}
    where = sorted(pos[i] for i in replaced if i in pos)
    frames, shots = list(frames), list(shots)
    redo: set[int] = set()
    whole: set[int] = set()
    for s_k, shot in enumerate(shots):
        mine = [k - shot.start for k in where if shot.start <= k < shot.stop]
        if not mine:
            continue
        narrow = narrowed_frames(shot.stop - shot.start, mine, config)
        span = slice(shot.start, shot.stop)
        out, redone, taken = restabilise_ground(results[span], frames[span], shot, image_wh, config, narrow)
        redone.start, redone.stop = shot.start, shot.stop
        redone.narrowed = int(narrow.sum())
        if taken is None:
            whole.add(shot.id)
        for k, f in enumerate(out):
            if taken is None or taken[k]:
                frames[shot.start + k] = f if taken is None else replace(f, alternative=None)
                redo.add(shot.start + k)
        shots[s_k] = redone
    return frames, shots, redo, whole
