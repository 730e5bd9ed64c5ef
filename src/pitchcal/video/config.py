"""The stabiliser's settings, one frozen object shared by every stage."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["VideoConfig"]


@dataclass(frozen=True)
class VideoConfig:
    """Every threshold of the video stabiliser (pixel values are for a 960-pixel-wide frame and scale with it).

    Attributes:
        cut_distance: absolute signature distance above which a boundary may be a cut.
        cut_ratio: ... and it must exceed this multiple of the median distance of its neighbours.
        cut_context: neighbours on each side for that median.
        cut_jump_px: a camera jump larger than this between consecutive frames (both sides consistent) is a cut,
            when the signature distance there is also at least ``cut_jump_distance`` and 3x its local median.
        min_shot_frames: shorter shots are merged into the previous one unless the cut is certain.
        smooth: smooth and fill (False: per-frame cameras as they are, only shot ids).
        window: half-width of the smoother in frames (the output lags the input by at most this).
        fixed_centre: estimate one camera centre per shot.
        refine_k1: fit the shot's radial k1 in the adjustment (when most frames give keypoints). Off: on
            synthetic sequences it wandered (±5 % at the corner) with 2 px keypoint noise and cost Acc@5; the
            median of the frames' own k1 is steadier.
        centre_gate_m: frames whose own centre is further than max(this, 4x the median spread) from the shot's
            median centre are wrong cameras: left out of the adjustment and replaced (with a fixed centre).
        centre_fallback_px: a shot whose bundle adjustment leaves a median residual above this (and 2x the
            per-frame one) is not a fixed-centre shot; its frames keep free poses.
        inlier_px: keypoints further than this from their own frame's camera are not used.
        outlier_px: a measured frame further than this from the smoothed camera (median over its view) is an
            outlier and replaced by the smoothed value.
        min_keypoints: frames with fewer inlier keypoints use pseudo-points from their camera instead.
        max_points_per_frame: cap on observations per frame in the bundle adjustment.
        fill_gaps: give frames without a camera the interpolated one inside their shot.
        filled_confidence: factor applied to the neighbours' confidence for filled frames.
        min_shot_inliers, min_inlier_share: a shot where fewer measured cameras than max(these) agree with the
            smoothed track is a low-agreement shot: it is stabilised again from its largest consensus (the
            frames that fit one tripod centre, :func:`pitchcal.video.consensus.consensus_frames`), every frame gets a camera, and all
            confidences of the shot are scaled by the consensus share.
        consensus_px: a frame is consistent with a candidate centre when its observations, refitted with the
            centre fixed there (rotation and focal free), leave a median residual below this.
        consensus_candidates: candidate centres tried (the most confident frames', then spread over the shot).
        extrapolate_frames: beyond a shot's first / last inlier frame its track goes on with the end velocity,
            damped with this time constant (frames; 0: held constant).
        plausible_confidence: in a shot without a consensus, only per-frame cameras at least this confident fill
            the other frames (below 0.05 the default model's cameras were wrong 94 % of the time, from 0.1 right
            81 %); a shot with none is neither smoothed nor filled (its per-frame cameras kept as they are), and a
            frame without a camera whose nearest measured neighbours are below it (interpolated) is not filled.
        ground: stabilise the image of the pitch (:mod:`pitchcal.video.ground`): smooth the projected pitch
            grid over the shot and fit each frame's camera to it (off: the smoothed camera parameters as they are;
            on real broadcast footage those trade centre, zoom and lens and fit the markings worse).
        ground_step_m: spacing of that pitch grid.
        ground_window: half-width in frames of that smoother (0: ``window``).
        ground_degree: its local polynomial's degree (1 or 2).
        ground_alignment_scale: in that smoothing, a frame whose share of markings on marking pixels is this far
            below the best within the window weighs e^-1 of it (:func:`pitchcal.video.ground.alignment_weights`;
            0: confidences only).
        check_images: after stabilising, judge every camera by the frame's own marking pixels
            (:func:`pitchcal.video.check.check_with_images`): a stabilised camera that fits clearly worse than the
            frame's per-frame camera gives way to it, a filled camera off the markings becomes null.
        narrow_window: the ground smoother's half-width within ``±window`` frames of a frame where that check
            puts the per-frame camera back (the smoother lags a fast pan or zoom there): the ground step runs again
            with it around them, and the check judges them again (:mod:`pitchcal.video.narrow`; 0: off).
    """

    cut_distance: float = 0.25
    cut_ratio: float = 4.0
    cut_context: int = 6
    cut_jump_px: float = 120.0
    cut_jump_distance: float = 0.03
    min_shot_frames: int = 3
    smooth: bool = True
    window: int = 8
    fixed_centre: bool = True
    refine_k1: bool = False
    centre_gate_m: float = 3.0
    centre_fallback_px: float = 6.0
    inlier_px: float = 8.0
    outlier_px: float = 25.0
    min_keypoints: int = 6
    max_points_per_frame: int = 24
    fill_gaps: bool = True
    filled_confidence: float = 0.5
    min_shot_inliers: int = 3
    min_inlier_share: float = 0.3
    consensus_px: float = 6.0
    consensus_candidates: int = 12
    plausible_confidence: float = 0.1
    extrapolate_frames: float = 16.0
    ground: bool = True
    ground_step_m: float = 4.0
    ground_window: int = 0
    ground_degree: int = 2
    ground_alignment_scale: float = 0.04
    check_images: bool = True
    narrow_window: int = 4
