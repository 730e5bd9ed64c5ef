"""Stage 1: a SoccerNet annotation file -> the annotated pixels of each known class, invalid points dropped."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pitchcal.geometry.lines import unique_points
from pitchcal.pitch import Marking

FloatArray = np.ndarray

MAX_ABS_NORMALISED = 2.0
"""Normalised coordinates beyond [-1, 2] are treated as invalid (a little outside [0, 1] is normal)."""


class AnnotationError(ValueError):
    """An annotation file that cannot be used at all (unreadable, not JSON, not a ``{class: [points]}`` object)."""


def load_annotation(path: str | Path) -> dict[str, list[dict]]:
    """Read a SoccerNet annotation JSON (``{class: [{"x", "y"}, ...]}``, normalised).

    Raises:
        AnnotationError: unreadable file, invalid JSON, or not a mapping of class names to lists.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise AnnotationError(f"cannot read {p}: {exc}") from exc
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise AnnotationError(f"not valid JSON: {exc}") from exc
    if not isinstance(data, dict):
        raise AnnotationError(f"expected an object of classes, got {type(data).__name__}")
    for k, v in data.items():
        if not isinstance(v, list):
            raise AnnotationError(f"class {k!r}: expected a list of points, got {type(v).__name__}")
    return data


def parse_classes(
    annotation: Any, w: int, h: int, warnings: list[str]
) -> tuple[dict[Marking, FloatArray], list[str]]:
    """The annotated pixels of each known class and the names of the unknown classes.

    Pixels are x·(W−1), y·(H−1); invalid, non-finite and duplicate points are dropped, each with a warning
    (appended to ``warnings``), as are the notes on unknown classes and single-point straight classes.

    Args:
        annotation: the parsed ``<id>.json`` (anything: a non-mapping gives no classes and a warning).
        w, h: the pixel frame.

    Returns:
        ``({marking: (N, 2) float64 px}, [unknown class name, ...])``.
    """
    classes: dict[Marking, FloatArray] = {}
    unknown: list[str] = []
    if not isinstance(annotation, Mapping):
        warnings.append(f"annotation is not a mapping of classes ({type(annotation).__name__})")
        return classes, unknown
    for name, pts in annotation.items():
        try:
            marking = Marking.from_name(str(name))
        except KeyError:
            unknown.append(str(name))
            continue
        if not isinstance(pts, list | tuple):
            warnings.append(f"{marking.value}: points are not a list")
            continue
        xy = []
        bad = 0
        for p in pts:
            try:
                x, y = float(p["x"]), float(p["y"])
            except (TypeError, KeyError, ValueError):
                bad += 1
                continue
            if (
                not (math.isfinite(x) and math.isfinite(y))
                or max(abs(x - 0.5), abs(y - 0.5)) > MAX_ABS_NORMALISED - 0.5
            ):
                bad += 1
                continue
            xy.append((x * (w - 1), y * (h - 1)))
        if bad:
            warnings.append(f"{marking.value}: {bad} invalid point(s) dropped")
        if not xy:
            warnings.append(f"{marking.value}: no valid points")
            continue
        arr = np.array(xy, dtype=np.float64)
        uniq = unique_points(arr, tol=1e-3)
        if len(uniq) < len(arr):
            warnings.append(f"{marking.value}: {len(arr) - len(uniq)} duplicate point(s) dropped")
        classes[marking] = uniq
    if unknown:
        warnings.append(f"unknown classes kept aside: {sorted(unknown)}")
    for m, p in classes.items():
        if not m.is_conic and len(p) < 2:
            warnings.append(f"{m.value}: a single point, no line")
    return classes, unknown
