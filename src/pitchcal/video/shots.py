"""Stable cameras over a broadcast: every shot stabilised on its own (see :mod:`pitchcal.video`)."""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import replace

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from pitchcal.camera import Camera
from pitchcal.video.bundle import bundle_adjust_shot, own_residual, robust_centre, shot_observations
from pitchcal.video.config import VideoConfig
from pitchcal.video.consensus import consensus_frames
from pitchcal.video.cuts import detect_cuts, view_displacement_px
from pitchcal.video.fill import fill_from_neighbours
from pitchcal.video.records import FrameResult, Shot, StableFrame
from pitchcal.video.smooth import extrapolate_ends, interp_fill, smooth_series

log = logging.getLogger(__name__)

__all__ = ["stabilise", "stabilise_shot"]


def stabilise_shot(
    results: Sequence[FrameResult],
    image_wh: tuple[int, int],
    config: VideoConfig = VideoConfig(),
    shot_id: int = 0,
    _consensus: bool = False,
) -> tuple[list[StableFrame], Shot]:
    """Stabilise the frames of one shot (see the module docstring). Frames keep their order and count.

    A shot whose cameras do not agree with one smooth track (fewer inliers than ``min_shot_inliers`` /
    ``min_inlier_share``) is stabilised again from its :func:`consensus_frames` alone (the others are treated
    as outliers), so that every frame still gets a camera; all its confidences are then scaled by the consensus
    share and the shot is marked ``reliable = False``. With ``fill_gaps`` off, such a shot keeps its per-frame
    cameras as they are.
    """
    n = len(results)
    shot = Shot(shot_id, 0, n)
    meas = [i for i, r in enumerate(results) if r.camera is not None]

    def frame(i: int, cam: Camera | None, conf: float, source: str, reason: str | None) -> StableFrame:
        r = results[i]
        return StableFrame(r.index, r.timestamp, cam, conf, shot_id, source, reason)

    if not config.smooth or not meas:
        out = [
            frame(
                i, r.camera, r.confidence if r.camera else 0.0, "measured" if r.camera else "none", r.reason
            )
            for i, r in enumerate(results)
        ]
        shot.measured = len(meas)
        return out, shot
    cams0: list[Camera] = [results[i].camera for i in meas]  # type: ignore[misc]
    conf = np.array([max(results[i].confidence, 0.05) for i in meas])
    scale = image_wh[0] / 960.0
    dist = np.median(np.array([c.distortion for c in cams0]), axis=0)
    cams = cams0
    fixed = False
    gated_out: list[int] = []
    if config.fixed_centre and len(meas) >= 3:
        obs = [shot_observations(results[i], c, image_wh, config) for i, c in zip(meas, cams0, strict=True)]
        usable = [k for k, o in enumerate(obs) if len(o[0]) >= 4]
        c0, near = robust_centre(cams0, conf, config.centre_gate_m)
        gated = [k for k in range(len(meas)) if not near[k]]
        usable = [k for k in usable if near[k]]
        if len(usable) >= 3:
            try:
                k1 = config.refine_k1 and 2 * sum(
                    results[meas[k]].keypoints is not None for k in usable
                ) >= len(usable)
                centre, ba, med = bundle_adjust_shot(
                    [cams0[k] for k in usable], [obs[k] for k in usable], c0, dist, 2.0 * scale, k1
                )
                # drop frames the shared centre cannot explain, then adjust once more
                good = med < config.outlier_px * scale
                ba_dist = np.array(ba[0].distortion)
                bad_ba = [usable[k] for k in np.flatnonzero(~good)]
                if good.sum() >= 3 and not good.all():
                    keep = [usable[k] for k in np.flatnonzero(good)]
                    centre, ba2, med2 = bundle_adjust_shot(
                        [cams0[k] for k in keep],
                        [obs[k] for k in keep],
                        centre,
                        ba[0].distortion,
                        2.0 * scale,
                        k1,
                    )
                    ba_dist = np.array(ba2[0].distortion)
                    ba = [ba2[list(keep).index(usable[k])] if good[k] else ba[k] for k in range(len(usable))]
                    med = np.where(good, np.interp(np.arange(len(usable)), np.flatnonzero(good), med2), med)
                own = np.array([own_residual(cams0[k], obs[k]) for k in usable])
                fit = float(np.nanmedian(med))
                shot.residual_px = fit
                if fit > max(config.centre_fallback_px * scale, 2.0 * float(np.nanmedian(own))):
                    log.info(
                        "shot %d: not a fixed-centre shot (%.1f px vs %.1f px)",
                        shot_id,
                        fit,
                        np.nanmedian(own),
                    )
                else:
                    fixed = True
                    shot.centre = centre
                    dist = ba_dist
                    gated_out = gated + bad_ba
                    cams = list(cams0)
                    for k, cam in zip(usable, ba, strict=True):
                        cams[k] = cam
                    # frames that could not enter the adjustment: keep their rotation/focal, move the centre
                    for k in set(range(len(meas))) - set(usable) - set(gated):
                        cams[k] = replace(cams0[k], position=centre, distortion=dist)
            except (ValueError, np.linalg.LinAlgError) as e:  # degenerate data: keep free poses
                log.warning("shot %d: bundle adjustment failed (%s)", shot_id, e)
    shot.fixed_centre = fixed
    # ---- robust smoothing of rotation (rotation vectors about the shot's mean) and log-focal
    t = np.array(meas, dtype=np.float64)
    rots = Rotation.from_matrix(np.array([c.rotation for c in cams]))
    ref = rots.mean(weights=conf)
    rv = (rots * ref.inv()).as_rotvec()
    lf = np.log([0.5 * (c.fx + c.fy) for c in cams])
    pos = np.array([c.position for c in cams])
    y = np.column_stack([rv, lf] + ([] if fixed else [pos]))
    f_med = float(np.exp(np.median(lf)))
    half_diag = 0.5 * math.hypot(*image_wh)
    w = conf.copy()
    t_all = np.arange(n, dtype=np.float64)
    for _ in range(3):
        ys, _sup = smooth_series(t, y, w, t, config.window)
        resid = np.linalg.norm(rv - ys[:, :3], axis=1) * f_med + np.abs(lf - ys[:, 3]) * half_diag
        if not fixed:
            # free poses: compare in the image (a centre moved along the view is mostly undone by the focal)
            for k in range(len(meas)):
                if np.all(np.isfinite(ys[k])):
                    fk = float(np.exp(ys[k, 3]))
                    sm = Camera(fk, fk, cams[0].cx, cams[0].cy, (Rotation.from_rotvec(ys[k, :3]) * ref).as_matrix(),
                                ys[k, 4:7], cams[k].distortion)  # fmt: skip
                    resid[k] = view_displacement_px(cams[k], sm, image_wh)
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
    outlier = resid > config.outlier_px * scale
    outlier[gated_out] = True
    if _consensus and not (~outlier).any():
        outlier[:] = False  # the consensus itself is all there is to follow
    if not _consensus and (~outlier).sum() < max(
        config.min_shot_inliers, config.min_inlier_share * len(meas)
    ):
        if config.fill_gaps:
            return _stabilise_from_consensus(results, image_wh, config, shot_id, int((~outlier).sum()))
        # the frames do not agree with each other and no filling is wanted: keep them as they are
        log.info(
            "shot %d: only %d of %d cameras agree; kept as they are", shot_id, (~outlier).sum(), len(meas)
        )
        shot.reliable = False
        shot.measured = len(meas)
        out = [
            frame(
                i, r.camera, r.confidence if r.camera else 0.0, "measured" if r.camera else "none", r.reason
            )
            for i, r in enumerate(results)
        ]
        return out, shot
    w = np.where(outlier, 0.0, w)
    ys_all, sup = smooth_series(t, y, w, t_all, config.window)
    good = w > 0
    t_good = t[good] if good.any() else t
    rot_good = Rotation.from_rotvec(rv[good] if good.any() else rv)
    r_int, lf_int = interp_fill(t_good, rot_good, (lf[good] if good.any() else lf), t_all)
    pos_good = pos[good] if good.any() else pos
    pos_int = np.column_stack(
        [np.interp(np.clip(t_all, t_good[0], t_good[-1]), t_good, pos_good[:, k]) for k in range(3)]
    )
    extrapolate_ends(ys_all, sup, t_good, config.extrapolate_frames, rotation_only=3 + 1)
    conf_meas = np.zeros(n)
    conf_meas[meas] = [results[i].confidence for i in meas]
    conf_int = np.interp(t_all, t, conf_meas[meas])
    out = []
    centre_fixed = shot.centre if fixed else None
    meas_set = {i: k for k, i in enumerate(meas)}
    for i in range(n):
        mk = meas_set.get(i)
        is_meas = mk is not None and not outlier[mk]
        if not is_meas and not config.fill_gaps:
            reason = "outlier" if mk is not None else results[i].reason
            out.append(frame(i, None, 0.0, "none", reason))
            continue
        if sup[i] > 0 and np.all(np.isfinite(ys_all[i])):
            rvi, lfi = ys_all[i, :3], ys_all[i, 3]
            posi = centre_fixed if centre_fixed is not None else ys_all[i, 4:7]
        else:
            rvi, lfi = r_int[i].as_rotvec(), lf_int[i]
            posi = centre_fixed if centre_fixed is not None else pos_int[i]
        fi = float(np.exp(lfi))
        cam = Camera(fx=fi, fy=fi, cx=cams[0].cx, cy=cams[0].cy,
                     rotation=(Rotation.from_rotvec(rvi) * ref).as_matrix(), position=posi, distortion=dist)  # fmt: skip
        if is_meas:
            out.append(frame(i, cam, results[i].confidence, "measured", None))
        else:
            reason = "outlier" if mk is not None else results[i].reason
            out.append(frame(i, cam, config.filled_confidence * float(conf_int[i]), "filled", reason))
    shot.measured = int(sum(1 for f in out if f.source == "measured"))
    shot.filled = int(sum(1 for f in out if f.source == "filled"))
    shot.outliers = int(outlier.sum())
    return out, shot


def _stabilise_from_consensus(
    results: Sequence[FrameResult],
    image_wh: tuple[int, int],
    config: VideoConfig,
    shot_id: int,
    agreeing: int,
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
        for f in out:
            f.confidence *= share
        shot = Shot(shot_id, 0, len(results), reliable=False, consensus=len(keep), measured=n_meas)
        shot.filled = sum(f.source == "filled" for f in out)
        return out, shot
    kept = set(keep)
    sub = [
        r if i in kept or r.camera is None else replace(r, camera=None, keypoints=None, reason="outlier")
        for i, r in enumerate(results)
    ]
    out, shot = stabilise_shot(sub, image_wh, config, shot_id, _consensus=True)
    log.info(
        "shot %d: only %d of %d cameras agreed with a smooth track; stabilised from a consensus of %d",
        shot_id, agreeing, n_meas, len(keep),
    )  # fmt: skip
    for f in out:
        f.confidence *= share
    shot.reliable = False
    shot.consensus = len(keep)
    shot.outliers += n_meas - len(keep)
    return out, shot


def stabilise(
    results: Sequence[FrameResult],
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
