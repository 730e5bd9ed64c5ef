"""Pure image geometry for the annotation pipeline (numpy/scipy/OpenCV only, no torch).

- :mod:`pitchcal.geometry.lines`: homogeneous total-least-squares lines, intersections, the two-step refinement.
- :mod:`pitchcal.geometry.conics`: Halir-Flusser ellipse fits, conic-line intersections, tangents via polars.
- :mod:`pitchcal.geometry.homography`: normalised DLT, seeded RANSAC and the trust checks.
"""

from __future__ import annotations

from pitchcal.geometry.conics import EllipseFit, FitFailure, fit_ellipse, intersect_conic_line, tangent_points
from pitchcal.geometry.homography import HomographyFit, dlt, fit_trusted_homography, orientation_signs, ransac
from pitchcal.geometry.lines import LineFit, fit_line, intersect, refined_intersection, segment_extremities

__all__ = [
    "EllipseFit",
    "FitFailure",
    "HomographyFit",
    "LineFit",
    "dlt",
    "fit_ellipse",
    "fit_line",
    "fit_trusted_homography",
    "intersect",
    "intersect_conic_line",
    "orientation_signs",
    "ransac",
    "refined_intersection",
    "segment_extremities",
    "tangent_points",
]
