"""Pure image geometry for the annotation pipeline (numpy/scipy/OpenCV only, no torch).

- :mod:`pitchcal.geometry.lines`: homogeneous total-least-squares lines, intersections, the two-step refinement.
- :mod:`pitchcal.geometry.conics`: Halir-Flusser ellipse fits, conic-line intersections, tangents via polars.
- :mod:`pitchcal.geometry.homography`: normalised DLT (points, points + lines), the seeded homography RANSAC,
  orientation and trust checks; :mod:`pitchcal.geometry.homography_refine`: refinements on annotated points,
  lines and arcs with their covariance.
- :mod:`pitchcal.geometry.ransac`: the one seeded RANSAC (estimator, residual and refit are callables).
- :mod:`pitchcal.geometry.rotations`: batched Rodrigues conversions, nearest rotation.
- :mod:`pitchcal.geometry.projection`: the one batched projection (NaN behind the camera), lens distortion.
- :mod:`pitchcal.geometry.least_squares`: batched forward-difference Jacobians for scipy's ``least_squares``.
"""

from __future__ import annotations

from pitchcal.geometry.conics import EllipseFit, FitFailure, fit_ellipse, intersect_conic_line, tangent_points
from pitchcal.geometry.homography import (
    HomographyFit,
    dlt,
    fit_trusted_homography,
    orientation_signs,
    ransac_homography,
)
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
    "ransac_homography",
    "refined_intersection",
    "segment_extremities",
    "tangent_points",
]
