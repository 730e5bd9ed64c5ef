"""Private helpers of the annotation stages: memoised deterministic fits, the quality of a std, box tests."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from pitchcal.geometry.homography import HomographyFit, fit_trusted_homography
from pitchcal.geometry.homography_refine import AnnotationHomography, fit_annotation_homography
from pitchcal.geometry.lines import LineFit, fit_line

FloatArray = np.ndarray

CLICK_SIGMA_PX = 1.0
"""Assumed std of an annotator's click (px): the floor of every propagated uncertainty."""

Box = tuple[float, float, float, float]
"""(x min, y min, x max, y max) px, inclusive."""


def quality_from_std(std: float) -> float:
    """Confidence in [0, 1] from a position std (px): 0.8 at 1 px, 0.5 at 2 px, 0.2 at 4 px.

    >>> quality_from_std(2.0)
    0.5
    """
    return 1.0 / (1.0 + (std / 2.0) ** 2)


def in_box(p: FloatArray, box: Box) -> bool:
    """Point ``p`` (2,) px lies in ``box`` (bounds included).

    >>> in_box(np.array([1.0, 2.0]), (0.0, 0.0, 1.0, 1.0))
    False
    """
    return bool(box[0] <= p[0] <= box[2] and box[1] <= p[1] <= box[3])


def _key(*arrays: FloatArray) -> tuple[bytes, ...]:
    """Exact content key of float arrays (shape included), for reusing deterministic fits."""
    out: list[bytes] = []
    for a in arrays:
        a = np.ascontiguousarray(a, dtype=np.float64)
        out += [str(a.shape).encode(), a.tobytes()]
    return tuple(out)


class FitCache:
    """Per :func:`~pitchcal.annotations.derive` call: the deterministic homography fits by exact input, so that the
    fill does not redo the RANSAC and the annotation refinement that the annotation-homography step already ran on
    the same points (it does whenever that homography was rejected)."""

    def __init__(self) -> None:
        self._trusted: dict[tuple[bytes, ...], HomographyFit | None] = {}
        self._annotation: dict[tuple[bytes, ...], AnnotationHomography | None] = {}

    def trusted(self, src: FloatArray, dst: FloatArray) -> HomographyFit | None:
        """:func:`fit_trusted_homography` (``min_inliers=4``); a fresh copy each time (callers modify it)."""
        key = _key(src, dst)
        if key not in self._trusted:
            self._trusted[key] = fit_trusted_homography(src, dst, min_inliers=4)
        fit = self._trusted[key]
        return None if fit is None else replace(fit, reasons=list(fit.reasons))

    def annotation(
        self,
        h0: FloatArray,
        src: FloatArray,
        dst: FloatArray,
        lines_obs: list[tuple[FloatArray, FloatArray]],
        conics_obs: list[tuple[FloatArray, FloatArray]],
    ) -> AnnotationHomography | None:
        """:func:`fit_annotation_homography` with the default options (the result is never modified)."""
        key = (
            _key(h0, src, dst)
            + tuple(b for w, q in lines_obs for b in _key(w, q))
            + (b"|",)
            + tuple(b for w, q in conics_obs for b in _key(w, q))
        )
        if key not in self._annotation:
            self._annotation[key] = fit_annotation_homography(h0, src, dst, lines_obs, conics_obs)
        return self._annotation[key]


_LINE_FITS: dict[tuple[tuple[int, ...], bytes], LineFit | None] = {}
"""Content-keyed memo of :func:`fit_line` (deterministic): the relabellings, the remap test, the line-conic
points and the line targets fit the same point arrays again."""


def line_fit(points: FloatArray) -> LineFit | None:
    """:func:`pitchcal.geometry.lines.fit_line`, memoised by the exact content of ``points`` (N, 2)."""
    a = np.ascontiguousarray(points, dtype=np.float64)
    key = (a.shape, a.tobytes())
    try:
        return _LINE_FITS[key]
    except KeyError:
        pass
    if len(_LINE_FITS) > 4096:
        _LINE_FITS.clear()
    fit = _LINE_FITS[key] = fit_line(a)
    return fit
