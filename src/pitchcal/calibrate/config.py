"""Every threshold of the calibration engine in one frozen dataclass, the paper's values as defaults.

The paper's values (Sportlight, ``../shared/docs/sportlight-reference.md`` §6) are marked "paper"; the rest are
pitchcal's own additions (refinement, lines, duplicate and reflection checks). Load overrides from YAML or JSON
with :func:`load_solver_config`, which rejects unknown keys.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from pitchcal.typed_config import checked_fields

ALGORITHMS = ("opencv", "multiplane", "voter", "iterative_voter")
"""The selectable strategies, in increasing sophistication (the ablation's rows)."""
DISTORTIONS = ("none", "k1", "k1k2")
"""Radial distortion terms the refinement may estimate."""
KEYPOINT_GROUPS = ("line-line", "line-conic", "tangent", "extra")
"""The paper's keypoint groups (:class:`pitchcal.pitch.KeypointGroup` values)."""


@dataclass(frozen=True)
class SolverConfig:
    """Settings of :func:`pitchcal.calibrate.calibrate`. Pixel thresholds are in pixels of ``image_size``."""

    # --- strategy
    algorithm: str = "iterative_voter"
    """One of :data:`ALGORITHMS` (paper: iterative_voter)."""
    keypoint_groups: tuple[str, ...] = KEYPOINT_GROUPS
    """Keypoint groups fed to the solver (the paper's Table 1 ablation uses subsets)."""
    conf_thresh: float = 0.5
    """Keypoints with confidence above this are used by the single-level algorithms (paper: 0.5)."""
    conf_threshs: tuple[float, ...] = (0.5, 0.35, 0.2)
    """Decreasing confidence levels of the iterative voter (paper: 0.5, 0.35, 0.2)."""

    # --- point-set requirements
    min_points: int = 5
    """Fewer usable keypoints than this: TOO_FEW_POINTS (paper: more than 5 needed, i.e. 6; we accept 5)."""
    min_points_per_plane: int = 6
    """A planar view is passed to calibrateCamera only with at least this many points (paper: 6)."""
    min_ground_points: int = 4
    """Fewer ground points than this (after the other checks) is a DEGENERATE_PLANE when points remain."""
    min_spread_m: float = 1.0
    """Ground points whose second principal extent (RMS, metres) is below this are collinear: DEGENERATE_PLANE."""
    duplicate_px: float = 0.5
    """Keypoints closer than this to another keypoint are a collapsed fill and are dropped (pitchcal)."""
    symmetric_conflict_px: float = 12.0
    """Two keypoints that the pitch's 180° rotation maps onto each other, detected within this distance: a
    detector unsure which goal it sees fired both labels. The frame is then also calibrated with only the
    left-half and with only the right-half label of each such pair, and the camera with the lowest truncated
    error over all the points wins (pitchcal; 0 switches it off). Annotation keypoints never trigger it."""

    # --- voter (paper)
    max_rmse_px: float = 55.0
    """A voter candidate is accepted only with a mean reprojection error below this (paper: 55)."""
    prefer_all_px: float = 5.0
    """The "all points" candidate wins when its error is below this (paper: max_rmse_rel = 5)."""
    ransac_threshold_px: float = 5.0
    """Inlier threshold of the "accurate" candidate's homography filter (paper: 5)."""
    ransac_iterations: int = 200
    """Random 4-point samples of the seeded RANSAC (all subsets are enumerated when there are fewer)."""
    seed: int = 0
    """Seed of every random choice (RANSAC), so results are deterministic."""
    homography_fallback_px: float = 26.0
    """A homography camera is the fallback when its mean error is below this (paper: 26, hard-coded there)."""
    candidate_error_cap_px: float = 30.0
    """Per-point error cap of the truncated mean that ranks voter candidates over all points (pitchcal)."""

    # --- sanity limits (paper)
    min_focal_px: float = 10.0
    max_focal_px: float = 20000.0
    max_abs_xy_m: float = 250.0
    """The camera must lie within this distance of the centre in x and in y (paper: 250)."""
    max_height_m: float = 100.0
    """The camera must be below this height (paper: 100)."""
    min_height_m: float = 0.0
    """The camera must be above this height over the ground (paper: 0, i.e. above the pitch)."""
    check_orientation: bool = True
    """Detect reflected (non-realisable) ground point sets by the orientation of their homography (pitchcal)."""
    repair_reflected: bool = True
    """Try the top/bottom and left/right relabellings of a reflected set (pitchcal)."""

    # --- lines (pitchcal's "+lines")
    use_line_intersections: bool = True
    """Fill missing line-line keypoints from the intersections of the given lines (also outside the image)."""
    fill_only_below: int = 0
    """Fill from lines only when fewer keypoints than this are present; 0 = always fill missing ones."""
    line_point_confidence: float = 1.0
    """Confidence given to keypoints filled from line intersections inside the image (+ ``fill_margin_px``)."""
    outside_point_confidence: float = 0.3
    """Confidence of intersections outside the image: extrapolated (and bent by distortion), so only the
    iterative voter's lower levels use them, when the in-image points do not suffice."""
    max_corner_gap_px: float = 60.0
    """An in-image intersection must lie within this distance of points of both of its lines."""
    fill_margin_px: float = 3.0
    """Margin around the image within which an intersection counts as inside."""
    max_intersection_factor: float = 2.0
    """Intersections farther than this many image diagonals from the image centre are dropped."""
    min_line_angle_deg: float = 3.0
    """Lines meeting at a smaller angle give no intersection (ill-conditioned)."""

    # --- refinement (pitchcal)
    refine: bool = True
    """Joint least-squares refinement of f, R, C (and distortion) over keypoints, lines and conics."""
    distortion: str = "k1"
    """Radial terms estimated by the refinement, one of :data:`DISTORTIONS`."""
    refine_loss: str = "soft_l1"
    """scipy ``least_squares`` robust loss."""
    refine_loss_scale_px: float = 3.0
    """Soft threshold (px) of the robust loss over keypoints only."""
    refine_loss_scale_lines_px: float = 8.0
    """Soft threshold (px) of the robust loss when line/conic points are used (many more observations)."""
    refine_inlier_px: float = 15.0
    """Keypoints within this error of the initial camera enter the refinement."""
    refine_gate_px: float = 40.0
    """Line and conic points farther than this from the initial camera's projection are left out."""
    refine_line_weight: float = 1.0
    """Weight of a line/conic point distance relative to one keypoint coordinate residual."""
    refine_keypoint_groups: tuple[str, ...] = KEYPOINT_GROUPS
    """Keypoint groups the refinement fits (the solver may use more)."""
    refine_keypoint_weight: float = 0.3
    """Weight of the keypoint residuals when line/conic points are given (1 without them)."""
    refine_confidence_power: float = 1.0
    """Keypoint residuals are weighted by confidence ** this in the refinement (0: unweighted); annotation
    keypoints have confidence 1, so only a detector's output is affected."""
    refine_max_nfev: int = 80
    """Evaluation budget of the refinement (per stage)."""
    refine_ftol: float = 1e-5
    """The refinement stops when an iteration lowers the robust cost by less than this fraction (scipy's
    ``ftol``): a speed/accuracy knob. Measured with 1e-4 instead: on the 400 sn22-dev annotations with lines 14.7
    instead of 20.6 evaluations per refinement, 1.28x less CPU time, Score 0.9335 instead of 0.9333; keypoints
    only Score 0.8224 instead of 0.8235; the shipped detector on synthetic held-out frames, refined against the
    image, 0.874 instead of 0.876. The default keeps the numbers measured so far."""
    refine_line_samples: int = 9
    """Samples per straight marking in the refinement (2 suffice without distortion)."""
    refine_circle_samples: int = 64
    """Samples of the full centre circle (penalty arcs get a proportional number)."""
    distortion_prior_sigma: float = 0.1
    """Gaussian prior width on k1, k2 (keeps them sane with few points)."""
    roll_prior_deg: float = 0.3
    """Width of a Gaussian prior on the roll (the image x axis's elevation); 0 switches it off."""
    distortion_min_keypoints: int = 12
    """Without line/conic points, distortion is estimated only from at least this many keypoints."""
    max_abs_distortion: float = 1.0
    """Bounds on |k1|, |k2|."""
    rescue: bool = True
    """When the strategy fails for lack of points: retry with 4-point planar views and, with lines, a joint
    point + line homography, each refined on everything (pitchcal)."""
    rescue_ransac_iterations: int = 300
    """4-point samples of the last rescue, a camera RANSAC over all points with the sanity limits inside the
    loop (for detector output with outliers or label swaps); 0 switches it off (pitchcal)."""
    rescue_inlier_px: float = 10.0
    """Reprojection error within which a point supports a camera RANSAC sample."""
    pose_prior_min_points: int = 4
    """The very last rescue, from the positions of real broadcast cameras, needs at least this many keypoints
    (3 determine rotation and focal length at a known position, a 4th checks them); 0 switches it off
    (pitchcal)."""
    pose_prior_sigma_m: float = 5.0
    """Width of the Gaussian prior that keeps that rescue's camera near a real camera position."""
    recheck_max_points: int = 12
    """A camera found from at most this many usable keypoints that leaves ``recheck_unexplained`` of them
    beyond ``rescue_inlier_px`` (or explains the rest worse than ``recheck_rmse_px``) is checked against the
    pose prior's camera: with few points one outlier can pull every voter candidate; the lower truncated error
    over all usable points wins (pitchcal). 0 switches the check off."""
    recheck_unexplained: int = 2
    """A few-point camera that leaves this many keypoints beyond ``rescue_inlier_px`` is rechecked."""
    recheck_rmse_px: float = 4.0
    """RMS error of the explained keypoints above which a few-point camera is rechecked."""
    judge_slack_points: float = 2.0
    """With a judge (``calibrate(judge=...)``: evidence beyond the keypoints, such as the image's marking
    pixels), candidate cameras (the symmetric splits, the rescue starts, a rechecked camera and the pose prior's)
    whose truncated keypoint error is within this many unexplained points (x ``rescue_inlier_px``²) of the best
    one's are ones the keypoints cannot tell apart: the judge picks among them (pitchcal)."""
    min_points_for_refinement: int = 6
    """Fewer keypoint + line observations than this: the refinement is skipped (paper: 6)."""

    # --- result gates and confidence (pitchcal)
    max_final_rmse_px: float = 55.0
    """The final camera's keypoint error above this is RMSE_TOO_HIGH."""
    confidence_error_scale_px: float = 4.0
    """Error at which the confidence falls to exp(-1) of its error factor."""
    confidence_points_scale: float = 6.0
    """Number of observations at which the count factor reaches 1 - exp(-1)."""
    confidence_spread_scale: float = 0.25
    """Fraction of the image box covered by the observations at which the spread factor saturates."""

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {self.algorithm!r}")
        if self.distortion not in DISTORTIONS:
            raise ValueError(f"distortion must be one of {DISTORTIONS}, got {self.distortion!r}")
        unknown = set(self.keypoint_groups) - set(KEYPOINT_GROUPS)
        if unknown:
            raise ValueError(f"unknown keypoint groups {sorted(unknown)}; known: {KEYPOINT_GROUPS}")
        if not self.conf_threshs:
            raise ValueError("conf_threshs must not be empty")
        if self.min_focal_px >= self.max_focal_px:
            raise ValueError("min_focal_px must be below max_focal_px")

    @property
    def usable_confidence(self) -> float:
        """Keypoints above this confidence are usable: the lowest level any strategy of this config works at."""
        return min((*self.conf_threshs, self.conf_thresh))

    @property
    def fewest_points(self) -> int:
        """Fewer usable keypoints than this (lines filling none in) fail with TOO_FEW_POINTS."""
        return max(self.min_points, 4)

    def with_overrides(self, overrides: Mapping[str, Any]) -> SolverConfig:
        """A copy with some fields replaced, each value type-checked against its field (the strict loader of
        :mod:`pitchcal.typed_config`: ``"55"`` is not a number, ``"no"`` not a bool); unknown keys and wrong types
        raise ``ValueError`` naming them."""
        return replace(self, **checked_fields(SolverConfig, overrides, "SolverConfig"))


def load_solver_config(path: str | Path) -> SolverConfig:
    """Read a YAML (``.yaml``/``.yml``) or JSON file of SolverConfig fields; unknown keys are an error.

    Raises:
        ValueError: unknown keys, a non-mapping document or invalid values.
    """
    p = Path(path)
    text = p.read_text()
    if p.suffix.lower() in (".yaml", ".yml"):
        import yaml

        data = yaml.safe_load(text)
    else:
        data = json.loads(text)
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ValueError(f"{p}: expected a mapping of SolverConfig fields, got {type(data).__name__}")
    return SolverConfig().with_overrides(data)
