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
ASPECT_FACTOR = 1.5
"""A frame whose aspect ratio is more than this factor off the model input's is letterboxed into it, not stretched
(:data:`pitchcal.pipeline.detector.ASPECT_TOLERANCE`)."""
NARROW_ASPECT = REFERENCE_WH[0] / REFERENCE_WH[1] / ASPECT_FACTOR
"""Frames narrower than this (width / height, 1.19: portrait and square-ish ones, which the default model
letterboxes) are sized by their height, not their width: a crop of a broadcast keeps its source's pixel scale
along the height (:func:`reference_scale`, :func:`pitchcal.evidence.calibration_size`)."""
POSE_COLUMNS = ("pan_deg", "tilt_deg", "roll_deg", "x_m", "y_m", "z_m", "focal_px")

__all__ = [
    "ASPECT_FACTOR",
    "NARROW_ASPECT",
    "POSE_COLUMNS",
    "REFERENCE_WH",
    "is_narrow",
    "load_pose_table",
    "reference_scale",
]


def is_narrow(image_wh: tuple[int, int]) -> bool:
    """Whether a frame is narrower than :data:`NARROW_ASPECT`, and so sized by its height."""
    w, h = image_wh
    return w / h < NARROW_ASPECT


def reference_scale(image_wh: tuple[int, int]) -> float:
    """Pixels of an ``image_wh`` frame per pixel of the table's 960 x 540 frame: by the width, or for a frame
    narrower than :data:`NARROW_ASPECT` by the height (the focal length of a portrait crop is its source's)."""
    w, h = image_wh
    return h / REFERENCE_WH[1] if is_narrow(image_wh) else w / REFERENCE_WH[0]


@lru_cache(maxsize=1)
def load_pose_table() -> FloatArray:
    """(N, 7) float64 real poses, columns :data:`POSE_COLUMNS` (degrees, metres, pixels at 960 x 540)."""
    ref = resources.files("pitchcal") / "data" / "broadcast_poses.npz"
    with resources.as_file(ref) as path, np.load(path) as z:
        table = np.asarray(z["poses"], dtype=np.float64)
    table.setflags(write=False)
    return table
