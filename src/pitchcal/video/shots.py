"""Stable cameras over a broadcast: every shot stabilised on its own (see :mod:`pitchcal.video`).

:func:`stabilise_shot` is a composition of named steps: the poses to start from (:func:`_fit_centre`: one tripod
centre by bundle adjustment, or the free per-frame poses), the track the smoother follows (:class:`_Track`), the
robust weights that drop bad frames (:func:`_robust_weights`), the agreement test that sends a shot to its
consensus (:func:`_stabilise_from_consensus`), and the stabilised frames (:func:`_stable_frames`).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import numpy.typing as npt

from pitchcal.camera import Camera
from pitchcal.geometry.rotations import mean_rotation, rotation_vectors_about, rotations_about
from pitchcal.video.bundle import bundle_adjust_shot, own_residual, robust_centre, shot_observations
from pitchcal.video.config import VideoConfig
from pitchcal.video.consensus import consensus_frames
from pitchcal.video.cuts import detect_cuts, view_displacement_px
from pitchcal.video.fill import fill_from_neighbours
from pitchcal.video.ground import ground_window, stabilise_ground
from pitchcal.video.records import FloatArray, FrameCalibration, Shot, StableFrame
from pitchcal.video.smooth import extrapolate_ends, interp_fill, smooth_series

log = logging.getLogger(__name__)

__all__ = ["restabilise_ground", "stabilise", "stabilise_shot"]


def stabilise_shot(
    results: Sequence[FrameCalibration],
    image_wh: tuple[int, int],
    config: VideoConfig = VideoConfig(),
    shot_id: int = 0,
    _consensus: bool = False,
    narrow: npt.NDArray[np.bool_] | None = None,
) -> tuple[list[StableFrame], Shot]:
    """Stabilise the frames of one shot (see the module docstring). Frames keep their order and count.
    ``narrow``: (len(results),) the frames the ground smoother treats with ``narrow_window``
    (:mod:`pitchcal.video.narrow`).

    A shot whose cameras do not agree with one smooth track (fewer inliers than ``min_shot_inliers`` /
    ``min_inlier_share``) is stabilised again from its :func:`consensus_frames` alone (the others are treated
    as outliers), so that every frame still gets a camera; all its confidences are then scaled by the consensus
    share and the shot is marked ``reliable = False``. With ``fill_gaps`` off, such a shot keeps its per-frame
    cameras as they are.
    """
    shot = Shot(shot_id, 0, len(results))
    meas = [i for i, r in enumerate(results) if r.camera is not None]
    if not config.smooth or not meas:
        shot.measured = len(meas)
        return _as_measured(results, shot_id), shot
    if not _consensus and all(results[i].confidence < config.plausible_confidence for i in meas):
        # only cameras the calibrator itself doubts (a close-up, a view without markings): a track through them
        # would give the other frames wrong cameras; the per-frame ones stay, with their low confidences
        log.info("shot %d: no camera of confidence %.2f or more; nothing smoothed or filled", shot_id,
                 config.plausible_confidence)  # fmt: skip
        shot.measured, shot.reliable = len(meas), False
        shot.smoothing = f"none: no camera of confidence {config.plausible_confidence:g} or more; nothing filled"
        return _as_measured(results, shot_id), shot
    cams0: list[Camera] = [results[i].camera for i in meas]  # type: ignore[misc]
    conf = np.array([max(results[i].confidence, 0.05) for i in meas])
    fit = _fit_centre(results, meas, cams0, conf, image_wh, config, shot_id)
    shot.residual_px, shot.centre, shot.fixed_centre = fit.residual_px, fit.centre, fit.centre is not None
    track = _Track.of(meas, fit.cams, conf, fixed=shot.fixed_centre)
    w, resid = _robust_weights(track, fit, conf, image_wh, config)
    scale = image_wh[0] / 960.0
    outlier = resid > config.outlier_px * scale
    outlier[fit.excluded] = True
    if _consensus and not (~outlier).any():
        outlier[:] = False  # the consensus itself is all there is to follow
    if not _consensus and (~outlier).sum() < max(
        config.min_shot_inliers, config.min_inlier_share * len(meas)
    ):
        if config.fill_gaps:
            agreeing = int((~outlier).sum())
            return _stabilise_from_consensus(results, image_wh, config, shot_id, agreeing, narrow)
        # the frames do not agree with each other and no filling is wanted: keep them as they are
        log.info(
            "shot %d: only %d of %d cameras agree; kept as they are", shot_id, (~outlier).sum(), len(meas)
        )
        shot.reliable = False
        shot.measured = len(meas)
        shot.smoothing = "none: the cameras do not agree with one smooth track"
        return _as_measured(results, shot_id), shot
    out = _stable_frames(results, track, np.where(outlier, 0.0, w), outlier, fit, config, shot_id)
    shot.smoothing = "parameters"
    if config.ground:
        out, g = stabilise_ground(results, out, image_wh, config, narrow)
        shot.smoothing = "ground" if g.fitted else f"parameters ({g.note})"
    _count_sources(shot, out)
    return out, shot


def restabilise_ground(
    results: Sequence[FrameCalibration],
    frames: Sequence[StableFrame],
    shot: Shot,
    image_wh: tuple[int, int],
    config: VideoConfig,
    narrow: npt.NDArray[np.bool_],
) -> tuple[list[StableFrame], Shot, npt.NDArray[np.bool_] | None]:
    """A shot :func:`stabilise_shot` stabilised (``frames``, before the image check), with the ground smoother
    narrowed at the ``narrow`` frames -> (frames, shot, the frames that changed; None: the whole shot was
    stabilised again).

    Where the ground step smoothed a shot of agreeing cameras, only that step runs again, and only over each run
    of ``narrow`` frames with twice the smoother's reach on either side, on the parameter track it started from
    (kept on each frame as ``alternative``; narrowing changes nothing before the ground step); the frames within
    one reach of the ``narrow`` ones take the result (their kernel lies inside the run), the others keep theirs.
    Stabilising the whole shot again had cost one 817-frame main-camera shot 30 ms a frame for 2 lagging frames.
    Any other shot is stabilised again whole.
    """
    if shot.smoothing != "ground" or shot.consensus is not None:
        out, again = stabilise_shot(results, image_wh, config, shot.id, narrow=narrow)
        return out, again, None
    start = [f.alternative if f.alternative is not None else f for f in frames]
    out = list(frames)
    reach = int(ground_window(config))
    taken = np.zeros(len(frames), dtype=bool)
    for lo, hi in _runs(narrow, 2 * reach):
        sub, _ = stabilise_ground(results[lo:hi], start[lo:hi], image_wh, config, narrow[lo:hi])
        first = lo + reach if lo > 0 else 0  # the kernel's whole reach inside the run, or the shot's end
        stop = hi - reach if hi < len(frames) else hi
        for k in range(first, stop):
            out[k], taken[k] = sub[k - lo], True
    again = replace(shot)
    _count_sources(again, out)
    return out, again, taken


def _runs(mask: npt.NDArray[np.bool_], context: int) -> list[tuple[int, int]]:
    """(start, stop) of each run of True in ``mask`` widened by ``context`` on both sides, overlapping ones
    merged."""
    idx = np.flatnonzero(mask)
    spans: list[tuple[int, int]] = []
    for k in idx:
        lo, hi = max(0, int(k) - context), min(len(mask), int(k) + context + 1)
        if spans and lo <= spans[-1][1]:
            spans[-1] = (spans[-1][0], max(spans[-1][1], hi))
        else:
            spans.append((lo, hi))
    return spans


def _count_sources(shot: Shot, out: Sequence[StableFrame]) -> None:
    shot.measured = int(sum(1 for f in out if f.source == "measured"))
    shot.filled = int(sum(1 for f in out if f.source == "filled"))
    shot.outliers = int(sum(1 for f in out if f.reason == "outlier"))


def _frame(
    r: FrameCalibration, shot_id: int, cam: Camera | None, conf: float, source: str, reason: str | None
) -> StableFrame:
    return StableFrame(r.index, r.timestamp, cam, conf, shot_id, source, reason)


def _as_measured(results: Sequence[FrameCalibration], shot_id: int) -> list[StableFrame]:
    """The per-frame cameras as they are (no smoothing, or a shot whose cameras do not agree)."""
    return [
        _frame(r, shot_id, r.camera, r.confidence if r.camera else 0.0, "measured" if r.camera else "none", r.reason)
        for r in results
    ]


@dataclass
class _CentreFit:
    """The poses the smoother starts from, one per measured frame.

    Attributes:
        cams: the bundle adjustment's cameras (one centre) or the per-frame ones (free poses).
        distortion: (12,) the shot's lens. centre: the shot's fixed centre (3,), None for free poses.
        excluded: positions (in the measured frames) of wrong cameras: far from the median centre, or not
            explained by the shared centre; they become outliers.
        residual_px: the adjustment's median residual (NaN when it did not run).
    """

    cams: list[Camera]
    distortion: FloatArray
    centre: FloatArray | None = None
    excluded: list[int] = field(default_factory=list)
    residual_px: float = float("nan")


def _fit_centre(
    results: Sequence[FrameCalibration],
    meas: list[int],
    cams0: list[Camera],
    conf: FloatArray,
    image_wh: tuple[int, int],
    config: VideoConfig,
    shot_id: int,
) -> _CentreFit:
    """One centre for the shot (``fixed_centre``, three frames or more) when the frames fit it, else free poses.

    A shot whose adjustment leaves a median residual above ``centre_fallback_px`` (and twice the frames' own)
    is not a fixed-centre shot. Frames that could not enter the adjustment keep their rotation and focal and
    move to the centre.
    """
    fit = _CentreFit(cams0, np.median(np.array([c.distortion for c in cams0]), axis=0))
    if not (config.fixed_centre and len(meas) >= 3):
        return fit
    scale = image_wh[0] / 960.0
    obs = [shot_observations(results[i], c, image_wh, config) for i, c in zip(meas, cams0, strict=True)]
    c0, near = robust_centre(cams0, conf, config.centre_gate_m)
    gated = [k for k in range(len(meas)) if not near[k]]
    usable = [k for k, o in enumerate(obs) if len(o[0]) >= 4 and near[k]]
    if len(usable) < 3:
        return fit
    try:
        k1 = config.refine_k1 and 2 * sum(results[meas[k]].keypoints is not None for k in usable) >= len(usable)
        centre, ba, med, ba_dist, bad_ba = _adjust_twice(
            cams0, obs, usable, c0, fit.distortion, 2.0 * scale, k1, config.outlier_px * scale
        )
        own = np.array([own_residual(cams0[k], obs[k]) for k in usable])
    except (ValueError, np.linalg.LinAlgError) as e:  # degenerate data: keep free poses
        log.warning("shot %d: bundle adjustment failed (%s)", shot_id, e)
        return fit
    fit.residual_px = float(np.nanmedian(med))
    if fit.residual_px > max(config.centre_fallback_px * scale, 2.0 * float(np.nanmedian(own))):
        log.info("shot %d: not a fixed-centre shot (%.1f px vs %.1f px)", shot_id, fit.residual_px, np.nanmedian(own))
        return fit
    cams = list(cams0)
    for k, cam in zip(usable, ba, strict=True):
        cams[k] = cam
    # frames that could not enter the adjustment: keep their rotation/focal, move the centre
    for k in set(range(len(meas))) - set(usable) - set(gated):
        cams[k] = replace(cams0[k], position=centre, distortion=ba_dist)
    return _CentreFit(cams, ba_dist, centre, gated + bad_ba, fit.residual_px)


def _adjust_twice(
    cams0: list[Camera],
    obs: list[tuple[FloatArray, FloatArray, FloatArray]],
    usable: list[int],
    c0: FloatArray,
    distortion: FloatArray,
    f_scale_px: float,
    k1: bool,
    outlier_px: float,
) -> tuple[FloatArray, list[Camera], FloatArray, FloatArray, list[int]]:
    """The shot's bundle adjustment over the ``usable`` frames, then once more without the frames the shared
    centre cannot explain (median residual at or above ``outlier_px``), when three or more are left.

    Returns:
        (centre, a camera per usable frame, their median residuals px, the lens, the unexplained frames).
    """
    centre, ba, med = bundle_adjust_shot(
        [cams0[k] for k in usable], [obs[k] for k in usable], c0, distortion, f_scale_px, k1
    )
    good = med < outlier_px
    ba_dist = np.array(ba[0].distortion)
    bad_ba = [usable[k] for k in np.flatnonzero(~good)]
    if good.sum() >= 3 and not good.all():
        keep = [usable[k] for k in np.flatnonzero(good)]
        centre, ba2, med2 = bundle_adjust_shot(
            [cams0[k] for k in keep], [obs[k] for k in keep], centre, ba[0].distortion, f_scale_px, k1
        )
        ba_dist = np.array(ba2[0].distortion)
        ba = [ba2[list(keep).index(usable[k])] if good[k] else ba[k] for k in range(len(usable))]
        med = np.where(good, np.interp(np.arange(len(usable)), np.flatnonzero(good), med2), med)
    return centre, ba, med, ba_dist, bad_ba


@dataclass
class _Track:
    """What the smoother follows, per measured frame: rotation vectors about the shot's mean rotation ``ref``,
    log-focal and (free poses) the centre; ``y`` holds them side by side (N, 4 or 7)."""

    t: FloatArray
    ref: FloatArray  # the mean rotation's unit quaternion (geometry.rotations.mean_rotation)
    rv: FloatArray
    lf: FloatArray
    pos: FloatArray
    y: FloatArray

    @classmethod
    def of(cls, meas: list[int], cams: list[Camera], conf: FloatArray, fixed: bool) -> _Track:
        rots = np.array([c.rotation for c in cams])
        ref = mean_rotation(rots, conf)
        rv = rotation_vectors_about(rots, ref)
        lf = np.log([0.5 * (c.fx + c.fy) for c in cams])
        pos = np.array([c.position for c in cams])
        y = np.column_stack([rv, lf] + ([] if fixed else [pos]))
        return cls(np.array(meas, dtype=np.float64), ref, rv, lf, pos, y)


def _robust_weights(
    track: _Track, fit: _CentreFit, conf: FloatArray, image_wh: tuple[int, int], config: VideoConfig
) -> tuple[FloatArray, FloatArray]:
    """Three rounds of bisquare reweighting against the smoothed track, so that bad frames drop out.

    Returns:
        ((N,) weights, (N,) residual px of each measured frame against the last smoothed track).
    """
    scale = image_wh[0] / 960.0
    f_med = float(np.exp(np.median(track.lf)))
    half_diag = 0.5 * math.hypot(*image_wh)
    w = conf.copy()
    for _ in range(3):
        ys, _sup = smooth_series(track.t, track.y, w, track.t, config.window)
        resid = np.linalg.norm(track.rv - ys[:, :3], axis=1) * f_med + np.abs(track.lf - ys[:, 3]) * half_diag
        if fit.centre is None:
            _free_pose_residuals(ys, track.ref, fit.cams, image_wh, resid)
        resid = np.where(np.isfinite(resid), resid, np.inf)
        s = max(
            6.0 * float(np.median(resid[np.isfinite(resid)])) if np.isfinite(resid).any() else 0.0,
            3.0 * scale,
        )
        bis = np.clip(1 - (resid / s) ** 2, 0, None) ** 2
        w = conf * bis
        if (w > 0).sum() < 1:
            w = conf.copy()
            break
    return w, resid


def _free_pose_residuals(
    ys: FloatArray, ref: FloatArray, cams: list[Camera], image_wh: tuple[int, int], resid: FloatArray
) -> None:
    """Free poses: each frame's residual is its image motion to the smoothed camera (a centre moved along the
    view is mostly undone by the focal, which a comparison of parameters would count twice); in place."""
    for k in range(len(cams)):
        if np.all(np.isfinite(ys[k])):
            fk = float(np.exp(ys[k, 3]))
            sm = Camera(fk, fk, cams[0].cx, cams[0].cy, rotations_about(ys[k, :3], ref),
                        ys[k, 4:7], cams[k].distortion)  # fmt: skip
            resid[k] = view_displacement_px(cams[k], sm, image_wh)


def _stable_frames(
    results: Sequence[FrameCalibration],
    track: _Track,
    w: FloatArray,
    outlier: npt.NDArray[np.bool_],
    fit: _CentreFit,
    config: VideoConfig,
    shot_id: int,
) -> list[StableFrame]:
    """Every frame of the shot from the track smoothed with weights ``w`` (0 for outliers): the smoother's value
    where it has support, else the interpolation between the nearest inliers; outliers and frames without a
    camera are ``filled`` (or none: without ``fill_gaps``, and for a frame without a camera whose measured
    neighbours' interpolated confidence is below ``plausible_confidence``)."""
    n = len(results)
    t_all = np.arange(n, dtype=np.float64)
    ys_all, sup, r_int, lf_int, pos_int = _track_at(track, w, t_all, config)
    meas = [int(i) for i in track.t]
    conf_meas = np.zeros(n)
    conf_meas[meas] = [results[i].confidence for i in meas]
    conf_int = np.interp(t_all, track.t, conf_meas[meas])
    out = []
    meas_set = {i: k for k, i in enumerate(meas)}
    for i in range(n):
        mk = meas_set.get(i)
        is_meas = mk is not None and not outlier[mk]
        reason = "outlier" if mk is not None else results[i].reason
        # no filling wanted, or a gap whose nearest measured neighbours the calibrator doubts: no camera is made
        doubted_gap = results[i].camera is None and conf_int[i] < config.plausible_confidence
        if not is_meas and (not config.fill_gaps or doubted_gap):
            out.append(_frame(results[i], shot_id, None, 0.0, "none", reason))
            continue
        if sup[i] > 0 and np.all(np.isfinite(ys_all[i])):
            rvi, lfi = ys_all[i, :3], ys_all[i, 3]
            posi = fit.centre if fit.centre is not None else ys_all[i, 4:7]
        else:
            rvi, lfi = r_int[i], lf_int[i]
            posi = fit.centre if fit.centre is not None else pos_int[i]
        fi = float(np.exp(lfi))
        cam = Camera(fx=fi, fy=fi, cx=fit.cams[0].cx, cy=fit.cams[0].cy,
                     rotation=rotations_about(rvi, track.ref), position=posi,
                     distortion=fit.distortion)  # fmt: skip
        if is_meas:
            out.append(_frame(results[i], shot_id, cam, results[i].confidence, "measured", None))
        else:
            out.append(_frame(results[i], shot_id, cam, config.filled_confidence * float(conf_int[i]), "filled", reason))
    return out


def _track_at(
    track: _Track, w: FloatArray, t_all: FloatArray, config: VideoConfig
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """The track at every frame time: (smoothed values (T, D) with their support (T,), extended past the ends
    with the end velocity; and the interpolation between inliers: rotations, log-focals (T,), centres (T, 3))."""
    ys_all, sup = smooth_series(track.t, track.y, w, t_all, config.window)
    good = w > 0
    t_good = track.t[good] if good.any() else track.t
    rv_good = track.rv[good] if good.any() else track.rv
    r_int, lf_int = interp_fill(t_good, rv_good, (track.lf[good] if good.any() else track.lf), t_all)
    pos_good = track.pos[good] if good.any() else track.pos
    pos_int = np.column_stack(
        [np.interp(np.clip(t_all, t_good[0], t_good[-1]), t_good, pos_good[:, k]) for k in range(3)]
    )
    extrapolate_ends(ys_all, sup, t_good, config.extrapolate_frames, rotation_only=3 + 1)
    return ys_all, sup, r_int, lf_int, pos_int


def _stabilise_from_consensus(
    results: Sequence[FrameCalibration],
    image_wh: tuple[int, int],
    config: VideoConfig,
    shot_id: int,
    agreeing: int,
    narrow: npt.NDArray[np.bool_] | None = None,
) -> tuple[list[StableFrame], Shot]:
    """A low-agreement shot: stabilise from its consensus frames only when they are enough (``min_shot_inliers``
    and ``min_inlier_share``), else keep the per-frame cameras and fill the others from their nearest measured
    neighbours (:func:`fill_from_neighbours`); scale all confidences of the shot by the consensus share."""
    keep, _centre = consensus_frames(results, image_wh, config)
    n_meas = sum(r.camera is not None for r in results)
    share = len(keep) / max(n_meas, 1)
    if len(keep) < max(config.min_shot_inliers, config.min_inlier_share * n_meas):
        log.info(
            "shot %d: only %d of %d cameras agree (consensus %d); kept, and the others filled from them",
            shot_id, agreeing, n_meas, len(keep),
        )  # fmt: skip
        out = fill_from_neighbours(results, image_wh, config, shot_id)
        _scale_confidences(out, share)
        shot = Shot(shot_id, 0, len(results), reliable=False, consensus=len(keep), measured=n_meas,
                    smoothing="none: too few cameras agree; per-frame cameras kept, the others filled from them")
        shot.filled = sum(f.source == "filled" for f in out)
        return out, shot
    kept = set(keep)
    sub = [
        r if i in kept or r.camera is None else replace(r, camera=None, keypoints=None, reason="outlier")
        for i, r in enumerate(results)
    ]
    out, shot = stabilise_shot(sub, image_wh, config, shot_id, _consensus=True, narrow=narrow)
    log.info(
        "shot %d: only %d of %d cameras agreed with a smooth track; stabilised from a consensus of %d",
        shot_id, agreeing, n_meas, len(keep),
    )  # fmt: skip
    _scale_confidences(out, share)
    shot.reliable = False
    shot.consensus = len(keep)
    shot.outliers += n_meas - len(keep)
    return out, shot


def _scale_confidences(frames: Sequence[StableFrame], share: float) -> None:
    """A low-agreement shot's confidences times its consensus share, the parameter track's kept beside a frame
    too: the image check may write that track instead of the ground step's."""
    for f in frames:
        f.confidence *= share
        if f.alternative is not None:
            f.alternative = replace(f.alternative, confidence=f.alternative.confidence * share)


def stabilise(
    results: Sequence[FrameCalibration],
    signatures: npt.ArrayLike | None,
    image_wh: tuple[int, int],
    config: VideoConfig = VideoConfig(),
) -> tuple[list[StableFrame], list[Shot]]:
    """Cut, then stabilise every shot. ``results`` are in frame order (sampled frames only).

    Args:
        results: N per-frame results. signatures: (N, D) or None. image_wh: (W, H).

    Returns:
        (N stabilised frames, shots).
    """
    cuts = detect_cuts(signatures, [r.camera for r in results], image_wh, config)
    bounds = [0, *cuts, len(results)]
    frames: list[StableFrame] = []
    shots: list[Shot] = []
    for sid, (a, b) in enumerate(zip(bounds[:-1], bounds[1:], strict=True)):
        out, shot = stabilise_shot(results[a:b], image_wh, config, sid)
        shot.start, shot.stop = a, b
        frames.extend(out)
        shots.append(shot)
    return frames, shots
