"""Stable cameras over a broadcast: shot cuts, one camera centre per shot, smoothing and gap filling.

The single-frame calibrator answers each frame on its own, so its cameras jitter and sometimes miss. A broadcast
shot, though, is usually filmed by a PTZ head on a tripod: the camera centre is fixed and only pan, tilt, roll and
zoom change smoothly. This module uses that:

1. **Cuts** (:func:`detect_cuts`): a colour-histogram + thumbnail distance between consecutive frames, tested
   against an absolute threshold and against its local median, plus a camera-jump test (the pitch seen by one
   frame moves by more than a threshold in the next, consistently on both sides of the boundary).
2. **One centre per shot** (:func:`stabilise_shot`): a robust median of the per-frame centres initialises a
   small bundle adjustment over the whole shot (shared centre, per-frame rotation and focal) on each frame's
   keypoints (inliers of its own camera) or, for detectors without keypoints, on pseudo-points that re-fit the
   frame camera's ground homography. The shot's distortion is fixed once (median of the frames'). A shot whose
   frames do not fit one centre falls back to free per-frame poses.
3. **Smoothing and gap filling**: a robust local-quadratic fixed-lag smoother (tricube kernel over ``±window``
   frames, bisquare reweighting so bad frames drop out) on rotation vectors (relative to the shot's mean
   rotation) and log-focal; frames without a camera inside a shot get the smoother's value, or an interpolation
   (slerp / log-linear) between the nearest measured frames; past a shot's first / last inlier the track goes on
   with its end velocity, damped.
4. **Low-agreement shots** (the detector failing on a view: too few cameras agree with one smooth track): the
   largest set of cameras that fit one tripod centre (:func:`consensus_frames`) is stabilised alone when it is
   big enough; otherwise the per-frame cameras are kept and the other frames filled from the plausible ones.
   Either way every frame of a shot with a plausible camera gets one, and the shot's confidences are scaled by
   the consensus share (``Shot.reliable`` False, ``Shot.consensus``). A shot whose cameras are all below
   ``plausible_confidence`` (close-ups, views without markings) is neither smoothed nor filled, and inside a shot
   no gap between such cameras is filled.

5. **The image check** (:mod:`pitchcal.video.check`): every stabilised camera judged by the frame's own marking
   pixels; one clearly worse than the frame's per-frame camera gives way to it, a filled one off the markings
   becomes null. Where it puts per-frame cameras back, the ground smoother runs again, narrowed around those
   frames, and they are checked again (:func:`stabilise_checked`, :mod:`pitchcal.video.narrow`): there the
   camera moved faster than the smoother could follow.

Video I/O (:mod:`pitchcal.video.io`, PyAV): :class:`VideoReader` decodes once and tells a file cut short (its
data ends early) from one whose header overstates its frames; :class:`VideoWriter` writes fast-start H.264 mp4s,
so that a copy of one cut short still decodes. :func:`process_video` is the resumable run of ``pitchcal video``.

The stages, one module each: :mod:`~pitchcal.video.records` (what the stages pass on and write),
:mod:`~pitchcal.video.config`, :mod:`~pitchcal.video.cuts`, :mod:`~pitchcal.video.bundle` (observations and the
bundle adjustment), :mod:`~pitchcal.video.consensus`, :mod:`~pitchcal.video.smooth`, :mod:`~pitchcal.video.fill`,
:mod:`~pitchcal.video.shots` (one shot, then the video), :mod:`~pitchcal.video.check`,
:mod:`~pitchcal.video.narrow` (the two together), :mod:`~pitchcal.video.io`, :mod:`~pitchcal.video.overlay`,
:mod:`~pitchcal.video.pipeline` and :mod:`~pitchcal.video.metrics` (bench figures).

It works on :class:`FrameCalibration` lists from any detector (camera or None, keypoints used, confidence), and on
per-frame signatures from :func:`frame_signature`. numpy/scipy; PyAV to decode and encode, OpenCV to judge the frames.
"""

from pitchcal.video.bundle import bundle_adjust_shot
from pitchcal.video.check import ImageCheckConfig, ImageCheckSummary, check_with_evidence, check_with_images
from pitchcal.video.config import VideoConfig
from pitchcal.video.consensus import consensus_frames
from pitchcal.video.cuts import detect_cuts, frame_signature, signature_distance, view_displacement_px
from pitchcal.video.follow import FollowConfig, KeyframeDetector
from pitchcal.video.io import (
    VideoError,
    VideoInfo,
    VideoReader,
    VideoWriter,
    h264_encoder,
    iter_video,
    probe_video,
)
from pitchcal.video.metrics import cut_precision_recall, projected_jitter_px, second_difference_px
from pitchcal.video.narrow import narrowed_frames, stabilise_checked
from pitchcal.video.overlay import write_overlay_video
from pitchcal.video.pipeline import RAW_NAME, Detector, VideoSummary, process_video
from pitchcal.video.records import FrameCalibration, Shot, StableFrame, read_cameras_jsonl
from pitchcal.video.shots import restabilise_ground, stabilise, stabilise_shot

__all__ = [
    "RAW_NAME",
    "Detector",
    "FollowConfig",
    "FrameCalibration",
    "ImageCheckConfig",
    "ImageCheckSummary",
    "KeyframeDetector",
    "Shot",
    "StableFrame",
    "VideoConfig",
    "VideoError",
    "VideoInfo",
    "VideoReader",
    "VideoSummary",
    "VideoWriter",
    "bundle_adjust_shot",
    "check_with_evidence",
    "check_with_images",
    "narrowed_frames",
    "stabilise_checked",
    "restabilise_ground",
    "consensus_frames",
    "cut_precision_recall",
    "detect_cuts",
    "frame_signature",
    "h264_encoder",
    "iter_video",
    "probe_video",
    "process_video",
    "projected_jitter_px",
    "read_cameras_jsonl",
    "second_difference_px",
    "signature_distance",
    "stabilise",
    "stabilise_shot",
    "view_displacement_px",
    "write_overlay_video",
]
