"""Shared test helpers: real broadcast cameras and paths to the shared data set."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from pitchcal.camera import Camera

TESTS_DATA = Path(__file__).parent / "data"
SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
SN22_DEV = SHARED_DATA / "sn22-dev"


def broadcast_cameras(n: int | None = None) -> list[Camera]:
    """Real SoccerNet broadcast cameras (960x540) from the shipped fixture (50 poses of the SN23 set)."""
    cams = []
    for line in (TESTS_DATA / "broadcast_cameras_50.jsonl").read_text().splitlines():
        if line.strip():
            cams.append(Camera.from_dict(json.loads(line)))
    return cams[:n] if n is not None else cams


def require_shared(path: Path = SHARED_DATA) -> Path:
    """Skip the calling test with a message when the shared data set is absent."""
    if not path.exists():
        pytest.skip(f"shared data not found at {path}")
    return path


def random_ground_points(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([rng.uniform(-52.5, 52.5, n), rng.uniform(-34, 34, n), np.zeros(n)])


TINY_TRAIN: dict = {
    "data": {
        "input_wh": [128, 72],
        "frames_per_epoch": 4,
        "val_frames": 2,
        "batch_size": 2,
        "synth": {"image_wh": [128, 72], "supersample": 1},
    },
    "model": {"head_channels": 8},
    "stages": [{"loss": "ce", "max_epochs": 1}],
    "threads": 1,
    "log_every": 1,
}
"""A training config a CPU runs in seconds: 128x72 synthetic frames, 2 steps per epoch, 1 epoch."""


Detect = Callable[[Any, list[np.ndarray]], tuple[np.ndarray, Any]]


def detector_methods(detect: Detect) -> dict[str, Callable[..., Any]]:
    """A Detector's model methods all made of one ``detect(self, imgs) -> (keypoints, lines)`` (a test's oracle):
    the plain pass, and both passes of the adaptive flip test (the mirrored pass detects the images again)."""
    return {
        "detect": detect,
        "detect_direct": lambda self, imgs: (*detect(self, imgs), None),
        "detect_mirrored": lambda self, imgs, direct, which: detect(self, [imgs[i] for i in which]),
    }


@contextmanager
def every_detector(detect: Detect) -> Iterator[None]:
    """Every Detector (the CLI builds its own) detects with ``detect`` meanwhile."""
    from pitchcal.pipeline.detector import Detector

    saved = {name: getattr(Detector, name) for name in ("detect", "detect_direct", "detect_mirrored")}
    for name, fn in detector_methods(detect).items():
        setattr(Detector, name, fn)
    try:
        yield
    finally:
        for name, fn in saved.items():
            setattr(Detector, name, fn)
