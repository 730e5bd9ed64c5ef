"""One camera centre per shot: the observations each frame contributes and the bundle adjustment over a shot.

A broadcast shot is usually filmed from a tripod: the centre is fixed while pan, tilt, roll and zoom change.
:func:`bundle_adjust_shot` fits one shared centre with a rotation and a focal per frame, on each frame's inlier
keypoints or, for detectors without keypoints, on pseudo-points that re-fit the frame camera's ground view
(:func:`shot_observations`); :func:`robust_centre` is its start, away from wrong per-frame cameras.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from pitchcal.camera import Camera
from pitchcal.geometry.projection import project_points
from pitchcal.geometry.rotations import rotation_matrices, rotation_vectors, rotations_about
from pitchcal.pitch import SOCCERNET_PITCH
from pitchcal.video.config import VideoConfig
from pitchcal.video.records import FloatArray, FrameCalibration

if TYPE_CHECKING:
    from scipy.sparse import lil_matrix

__all__ = ["bundle_adjust_shot", "own_residual", "robust_centre", "shot_observations"]


def shot_observations(
    res: FrameCalibration, cam: Camera, image_wh: tuple[int, int], config: VideoConfig
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """(world (M, 3), pixels (M, 2), weights (M,)) the bundle adjustment fits for one frame."""
    scale = image_wh[0] / 960.0
    if res.keypoints is not None:
        kp = np.asarray(res.keypoints, dtype=np.float64)
        world = SOCCERNET_PITCH.keypoints
        ok = np.all(np.isfinite(kp[:, :2]), axis=1) & np.all(np.isfinite(world), axis=1)
        if ok.sum() >= config.min_keypoints:
            err = cam.reprojection_errors(world[ok], kp[ok, :2])
            sel = np.flatnonzero(ok)[err < config.inlier_px * scale]
            if len(sel) >= config.min_keypoints:
                sel = sel[: config.max_points_per_frame]
                conf = kp[sel, 2] if kp.shape[1] > 2 else np.ones(len(sel))
                conf = np.where(np.isfinite(conf), np.clip(conf, 0.05, 1.0), 1.0)
                return world[sel], kp[sel, :2], conf
    # pseudo-points: re-fit the frame camera's view of the ground
    w, h = image_wh
    gx, gy = np.meshgrid(np.linspace(0.05, 0.95, 6) * (w - 1), np.linspace(0.05, 0.95, 4) * (h - 1))
    px = np.column_stack([gx.ravel(), gy.ravel()])
    g = cam.image_to_pitch(px)
    ok = np.all(np.isfinite(g), axis=1) & (np.linalg.norm(g - cam.position, axis=1) < 200.0)
    return g[ok], px[ok], np.ones(int(ok.sum()))


BEHIND_COST_PX = 200.0
"""Residual of an observation whose world point is behind a trial camera: a fixed cost (the pixel does not exist;
the refinement's cap), where the old projection clamped the depth and returned a finite, wrong pixel."""


def bundle_adjust_shot(
    cams: Sequence[Camera],
    obs: Sequence[tuple[FloatArray, FloatArray, FloatArray]],
    centre0: FloatArray,
    distortion: FloatArray,
    f_scale_px: float = 2.0,
    refine_k1: bool = False,
    fix_centre: bool = False,
    max_nfev: int = 60,
) -> tuple[FloatArray, list[Camera], FloatArray]:
    """One centre shared by all frames, a rotation and a focal per frame, minimising reprojection (robust).

    Args:
        cams: F initial cameras (rotation, focal, principal point taken from them).
        obs: F (world (M, 3), pixels (M, 2), weights (M,)).
        centre0: (3,) initial centre. distortion: (12,) the shot's lens (initial value when refined).
        refine_k1: also fit the shot's radial k1 (one value for all frames; bounded to move the image corner
            by at most 5 % more than the initial value does).
        fix_centre: keep the centre at ``centre0`` (only rotations and focals are fitted).
        max_nfev: iteration budget of the solver.

    Returns:
        (centre (3,), F cameras (with the shot's distortion), (F,) median residual px per frame).
    """
    from scipy.optimize import least_squares  # imported here: `import pitchcal` stays light
    nf = len(cams)
    cx, cy = cams[0].cx, cams[0].cy
    counts = np.array([len(o[0]) for o in obs])
    owner = np.repeat(np.arange(nf), counts)
    world = np.concatenate([o[0] for o in obs])
    pix = np.concatenate([o[1] for o in obs])
    wts = np.sqrt(np.concatenate([o[2] for o in obs]))
    f_med = float(np.median([0.5 * (c.fx + c.fy) for c in cams]))
    rc2 = (cx / f_med) ** 2 + (cy / f_med) ** 2  # squared normalised radius of the image corner
    ng = 4  # global parameters: centre (3) and k1 x rc2 (the relative radial shift at the corner)
    x0 = np.concatenate(
        [
            np.asarray(centre0, float),
            [float(distortion[0]) * rc2],
            np.concatenate([rotation_vectors(c.rotation) for c in cams]),
            np.log([0.5 * (c.fx + c.fy) for c in cams]),
        ]
    )

    def unpack(x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        d = np.array(distortion, dtype=np.float64)
        d[0] = x[3] / rc2
        return x[:3], d, x[ng : ng + 3 * nf].reshape(nf, 3), np.exp(x[ng + 3 * nf :])

    def fun(x: FloatArray) -> FloatArray:
        c, d, rv, f = unpack(x)
        uv, _ = project_points(
            world[:, None, :], rotation_matrices(rv)[owner], np.broadcast_to(c, (len(world), 3)), f[owner],
            np.array([cx, cy]), d[None] if np.any(d != 0) else None,
        )  # fmt: skip
        r = np.nan_to_num(uv[:, 0] - pix, nan=BEHIND_COST_PX)
        return (r * wts[:, None]).ravel()

    sp = _jacobian_sparsity(owner, nf, ng, len(x0))
    lo, hi = _bounds(x0, nf, fix_centre, refine_k1)
    sol = least_squares(
        fun, x0, jac_sparsity=sp, method="trf", loss="soft_l1", f_scale=f_scale_px, x_scale="jac",
        max_nfev=max_nfev, bounds=(lo, hi),
    )  # fmt: skip
    c, dist, rv, f = unpack(sol.x)
    if fix_centre:
        c = np.asarray(centre0, dtype=np.float64)
    if not refine_k1:
        dist = np.asarray(distortion, dtype=np.float64)
    out = [
        Camera(fx=f[i], fy=f[i], cx=cx, cy=cy, rotation=rotations_about(rv[i]), position=c,
               distortion=dist)
        for i in range(nf)
    ]  # fmt: skip
    r = np.linalg.norm((sol.fun.reshape(-1, 2) / wts[:, None]), axis=1)
    med = np.array([np.median(r[owner == i]) if counts[i] else np.nan for i in range(nf)])
    return c, out, med


def _jacobian_sparsity(owner: npt.NDArray[np.int_], nf: int, ng: int, n_params: int) -> lil_matrix:
    """Which parameters each residual depends on: the ``ng`` global ones and its own frame's rotation and focal
    (the parameters are ``ng`` globals, then 3 rotation-vector entries per frame, then one log-focal per frame)."""
    from scipy.sparse import lil_matrix  # imported here: `import pitchcal` stays light
    m = len(owner)
    sp = lil_matrix((2 * m, n_params), dtype=np.int8)
    rows = np.arange(2 * m)
    own2 = np.repeat(owner, 2)
    sp[:, :ng] = 1
    for k in range(3):
        sp[rows, ng + 3 * own2 + k] = 1
    sp[rows, ng + 3 * nf + own2] = 1
    return sp


def _bounds(x0: FloatArray, nf: int, fix_centre: bool, refine_k1: bool) -> tuple[FloatArray, FloatArray]:
    """(lower, upper) bounds of the adjustment around its start ``x0``: they keep a frame with bad points from
    running away (focal within x0.5..x2, rotation within 0.5 rad, centre within 15 m or fixed)."""
    span = np.concatenate(
        [
            np.full(3, 1e-9 if fix_centre else 15.0),
            [0.05 if refine_k1 else 1e-9],
            np.full(3 * nf, 0.5),
            np.full(nf, math.log(2.0)),
        ]
    )
    lo, hi = x0 - span, x0 + span
    if x0[2] < 0:  # the centre stays above the ground (z down): at most halfway down to it
        hi[2] = min(hi[2], 0.5 * x0[2])
        lo[2] = min(lo[2], hi[2] - 1e-3)
    return lo, hi


def robust_centre(
    cams: Sequence[Camera], weights: FloatArray, gate_m: float
) -> tuple[FloatArray, FloatArray]:
    """Weighted mean of the centres near their median: ((3,) centre, (F,) bool frames within the gate).

    The gate is ``max(gate_m, 4 x the median distance to the median)``: wrong per-frame cameras (a mirrored or
    misassigned solution) sit far from the tripod and would pull the bundle adjustment away.
    """
    pos = np.array([c.position for c in cams])
    med = np.median(pos, axis=0)
    d = np.linalg.norm(pos - med, axis=1)
    keep = d <= max(gate_m, 4.0 * float(np.median(d)))
    w = weights[keep]
    return np.average(pos[keep], axis=0, weights=w if w.sum() > 0 else None), keep


def own_residual(cam: Camera, obs: tuple[FloatArray, FloatArray, FloatArray]) -> float:
    if len(obs[0]) == 0:
        return float("nan")
    return float(np.median(cam.reprojection_errors(obs[0], obs[1])))
