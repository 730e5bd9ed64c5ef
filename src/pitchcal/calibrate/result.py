"""What the calibration engine returns: a camera or the reason there is none, plus quality figures."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from pitchcal.camera import Camera
from pitchcal.pitch import NUM_KEYPOINTS


class FailReason(Enum):
    """Why no camera was produced. Data-caused failures are results, never exceptions."""

    TOO_FEW_POINTS = "too_few_points"
    """Fewer usable keypoints than ``SolverConfig.min_points``."""
    DEGENERATE_PLANE = "degenerate_plane"
    """The points do not constrain a camera: collinear, one goal plane only, no usable planar view."""
    FOCAL_OUT_OF_RANGE = "focal_out_of_range"
    CAMERA_BELOW_PITCH = "camera_below_pitch"
    """The camera would be below ``min_height_m`` (under the pitch or on it)."""
    OUT_OF_BOUNDS = "out_of_bounds"
    """The camera would be farther than ``max_abs_xy_m`` from the centre or higher than ``max_height_m``."""
    RMSE_TOO_HIGH = "rmse_too_high"
    REFLECTED = "reflected"
    """The ground points are a mirror image of the pitch (a label swap no camera can produce)."""
    INVALID_INPUT = "invalid_input"
    """Non-finite or out-of-range values in the input (infinite coordinates, bad confidences)."""
    UNEXPECTED = "unexpected"
    """An exception in a batch run, recorded by the CLI's per-frame loop with its type."""


@dataclass
class CalibrationResult:
    """The outcome of one calibration.

    Attributes:
        camera: the camera, or None when it failed (then ``reason`` says why).
        reason: None on success.
        rmse: mean reprojection error (px) of the inlier keypoints under ``camera`` (inf when none).
        inliers: (57,) bool, keypoints the final camera explains (within ``refine_inlier_px``).
        algorithm: the strategy and candidate that produced the camera, e.g. ``"iterative_voter/all+refine"``.
        confidence: in [0, 1]; 0 on failure. Larger means the camera is more likely right.
        timings: seconds per stage (``"total"`` always present).
        diagnostics: free-form details (dropped duplicates, relabelling, refinement costs, candidate errors).
    """

    camera: Camera | None
    reason: FailReason | None
    rmse: float = float("inf")
    inliers: np.ndarray = field(default_factory=lambda: np.zeros(NUM_KEYPOINTS, dtype=bool))
    algorithm: str = ""
    confidence: float = 0.0
    timings: dict[str, float] = field(default_factory=dict)
    diagnostics: dict[str, Any] = field(default_factory=dict)

    def __bool__(self) -> bool:
        return self.camera is not None

    @classmethod
    def failure(
        cls, reason: FailReason, algorithm: str = "", diagnostics: dict[str, Any] | None = None
    ) -> CalibrationResult:
        """A result without a camera."""
        return cls(camera=None, reason=reason, algorithm=algorithm, diagnostics=dict(diagnostics or {}))
