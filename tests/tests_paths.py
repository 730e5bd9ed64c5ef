"""Paths of the fixtures shared by several test modules."""

from __future__ import annotations

from factories import TESTS_DATA

REAL_FRAMES = TESTS_DATA / "real_kp32"
"""Six real broadcast frames with hand-labelled keypoints (CC BY 4.0; see its README)."""
