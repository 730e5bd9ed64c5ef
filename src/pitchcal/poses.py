"""The shipped table of real broadcast camera poses: a prior for camera sampling and for calibration.

``pitchcal/data/broadcast_poses.npz`` holds the plausible cameras of ``broadcast-cameras-sn23.jsonl`` (2,444 real
SoccerNet broadcast cameras, made by ``tools/make_pose_table.py``) as pan, tilt, roll, position and focal length at
960 x 540. The synthetic-frame sampler draws from it; the calibration engine's last rescue searches its camera
positions when a frame has too few keypoints to determine a camera alone.
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources

import numpy as np

FloatArray = np.ndarray

REFERENCE_WH = (960, 540)
"""Image size the pose table's focal lengths refer to; cameras for other sizes are rescaled."""
POSE_COLUMNS = ("pan_deg", "tilt_deg", "roll_deg", "x_m", "y_m", "z_m", "focal_px")

__all__ = ["POSE_COLUMNS", "REFERENCE_WH", "load_pose_table"]


@lru_cache(maxsize=1)
def load_pose_table() -> FloatArray:
    """(N, 7) float64 real poses, columns :data:`POSE_COLUMNS` (degrees, metres, pixels at 960 x 540)."""
    ref = resources.files("pitchcal") / "data" / "broadcast_poses.npz"
    with resources.as_file(ref) as path, np.load(path) as z:
        table = np.asarray(z["poses"], dtype=np.float64)
    table.setflags(write=False)
    return table
