"""The retries of an annotation with one inconsistent class: derived again without the class that the
homography of everything else disowns (a mislabelled or badly drawn class must not cost the whole image its fill
or its keypoints)."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np

from pitchcal.annotations.annotation_homography import class_residuals
from pitchcal.annotations.result import Derived
from pitchcal.geometry.homography_refine import AnnotationHomography
from pitchcal.pitch import Marking, Pitch

FloatArray = np.ndarray
Rederive = Callable[[Mapping], Derived]
"""The derivation of a reduced annotation with the same options, never retrying itself."""

OUTLIER_CLASS_PX = 6.0
"""A class this far (median, px) off the homography of all the others is dropped as inconsistent."""
MIN_CLASSES_AFTER_DROP = 4
"""At least this many annotated ground classes must remain after dropping one."""


def without_outlier_class(
    annotation: Mapping,
    classes: Mapping[Marking, FloatArray],
    raw_names: Mapping[int, str],
    rejected: AnnotationHomography,
    pitch: Pitch,
    rederive: Rederive,
) -> Derived | None:
    """The image derived again without the one class the robust homography of everything disowns most, or None.

    Tried only when that class is more than ``OUTLIER_CLASS_PX`` (median) off the robust fit of everything and
    the others still give at least ``MIN_CLASSES_AFTER_DROP`` ground classes; accepted only when the derivation
    without the class finds a homography that passes every gate and the class is more than ``OUTLIER_CLASS_PX``
    off that one too: a genuinely inconsistent class, not a marginal fit.
    """
    res = class_residuals(rejected.h, classes, pitch)
    res = {m: r for m, r in res.items() if math.isfinite(r)}
    if len(res) < MIN_CLASSES_AFTER_DROP + 1:
        return None
    worst = max(res, key=lambda m: res[m])
    if not res[worst] > OUTLIER_CLASS_PX:
        return None  # even the robust fit of everything does not disown it: no outlier class to find
    name = raw_names.get(id(classes[worst]))
    found = _derived_without(annotation, name, worst, classes, pitch, rederive)
    if found is None:
        return None
    sub, off = found
    if not off > OUTLIER_CLASS_PX:
        return None
    sub.warnings.insert(
        0,
        f"{name}: inconsistent with the rest of the annotation (median {off:.1f} px off the homography of the "
        "other classes): image derived without it",
    )
    return sub


def _derived_without(
    annotation: Mapping,
    name: str | None,
    marking: Marking,
    classes: Mapping[Marking, FloatArray],
    pitch: Pitch,
    rederive: Rederive,
) -> tuple[Derived, float] | None:
    """The image derived again without class ``name`` (no further retries) and how far (median px) that class
    lies off the homography of the rest; None when the name is unknown or the rest has no trusted homography."""
    if name is None or name not in annotation:
        return None
    sub = rederive({k: v for k, v in annotation.items() if k != name})
    if sub.homography is None:
        return None
    off = class_residuals(sub.homography, {marking: classes[marking]}, pitch).get(marking, math.nan)
    return sub, off


def without_mislabelled_class(
    annotation: Mapping,
    classes: Mapping[Marking, FloatArray],
    raw_names: Mapping[int, str],
    pitch: Pitch,
    rederive: Rederive,
) -> Derived | None:
    """For a label set with mixed orientations: the image derived without the one straight class whose removal
    leaves a consistent set (no reflection, no repair) with a homography that passes every gate and that the class
    itself misses by more than ``OUTLIER_CLASS_PX``; None when no class or more than one class qualifies (then the
    geometry cannot tell which label is wrong and the image stays rejected)."""
    found: list[Derived] = []
    straight = [m for m in classes if not m.is_conic and not m.is_goal]
    if len(straight) < MIN_CLASSES_AFTER_DROP + 1:
        return None
    for m in straight:
        name = raw_names.get(id(classes[m]))
        got = _derived_without(annotation, name, m, classes, pitch, rederive)
        if got is None or got[0].reflection is not None:
            continue
        sub, off = got
        if off > OUTLIER_CLASS_PX:
            sub.warnings.insert(
                0,
                f"{name}: mislabelled, inconsistent with the rest of the annotation (median {off:.1f} px off the "
                "homography of the other classes): left out",
            )
            found.append(sub)
    return found[0] if len(found) == 1 else None
