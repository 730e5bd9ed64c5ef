"""SoccerNet annotations -> the 57 keypoints and 23 line targets (the paper's data pipeline, made safe).

Pipeline of :func:`derive` (each step's failures become warnings, never exceptions; the options are one frozen
:class:`DeriveOptions`):

1. parse the normalised polylines into pixels (x·(W−1), y·(H−1)); unknown classes are kept aside;
   invalid, non-finite and duplicate points are dropped with a warning.
2. fit every straight class (homogeneous total least squares) and intersect the 30 line-line pairs with the
   two-step refinement (:func:`pitchcal.geometry.lines.refined_intersection`) on the 3 points of each line
   nearest the coarse corner (the reference uses 2; see :data:`LOCAL_FIT_POINTS`).
3. detect reflected label sets (top/bottom or left/right swapped alone, which no camera can produce): every
   triangle of ground line-line points must keep its world orientation; a reflected set is repaired by the
   top/bottom relabelling; an inconsistent one (mixed orientations: some classes mislabelled) is rejected.
4. the paper's left/right remap (§3.5 of the reference spec): for a view along the long axis, the goal area
   nearest the camera becomes "left" (the 180° relabelling, which the metric forgives).
5. the annotation homography: seeded by RANSAC on the ground line-line points (or by a point + line DLT when
   they are too few or collinear) and refined on those points, every annotated ground line (point-to-line
   distances) and every arc (Sampson distances to the projected circle), robustly; it is used only if it fits
   all of them (mean < 3 px) with a real camera's orientation. Its parameter covariance gives a prediction std
   at any pitch point.
6. circles: the image of each known circle through that homography (otherwise a joint fit with the line-line
   points, otherwise a Halir-Flusser ellipse of the arc on normalised coordinates); line-conic intersections and
   tangent points from the known external points, solved analytically (complex and near-tangent roots rejected),
   each root chosen geometrically: by the order of the points along the line (a corner on the same line), by the
   side of the line the drawn arc lies on, by the homography, and only as a last resort by the image heuristic;
   cues that disagree drop the point. A conic point that disagrees with the homography beyond 3 combined stds
   is dropped.
7. propagated uncertainties (click noise >= 1 px, line fits, intersection angles, homography covariance) give
   every point its quality; too uncertain line-line points (std > 10 px) and fills (std > 5 px) are not kept.
   The homography fills the 13 extras and any missing ground point it predicts well enough.
8. the margin filter, a last guard against two keypoints on one pixel, and the 23 line segments (TLS fit of
   each class, extreme projected points; degenerate ones dropped individually).

Modules, one per stage: ``parse`` (1), ``corners`` (2, the line-line points), ``labels`` (3, 4),
``annotation_homography`` (5), ``conics`` and ``conic_points`` (6), ``fill`` (7), ``targets`` (8); ``derive``
composes them, ``retry`` derives an image again without one inconsistent class, ``result`` holds :class:`Derived`
and the per-point working state, ``options`` the :class:`DeriveOptions`.
"""

from pitchcal.annotations._fits import CLICK_SIGMA_PX
from pitchcal.annotations.annotation_homography import MAX_FILL_RESIDUAL_PX
from pitchcal.annotations.conics import MAX_ELLIPSE_RMS_PX
from pitchcal.annotations.corners import LOCAL_FIT_POINTS, MAX_LINE_LINE_STD_PX
from pitchcal.annotations.derive import derive, derive_with
from pitchcal.annotations.fill import MAX_FILL_STD_PX
from pitchcal.annotations.labels import ground_line_line_indices
from pitchcal.annotations.options import DeriveOptions
from pitchcal.annotations.parse import MAX_ABS_NORMALISED, AnnotationError, load_annotation
from pitchcal.annotations.result import (
    CONIC_DERIVED_INDICES,
    SOURCE_HOMOGRAPHY,
    SOURCE_LINE_CONIC,
    SOURCE_LINE_LINE,
    SOURCE_TANGENT,
    Derived,
)
from pitchcal.annotations.retry import MIN_CLASSES_AFTER_DROP, OUTLIER_CLASS_PX
from pitchcal.annotations.targets import MIN_PIXEL_SEPARATION

__all__ = [
    "AnnotationError",
    "Derived",
    "DeriveOptions",
    "derive",
    "derive_with",
    "load_annotation",
    "SOURCE_LINE_LINE",
    "SOURCE_LINE_CONIC",
    "SOURCE_TANGENT",
    "SOURCE_HOMOGRAPHY",
    "ground_line_line_indices",
    "CONIC_DERIVED_INDICES",
    "CLICK_SIGMA_PX",
    "LOCAL_FIT_POINTS",
    "MAX_ABS_NORMALISED",
    "MAX_ELLIPSE_RMS_PX",
    "MAX_FILL_RESIDUAL_PX",
    "MAX_FILL_STD_PX",
    "MAX_LINE_LINE_STD_PX",
    "MIN_CLASSES_AFTER_DROP",
    "MIN_PIXEL_SEPARATION",
    "OUTLIER_CLASS_PX",
]
