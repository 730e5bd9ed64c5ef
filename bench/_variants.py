"""Variants of the calibration scored on the same frames (``lines_effect.py``, ``refine_effect.py``): one table of
labelled real frames (completeness, PCK, median px of the labelled points) and one of rendered synthetic frames
(Score, Acc@5, completeness of the SoccerNet metric), one row per variant.

A variant is a name; ``cameras(image)`` answers one camera (or None) per variant for a frame, in the order of the
names, so a bench computes its variants from one model pass per frame.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

REAL_KEYS = ("completeness", "pck@5", "pck@10", "all@10", "median_px")
"""The real-frame table's columns (:func:`pitchcal.evaluate.point_metric.summarise` at 5 and 10 px)."""

Cameras = Callable[[np.ndarray], Sequence[Any]]
"""A BGR frame -> one camera or None per variant."""


def real_frames_table(split: Path, names: Sequence[str], cameras: Cameras, title: Callable[[int], str]) -> list[str]:
    """The labelled frames of ``split`` (``labels.jsonl`` and ``<id>.jpg``, as ``pitchcal import-keypoints``
    writes them) scored per variant: a markdown table headed by ``title(number of frames)`` (called after the
    frames are done), then a blank line."""
    from pitchcal.datasets.kp32 import read_labels
    from pitchcal.evaluate.point_metric import frame_distances, summarise
    from pitchcal.pipeline.images import read_image

    labels = read_labels(split / "labels.jsonl")
    rows: dict[str, list[dict[str, Any]]] = {name: [] for name in names}
    for rec in labels:
        img = read_image(str(split / f"{rec['id']}.jpg"))
        for name, camera in zip(names, cameras(img), strict=True):
            rows[name].append({"predicted": False, "distances": []} if camera is None
                              else {"predicted": True, "distances": frame_distances(camera, rec)})  # fmt: skip
    lines = [f"real frames ({title(len(labels))}): | " + " | ".join(REAL_KEYS) + " |", "|---" * (len(REAL_KEYS) + 1) + "|"]
    for name, rs in rows.items():
        s = summarise(rs, (5, 10))
        lines.append(f"| {name} | " + " | ".join(f"{s[k]:.3f}" for k in REAL_KEYS) + " |")
    return [*lines, ""]


def synthetic_table(seed: int, n: int, names: Sequence[str], cameras: Cameras) -> list[str]:
    """Frames ``0..n-1`` of synthetic set ``seed`` scored per variant (a missed frame counts against the
    completeness, not the accuracy): a markdown table, then a blank line."""
    from pitchcal.evaluate import evaluate_camera
    from pitchcal.synth import render_frame

    acc: dict[str, list[float]] = {name: [] for name in names}
    for i in range(n):
        f = render_frame(seed, i)
        for name, camera in zip(names, cameras(f.image), strict=True):
            if camera is not None:
                acc[name].append(float(evaluate_camera(camera, f.annotation, (960, 540), (5.0,)).accuracy[0]))
    lines = [f"synthetic frames (seed {seed}, {n}): | Score | Acc@5 | completeness |", "|---|---|---|---|"]
    for name, a in acc.items():
        comp = len(a) / n
        lines.append(f"| {name} | {comp * np.mean(a):.4f} | {np.mean(a):.4f} | {comp:.3f} |")
    return [*lines, ""]
