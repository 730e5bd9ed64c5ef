""":func:`derive`: one SoccerNet annotation -> keypoints, sources, qualities and line targets, as a composition of
the stages of :mod:`pitchcal.annotations` driven by one :class:`~pitchcal.annotations.options.DeriveOptions`."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from pitchcal.annotations._fits import Box, FitCache, in_box
from pitchcal.annotations.annotation_homography import GroundHomographies, ground_homographies
from pitchcal.annotations.conic_points import add_line_conic_points, add_tangent_points, check_conic_points
from pitchcal.annotations.conics import circle_images, fit_conics, joint_circle_images
from pitchcal.annotations.corners import LineLineMemo, LineLinePoint, line_line_points
from pitchcal.annotations.fill import fill_from_homography
from pitchcal.annotations.labels import (
    LabelCheck,
    check_reflection,
    ground_line_line_indices,
    remap_left_right,
)
from pitchcal.annotations.options import DeriveOptions
from pitchcal.annotations.parse import parse_classes
from pitchcal.annotations.result import (
    CONIC_DERIVED_INDICES,
    SOURCE_LINE_LINE,
    Derived,
    KeypointState,
    empty_derived,
)
from pitchcal.annotations.retry import Rederive, without_mislabelled_class, without_outlier_class
from pitchcal.annotations.targets import finish_keypoints, in_margin, line_targets
from pitchcal.geometry.conics import EllipseFit
from pitchcal.geometry.homography_refine import prediction_std
from pitchcal.pitch import SOCCERNET_PITCH, Marking, Pitch

FloatArray = np.ndarray


def derive(
    annotation: Mapping,
    width: int = 960,
    height: int = 540,
    margin: float = 3.0,
    *,
    pitch: Pitch = SOCCERNET_PITCH,
    remap: bool = True,
    fill: bool = True,
    conic_check: bool = True,
    joint_conics: bool = True,
    consistency_sigmas: float = 3.0,
    reject_inconsistent: bool = True,
    drop_outlier_class: bool = True,
    fuse_conics: bool = True,
    fuse_line_line: bool = False,
) -> Derived:
    """Derive keypoints, their sources and qualities, and the line targets from one SoccerNet annotation.

    The keyword form of :func:`derive_with` (the arguments are the fields of :class:`DeriveOptions`).

    Args:
        annotation: ``{class name: [{"x": .., "y": ..}, ...]}`` normalised (as in ``<id>.json``).
        width, height: the pixel frame (pixels are x·(W−1), y·(H−1)).
        margin: a keypoint farther than this outside the image is missing (px).
        remap: apply the paper's left/right remap. fill: use a trusted homography for the extras.
        conic_check: drop analytic conic points that disagree with the annotation homography (or, without one,
            the line-line homography) by more than ``consistency_sigmas`` times their combined propagated
            uncertainty + 1 px; off only to measure the raw analytic points.
        joint_conics: fit each circle's image as the projection of the known circle through the annotation
            homography (line-line points + every annotated ground line + every arc); without one, jointly with
            the line-line points; else (and with False) the free Halir-Flusser ellipse of the arc alone.
        consistency_sigmas: see ``conic_check``.
        reject_inconsistent: an image whose ground points have mixed orientations (some classes mislabelled,
            not a plain reflection) gets no keypoints and no line targets.
        fuse_conics: an analytic conic point that passes ``conic_check`` against the annotation homography
            becomes the inverse-variance weighted mean of itself and that homography's prediction (both estimate
            the same image point from the same annotation, with different errors: the two-point local line fit
            and the arc's ellipse vs every line, arc and intersection at once); its quality follows the fused std.
        fuse_line_line: likewise, each line-line point the annotation homography keeps (the intersection of two
            straight fits extrapolated to the corner) becomes the inverse-variance mean of itself and that
            homography's prediction. The unfused point still serves the tangent and root-choice steps. Off by
            default: closer to the truth in simulation (pinhole cameras: median 1.66 -> 1.17 px) and to two
            pinhole calibrations of the dev images (2.43 -> 2.03 px), but it imposes the homography (no lens
            distortion) on every corner and the keypoints-only oracle calibration scores 0.8144 -> 0.8094.
        drop_outlier_class: when no homography passes its gates, find the ground class that the robust fit of
            everything disowns most; if the rest then fits a homography that passes the gates and that class is
            far off it (> ``OUTLIER_CLASS_PX``), derive the image without that class (a mislabelled or badly
            drawn class must not cost the whole image its fill). Likewise an image that ``reject_inconsistent``
            would reject is derived without the one straight class whose removal leaves a consistent, trusted
            set, when exactly one such class exists.

    Returns:
        :class:`Derived`; data problems are in ``warnings``, never raised.
    """
    opts = DeriveOptions(
        width=int(width), height=int(height), margin=margin, pitch=pitch, remap=remap, fill=fill,
        conic_check=conic_check, joint_conics=joint_conics, consistency_sigmas=consistency_sigmas,
        reject_inconsistent=reject_inconsistent, drop_outlier_class=drop_outlier_class, fuse_conics=fuse_conics,
        fuse_line_line=fuse_line_line,
    )  # fmt: skip
    return derive_with(annotation, opts)


def derive_with(annotation: Mapping, opts: DeriveOptions) -> Derived:
    """:func:`derive` under ``opts``: parse, check the labels, remap, corners, homographies, conic points, fill,
    outputs (the stages of :mod:`pitchcal.annotations`; each one's failures are warnings, never exceptions)."""
    w, h = opts.width, opts.height
    warnings: list[str] = []
    parsed, unknown = parse_classes(annotation, w, h, warnings)
    if not parsed:
        return empty_derived(w, h, warnings, unknown)
    box: Box = (-w, -h, 2.0 * w, 2.0 * h)
    raw_names = {id(p): m.value for m, p in parsed.items()}  # relabellings keep the arrays

    def rederive(reduced: Mapping) -> Derived:  # the retries without one class never retry themselves
        return derive_with(reduced, replace(opts, drop_outlier_class=False))

    ll_memo: LineLineMemo = {}
    labels = check_reflection(parsed, opts.pitch, box, ll_memo, warnings)
    if labels.state == "inconsistent" and opts.reject_inconsistent:
        return _rejected(annotation, labels, raw_names, unknown, opts, rederive, warnings)
    if labels.state == "inconsistent":
        warnings.append(f"{labels.inconsistency()}: no homography-derived points")
    classes, ellipses = labels.classes, fit_conics(labels.classes, w, h, warnings)
    remapped = False
    if opts.remap:
        classes, ellipses, remapped = remap_left_right(classes, ellipses, opts.pitch, opts.image_wh, ll_memo)

    ll = line_line_points(classes, warnings, ll_memo)  # the final labels
    state = KeypointState()
    for k, v in ll.items():
        state.set(k, v.point, v.quality, SOURCE_LINE_LINE)
    trust_labels = labels.state != "inconsistent"
    ll_ground = [k for k in ground_line_line_indices(opts.pitch) if k in ll and in_box(ll[k].point, box)]
    fits = FitCache()
    homs = ground_homographies(state, ll, ll_ground, classes, trust_labels, opts, fits, warnings)
    _add_conic_points(state, classes, ellipses, ll, homs, opts, warnings)

    hom: FloatArray | None = None
    if opts.fill and trust_labels:
        hom = fill_from_homography(state, classes, opts, homs.annotation, fits, warnings)
        if hom is None and opts.drop_outlier_class and homs.rejected:
            retry = without_outlier_class(
                annotation, classes, raw_names, homs.rejected[0], opts.pitch, rederive
            )
            if retry is not None and retry.n_keypoints > int(np.sum(in_margin(state.kp, w, h, opts.margin))):
                retry.warnings[:0] = warnings
                return retry

    raw = finish_keypoints(state, opts.pitch.keypoints, opts.image_wh, opts.margin, warnings)
    return Derived(
        image_wh=(w, h),
        keypoints=state.kp,
        sources=state.sources,
        quality=np.clip(state.quality, 0.0, 1.0),
        lines=line_targets(classes, warnings),
        line_points={m: p for m, p in classes.items() if not m.is_conic},
        conic_points={m: p for m, p in classes.items() if m.is_conic},
        remapped=remapped,
        warnings=warnings,
        unknown_classes=unknown,
        conics=ellipses,
        homography=hom,
        reflection=labels.state,
        raw_keypoints=raw,
    )


def _add_conic_points(
    state: KeypointState,
    classes: Mapping[Marking, FloatArray],
    ellipses: dict[Marking, EllipseFit],
    ll: Mapping[int, LineLinePoint],
    homs: GroundHomographies,
    opts: DeriveOptions,
    warnings: list[str],
) -> None:
    """Stage 6: the circles' images through the trusted homographies (into ``ellipses``), the line-conic and
    tangent points, and their check against the homographies (``conic_check``)."""
    if homs.annotation is not None:
        ellipses.update(circle_images(homs.annotation.h, classes, opts.pitch))
    elif opts.joint_conics and homs.line_line is not None:
        ellipses.update(
            joint_circle_images(homs.line_line.h, homs.inliers, ll, classes, opts.pitch, warnings)
        )
    add_line_conic_points(
        state, classes, ellipses, ll, homs.annotation or homs.line_line, opts.pitch, warnings
    )
    add_tangent_points(state, classes, ellipses, ll, opts.pitch, warnings)
    if opts.conic_check:
        _check_analytic_points(state, homs, ll, opts, warnings)


def _check_analytic_points(
    state: KeypointState,
    homs: GroundHomographies,
    ll: Mapping[int, LineLinePoint],
    opts: DeriveOptions,
    warnings: list[str],
) -> None:
    """The analytic conic points against the annotation homography (fused with it, with ``fuse_conics``) or,
    without one, the line-line homography, within both uncertainties."""
    pitch = opts.pitch
    if homs.annotation is not None:
        ah = homs.annotation
        check_conic_points(
            state, CONIC_DERIVED_INDICES, ah.h, ah.std, pitch, opts.consistency_sigmas, "annotation",
            opts.fuse_conics, warnings,
        )  # fmt: skip
    elif homs.line_line is not None:
        h_ll = homs.line_line.h
        src_w = pitch.keypoints[homs.inliers, :2]
        dst_i = np.array([ll[k].point for k in homs.inliers])

        def std_fn(q: FloatArray) -> FloatArray:
            return prediction_std(h_ll, src_w, dst_i, q)

        check_conic_points(
            state,
            CONIC_DERIVED_INDICES,
            h_ll,
            std_fn,
            pitch,
            opts.consistency_sigmas,
            "line-line",
            False,
            warnings,
        )


def _rejected(
    annotation: Mapping,
    labels: LabelCheck,
    raw_names: Mapping[int, str],
    unknown: list[str],
    opts: DeriveOptions,
    rederive: Rederive,
    warnings: list[str],
) -> Derived:
    """An inconsistent label set: derived without its one mislabelled class when the geometry finds exactly one
    (with ``drop_outlier_class`` and ``fill``), else rejected (a wrong point is worse than none)."""
    classes = labels.classes
    salvaged = None
    if opts.drop_outlier_class and opts.fill:
        salvaged = without_mislabelled_class(annotation, classes, raw_names, opts.pitch, rederive)
    if salvaged is not None:
        salvaged.warnings[:0] = [*warnings, f"{labels.inconsistency()} until one class was left out"]
        return salvaged
    warnings.append(f"{labels.inconsistency()}: image rejected")
    rejected = empty_derived(opts.width, opts.height, warnings, unknown)
    rejected.reflection = labels.state
    rejected.line_points = {m: p for m, p in classes.items() if not m.is_conic}
    rejected.conic_points = {m: p for m, p in classes.items() if m.is_conic}
    return rejected
