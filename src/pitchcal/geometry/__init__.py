"""Pure image geometry for the annotation pipeline (numpy/scipy/OpenCV only, no torch).

- :mod:`pitchcal.geometry.lines`: homogeneous total-least-squares lines, intersections, the two-step refinement.
- :mod:`pitchcal.geometry.conics`: Halir-Flusser ellipse fits, conic-line intersections, tangents via polars.
- :mod:`pitchcal.geometry.homography`: normalised DLT (points, points + lines), the seeded homography RANSAC,
  orientation and trust checks;
  :mod:`pitchcal.geometry.homography_refine`: the one homography refinement (``refine_homography``: points,
  line points and conic points in one residual vector), its parameterisation, the settings built on it (points
  alone, an annotation with its covariance, a known circle's arc).
- :mod:`pitchcal.geometry.ransac`: the one seeded RANSAC (estimator, residual and refit are callables; uniform
  or confidence-weighted samples).
- :mod:`pitchcal.geometry.rotations`: the one rotation module (the only caller of ``cv2.Rodrigues`` and SciPy's
  ``Rotation``): batched Rodrigues conversions and OpenCV's own at its boundary, nearest rotation, slerp over a
  time series, a weighted mean and rotations about it, the angle of a rotation.
- :mod:`pitchcal.geometry.projection`: the one camera-frame transform and depth test, the one batched
  projection (NaN behind the camera), lens distortion.
- :mod:`pitchcal.geometry.least_squares`: batched forward-difference Jacobians for scipy's ``least_squares``.
"""

from __future__ import annotations

from pitchcal._lazy import attach

_WHERE = {name: f".{module}" for name, module in {
    "EllipseFit": "conics",
    "FitFailure": "conics",
    "fit_ellipse": "conics",
    "intersect_conic_line": "conics",
    "tangent_points": "conics",
    "HomographyFit": "homography",
    "dlt": "homography",
    "fit_trusted_homography": "homography",
    "orientation_signs": "homography",
    "ransac_homography": "homography",
    "LineFit": "lines",
    "fit_line": "lines",
    "intersect": "lines",
    "refined_intersection": "lines",
    "segment_extremities": "lines",
}.items()}
"""Names loaded from their module on first use: the projection a Camera needs does not pull in SciPy's optimisers."""

__getattr__, __dir__ = attach(__name__, _WHERE)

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
