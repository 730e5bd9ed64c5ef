"""Settings of the marking detector, the matching, the refinement and its acceptance."""

from __future__ import annotations

from dataclasses import dataclass, field

from pitchcal.calibrate.config import SolverConfig

__all__ = [
    "ImageRefineConfig",
]


@dataclass(frozen=True)
class ImageRefineConfig:
    """Settings of the marking detector, the matching and the acceptance (pixels of the calibration frame: 960
    wide, or 540 high for a narrow frame, :mod:`pitchcal.evidence.frame`).

    The acceptance limits were chosen on the real frames of the training clips (detections of the synthetic-only
    model, which never saw them), never on the held-out clips the README reports.

    Attributes:
        tophat_px: side of the top-hat's structuring element (wider than the widest marking, narrower than
            players' bodies).
        grass_only, grass_margin: keep only responses with grass (green above red and blue by ``grass_margin``
            grey levels, or by half the frame's typical greenness when that is less) within the structuring
            element: markings lie on grass, crowds and boards do not. The margin was chosen on the real frames of
            the training clips.
        min_response: grey levels a marking pixel's top-hat exceeds at least.
        relative: ... and at least this many robust standard deviations (MAD) above the frame's median response.
        sample_px: spacing of the samples along each projected marking.
        windows_px: the normal search half-widths of the rounds (shrinking).
        reach_px: a match's marking must continue this far along the sample's tangent on both sides.
        min_matches: fewer matched samples than this in a round stop the refinement.
        align_px, align_window_px: a projected sample is "on a marking" when the centre line of the marking found
            along its normal (searched within ``align_window_px``) lies within ``align_px`` (the alignment share).
        min_gain: the alignment share must grow by at least this for the refined camera to be kept.
        max_keypoint_growth_px: the keypoints' median error may grow by at most this.
        max_shift_px: the projected markings may move by at most this, median over the in-image samples (a
            neighbouring line is further away).
        keypoint_weight: weight of a keypoint's squared residual (x its confidence) against a marking sample's.
        loss_scale_px: soft-L1 scale of the residuals. k1_prior_sigma: prior of k1 around the start's value.
        k1_evidence_z, k1_cell_m: k1 is kept only where the image determines it: |k1| above this many standard
            errors, the error from the data alone with the samples in each ``k1_cell_m`` square of the pitch (and
            each keypoint) as one cluster of correlated residuals; otherwise the last round is solved again with
            k1 = 0 (a zoom lens on a narrow view bends the markings too little to tell k1 from the focal length).
            0 leaves k1 free in every frame (the behaviour before).
        hold_k1: k1 held at the start camera's value (no prior, no evidence test): following a keyframe's
            camera from frame to frame (:mod:`pitchcal.video.follow`), where a free k1 drifted by 0.1-1.5 a frame
            on a real zoomed-in view, trading against the focal length, and the followed track jumped between
            lens modes.
        max_iterations: Levenberg-Marquardt iterations per round. max_samples: matched samples used per round at most
            (evenly thinned). keypoint_inlier_px: keypoints further than this from the start
            camera are left out. limits: the sanity limits a refined camera must pass. agree_px: a keypoint
            agrees with the returned camera within this distance (a confidence feature).
    """

    tophat_px: int = 11
    grass_only: bool = True
    grass_margin: int = 20
    min_response: float = 10.0
    relative: float = 3.0
    sample_px: float = 6.0
    windows_px: tuple[float, ...] = (10.0, 4.0)
    reach_px: float = 3.0
    min_matches: int = 20
    align_px: float = 1.5
    align_window_px: float = 6.0
    min_gain: float = 0.005
    max_keypoint_growth_px: float = 5.0
    max_shift_px: float = 12.0
    keypoint_weight: float = 0.5
    loss_scale_px: float = 2.0
    k1_prior_sigma: float = 0.05
    k1_evidence_z: float = 3.0
    k1_cell_m: float = 15.0
    hold_k1: bool = False
    max_iterations: int = 6
    max_samples: int = 200
    keypoint_inlier_px: float = 10.0
    agree_px: float = 5.0
    limits: SolverConfig = field(default_factory=SolverConfig)
