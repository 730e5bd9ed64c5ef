"""The GT side of the SoccerNet metric: the class table and the official scaling of an annotation to pixels."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from pitchcal.pitch import MIRROR

FloatArray = np.ndarray  # float64 unless stated; shapes are given in docstrings
IntArray = npt.NDArray[np.int64]

CLASS_ORDER: tuple[str, ...] = tuple(MIRROR)
"""Every class name the metric knows: the 26 pitch classes and 'Goal unknown' / 'Line unknown' (always FN)."""
CLASS_INDEX = {name: i for i, name in enumerate(CLASS_ORDER)}
"""Index of each class name in :data:`CLASS_ORDER`."""


class GroundTruthError(ValueError):
    """A GT annotation that cannot be scored: not a ``{class: [{"x", "y"}, ...]}`` object, or unknown classes."""


@dataclass(frozen=True)
class GroundTruth:
    """A GT annotation in pixels, classes by :data:`CLASS_ORDER` index.

    Attributes:
        classes: (G,) int64 indices into :data:`CLASS_ORDER`, in file order.
        points: (N, 2) float64 pixels of all classes, grouped by class.
        offsets: (G + 1,) int64; class ``g`` owns ``points[offsets[g]:offsets[g + 1]]``.
    """

    classes: IntArray
    points: FloatArray
    offsets: IntArray

    @property
    def names(self) -> list[str]:
        return [CLASS_ORDER[c] for c in self.classes]

    def as_dict(self) -> dict[str, FloatArray]:
        return {
            CLASS_ORDER[c]: self.points[self.offsets[g] : self.offsets[g + 1]]
            for g, c in enumerate(self.classes)
        }


def scale_annotation(annotation: Any, image_wh: tuple[int, int] = (960, 540)) -> GroundTruth:
    """The official ``scale_points``: normalised ``(x, y)`` -> pixels ``(x·(W−1), y·(H−1))``, empty classes dropped.

    Args:
        annotation: the parsed ``<id>.json``: ``{class name: [{"x": float, "y": float}, ...]}``.
        image_wh: (W, H) of the evaluation.

    Raises:
        GroundTruthError: not an object of lists of points, a non-finite coordinate, or a class name the metric
            does not know (the official code would crash on it in ``mirror_labels``).
    """
    if not isinstance(annotation, Mapping):
        raise GroundTruthError(f"annotation must be a JSON object, got {type(annotation).__name__}")
    unknown = [k for k in annotation if k not in CLASS_INDEX]
    if unknown:
        raise GroundTruthError(f"unknown class(es): {', '.join(repr(k) for k in unknown)}")
    classes: list[int] = []
    sizes: list[int] = []
    xs: list[Any] = []
    ys: list[Any] = []
    for name, pts in annotation.items():
        if not isinstance(pts, list):
            raise GroundTruthError(f"class {name!r}: expected a list of points, got {type(pts).__name__}")
        if not pts:
            continue  # the official scale_points drops empty classes
        try:
            xs.extend([p["x"] for p in pts])
            ys.extend([p["y"] for p in pts])
        except (TypeError, KeyError, IndexError):
            bad = next((p for p in pts if not (isinstance(p, Mapping) and "x" in p and "y" in p)), pts)
            raise GroundTruthError(
                f"class {name!r}: a point is not an {{'x', 'y'}} object: {bad!r}"
            ) from None
        classes.append(CLASS_INDEX[name])
        sizes.append(len(pts))
    if not {type(v) for v in xs} | {type(v) for v in ys} <= {float, int}:
        bad = next(v for v in xs + ys if type(v) not in (float, int))
        raise GroundTruthError(f"non-numeric coordinate {bad!r}")
    w, h = image_wh
    points = np.empty((len(xs), 2))
    try:
        points[:, 0] = xs
        points[:, 1] = ys
    except OverflowError:
        raise GroundTruthError("coordinate out of range") from None
    points *= (w - 1, h - 1)  # x·(W−1), y·(H−1): the same IEEE products as the official Python floats
    if not np.isfinite(points).all():
        raise GroundTruthError("non-finite coordinate")
    offsets = np.zeros(len(sizes) + 1, dtype=np.int64)
    np.cumsum(sizes, out=offsets[1:])
    return GroundTruth(np.array(classes, dtype=np.int64), points, offsets)
