"""Stable cameras over a broadcast: shot cuts, one camera centre per shot, smoothing and gap filling.

The single-frame calibrator answers each frame on its own, so its cameras jitter and sometimes miss. A broadcast
shot, though, is usually filmed by a PTZ head on a tripod: the camera centre is fixed and only pan, tilt, roll and
zoom change smoothly. This module uses that:

1. **Cuts** (:func:`detect_cuts`): a colour-histogram + thumbnail distance between consecutive frames, tested
   against an absolute threshold and against its local median, plus a camera-jump test (the pitch seen by one
   frame moves by more than a threshold in the next, consistently on both sides of the boundary).
2. **One centre per shot** (:func:`stabilise_shot`): a robust median of the per-frame centres initialises a
   small bundle adjustment over the whole shot (shared centre, per-frame rotation and focal) on each frame's
   keypoints (inliers of its own camera) or, for detectors without keypoints, on pseudo-points that re-fit the
   frame camera's ground homography. The shot's distortion is fixed once (median of the frames'). A shot whose
   frames do not fit one centre falls back to free per-frame poses.
3. **Smoothing and gap filling**: a robust local-quadratic fixed-lag smoother (tricube kernel over ``±window``
   frames, bisquare reweighting so bad frames drop out) on rotation vectors (relative to the shot's mean
   rotation) and log-focal; frames without a camera inside a shot get the smoother's value, or an interpolation
   (slerp / log-linear) between the nearest measured frames; past a shot's first / last inlier the track goes on
   with its end velocity, damped.
4. **Low-agreement shots** (the detector failing on a view: too few cameras agree with one smooth track): the
   largest set of cameras that fit one tripod centre (:func:`consensus_frames`) is stabilised alone when it is
   big enough; otherwise the per-frame cameras are kept and the other frames filled from the plausible ones.
   Either way every frame of a shot with a plausible camera gets one, and the shot's confidences are scaled by
   the consensus share (``Shot.reliable`` False, ``Shot.consensus``).

Video I/O: :func:`iter_video` decodes with OpenCV and, for an mp4 cut short, stops before the first frame whose
data is not complete (:mod:`pitchcal.mp4`); :class:`VideoWriter` writes fast-start mp4s, so that a copy of one
cut short still decodes.

It works on :class:`FrameResult` lists from any detector (camera or None, keypoints used, confidence), and on
per-frame signatures from :func:`frame_signature`. Pure numpy/scipy; OpenCV only to decode and encode video.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix
from scipy.spatial.transform import Rotation

from pitchcal._io import atomic_write, commit, temp_beside
from pitchcal.camera import Camera
from pitchcal.pitch import SOCCERNET_PITCH
from pitchcal.video_check import check_with_images

log = logging.getLogger(__name__)

FloatArray = np.ndarray


# ---------------------------------------------------------------------------------------------- data types
@dataclass
class FrameResult:
    """One frame's single-image calibration, from any detector.

    Attributes:
        index: frame index in the video (0-based, counting every decoded frame).
        camera: the frame's camera in its own pixels, or None.
        confidence: in [0, 1].
        keypoints: (57, 3) float64 x, y px and confidence of the keypoints the camera was fitted on (NaN =
            not used), or None when the detector gives none.
        reason: why there is no camera (free text or an enum name), None when there is one.
        timestamp: seconds from the start of the video.
    """

    index: int
    camera: Camera | None
    confidence: float = 0.0
    keypoints: FloatArray | None = None
    reason: str | None = None
    timestamp: float | None = None

    def to_record(self) -> dict[str, Any]:
        kp = None
        if self.keypoints is not None:
            kp = [[None if not np.isfinite(v) else round(float(v), 3) for v in row] for row in self.keypoints]
        return {
            "index": self.index,
            "timestamp": self.timestamp,
            "camera": None if self.camera is None else self.camera.to_dict(),
            "confidence": float(self.confidence),
            "reason": self.reason,
            "keypoints": kp,
        }

    @classmethod
    def from_record(cls, rec: dict[str, Any]) -> FrameResult:
        kp = rec.get("keypoints")
        kpa = (
            None if kp is None else np.array([[np.nan if v is None else v for v in row] for row in kp], float)
        )
        cam = rec.get("camera")
        return cls(
            index=int(rec["index"]),
            camera=None if cam is None else Camera.from_dict(cam),
            confidence=float(rec.get("confidence") or 0.0),
            keypoints=kpa,
            reason=rec.get("reason"),
            timestamp=rec.get("timestamp"),
        )


@dataclass
class StableFrame:
    """One frame of the stabilised output.

    Attributes:
        index, timestamp: as in :class:`FrameResult`. camera: the stabilised camera or None.
        confidence: the frame's own confidence (measured), or a reduced one for filled frames.
        shot: shot id (0-based, in order). source: ``"measured"`` (had a per-frame camera, kept), ``"filled"``
            (no usable per-frame camera; interpolated inside its shot) or ``"none"``.
        reason: why there is no camera, or why a measured camera was replaced (``"outlier"``).
    """

    index: int
    timestamp: float | None
    camera: Camera | None
    confidence: float
    shot: int
    source: str
    reason: str | None = None

    def to_record(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "timestamp": self.timestamp,
            "camera": None if self.camera is None else self.camera.to_dict(),
            "confidence": round(float(self.confidence), 4),
            "shot": self.shot,
            "source": self.source,
            "reason": self.reason,
        }


@dataclass(frozen=True)
class VideoConfig:
    """Every threshold of the video stabiliser (pixel values are for a 960-pixel-wide frame and scale with it).

    Attributes:
        cut_distance: absolute signature distance above which a boundary may be a cut.
        cut_ratio: ... and it must exceed this multiple of the median distance of its neighbours.
        cut_context: neighbours on each side for that median.
        cut_jump_px: a camera jump larger than this between consecutive frames (both sides consistent) is a cut,
            when the signature distance there is also at least ``cut_jump_distance`` and 3x its local median.
        min_shot_frames: shorter shots are merged into the previous one unless the cut is certain.
        smooth: smooth and fill (False: per-frame cameras as they are, only shot ids).
        window: half-width of the smoother in frames (the output lags the input by at most this).
        fixed_centre: estimate one camera centre per shot.
        refine_k1: fit the shot's radial k1 in the adjustment (when most frames give keypoints). Off: on
            synthetic sequences it wandered (±5 % at the corner) with 2 px keypoint noise and cost Acc@5; the
            median of the frames' own k1 is steadier.
        centre_gate_m: frames whose own centre is further than max(this, 4x the median spread) from the shot's
            median centre are wrong cameras: left out of the adjustment and replaced (with a fixed centre).
        centre_fallback_px: a shot whose bundle adjustment leaves a median residual above this (and 2x the
            per-frame one) is not a fixed-centre shot; its frames keep free poses.
        inlier_px: keypoints further than this from their own frame's camera are not used.
        outlier_px: a measured frame further than this from the smoothed camera (median over its view) is an
            outlier and replaced by the smoothed value.
        min_keypoints: frames with fewer inlier keypoints use pseudo-points from their camera instead.
        max_points_per_frame: cap on observations per frame in the bundle adjustment.
        fill_gaps: give frames without a camera the interpolated one inside their shot.
        filled_confidence: factor applied to the neighbours' confidence for filled frames.
        min_shot_inliers, min_inlier_share: a shot where fewer measured cameras than max(these) agree with the
            smoothed track is a low-agreement shot: it is stabilised again from its largest consensus (the
            frames that fit one tripod centre, :func:`consensus_frames`), every frame gets a camera, and all
            confidences of the shot are scaled by the consensus share.
        consensus_px: a frame is consistent with a candidate centre when its observations, refitted with the
            centre fixed there (rotation and focal free), leave a median residual below this.
        consensus_candidates: candidate centres tried (the most confident frames', then spread over the shot).
        extrapolate_frames: beyond a shot's first / last inlier frame its track goes on with the end velocity,
            damped with this time constant (frames; 0: held constant).
        plausible_confidence: in a shot without a consensus, only per-frame cameras at least this confident fill
            the other frames (below 0.05 the default model's cameras were wrong 94 % of the time, from 0.1 right
            81 %); a shot with none is filled from the cameras it has.
        check_images: after stabilising, judge every camera by the frame's own marking pixels
            (:func:`pitchcal.video_check.check_with_images`): a stabilised camera that fits clearly worse than the
            frame's per-frame camera gives way to it, a filled camera off the markings becomes null.
    """

    cut_distance: float = 0.25
    cut_ratio: float = 4.0
    cut_context: int = 6
    cut_jump_px: float = 120.0
    cut_jump_distance: float = 0.03
    min_shot_frames: int = 3
    smooth: bool = True
    window: int = 8
    fixed_centre: bool = True
    refine_k1: bool = False
    centre_gate_m: float = 3.0
    centre_fallback_px: float = 6.0
    inlier_px: float = 8.0
    outlier_px: float = 25.0
    min_keypoints: int = 6
    max_points_per_frame: int = 24
    fill_gaps: bool = True
    filled_confidence: float = 0.5
    min_shot_inliers: int = 3
    min_inlier_share: float = 0.3
    consensus_px: float = 6.0
    consensus_candidates: int = 12
    plausible_confidence: float = 0.1
    extrapolate_frames: float = 16.0
    check_images: bool = True


@dataclass
class Shot:
    """A run of frames between two cuts (positions ``start..stop-1`` in the result list)."""

    id: int
    start: int
    stop: int
    centre: FloatArray | None = None
    fixed_centre: bool = False
    measured: int = 0
    filled: int = 0
    outliers: int = 0
    residual_px: float = float("nan")
    reliable: bool = True
    consensus: int | None = None

    def to_dict(self, indices: Sequence[int]) -> dict[str, Any]:
        return {
            "id": self.id,
            "first_frame": int(indices[self.start]),
            "last_frame": int(indices[self.stop - 1]),
            "frames": self.stop - self.start,
            "measured": self.measured,
            "filled": self.filled,
            "outliers": self.outliers,
            "fixed_centre": self.fixed_centre,
            "reliable": self.reliable,
            "consensus": self.consensus,
            "centre_m": None if self.centre is None else [round(float(v), 3) for v in self.centre],
            "residual_px": None if not math.isfinite(self.residual_px) else round(self.residual_px, 3),
        }


# ---------------------------------------------------------------------------------------------- signatures
SIGNATURE_HIST = (16, 4)
SIGNATURE_THUMB = (16, 9)


def frame_signature(image: np.ndarray) -> npt.NDArray[np.float32]:
    """A compact description of a frame for cut detection.

    Returns:
        (80 + 144,) float32: a 16x4 hue-saturation histogram (sums to 1; 16 extra bins of value) and a 16x9
        grey thumbnail in [0, 1].
    """
    small = cv2.resize(image, (64, 36), interpolation=cv2.INTER_AREA)
    hsv = cv2.cvtColor(small, cv2.COLOR_BGR2HSV)
    hs = cv2.calcHist([hsv], [0, 1], None, list(SIGNATURE_HIST), [0, 180, 0, 256]).ravel()
    v = cv2.calcHist([hsv], [2], None, [16], [0, 256]).ravel()
    hist = np.concatenate([hs / max(hs.sum(), 1.0), v / max(v.sum(), 1.0)])
    grey = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
    thumb = cv2.resize(grey, SIGNATURE_THUMB, interpolation=cv2.INTER_AREA).ravel() / 255.0
    return np.concatenate([hist, thumb]).astype(np.float32)


def signature_distance(a: npt.ArrayLike, b: npt.ArrayLike) -> float:
    """Distance in [0, ~2] between two signatures: half the L1 histogram distance plus the thumbnail's mean
    absolute difference (x2), averaged with the value histogram."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    nh = SIGNATURE_HIST[0] * SIGNATURE_HIST[1]
    d_hs = 0.5 * np.abs(a[:nh] - b[:nh]).sum()
    d_v = 0.5 * np.abs(a[nh : nh + 16] - b[nh : nh + 16]).sum()
    d_t = 2.0 * np.abs(a[nh + 16 :] - b[nh + 16 :]).mean()
    return float(0.5 * (d_hs + d_v) + d_t)


# ---------------------------------------------------------------------------------------------- cameras
def view_displacement_px(
    a: Camera, b: Camera, image_wh: tuple[int, int], grid: tuple[int, int] = (7, 5)
) -> float:
    """Median image motion (px) of the ground seen by ``a`` when viewed by ``b`` (a camera-jump measure).

    Ground points are the back-projection of a pixel grid of ``a`` (those within 150 m of the camera); when fewer
    than 4 exist, the rotation angle times the focal length and the centre distance stand in.
    """
    w, h = image_wh
    gx, gy = np.meshgrid(np.linspace(0.1, 0.9, grid[0]) * w, np.linspace(0.1, 0.9, grid[1]) * h)
    px = np.column_stack([gx.ravel(), gy.ravel()])
    g = a.image_to_pitch(px)
    ok = np.all(np.isfinite(g), axis=1) & (np.linalg.norm(g - a.position, axis=1) < 150.0)
    if ok.sum() >= 4:
        uv, front = b.project(g[ok])
        d = np.linalg.norm(uv - px[ok], axis=1)
        d[~front | ~np.isfinite(d)] = 10.0 * w
        return float(np.median(d))
    ang = Rotation.from_matrix(a.rotation @ b.rotation.T).magnitude()
    return float(ang * 0.5 * (a.fx + b.fx) + 20.0 * np.linalg.norm(a.position - b.position))


# ---------------------------------------------------------------------------------------------- cuts
def detect_cuts(
    signatures: npt.ArrayLike | None,
    cameras: Sequence[Camera | None],
    image_wh: tuple[int, int],
    config: VideoConfig = VideoConfig(),
) -> list[int]:
    """Positions where a new shot starts (a boundary between position p-1 and p; 0 is never returned).

    Args:
        signatures: (N, D) from :func:`frame_signature`, or None (camera test only).
        cameras: N per-frame cameras (None where none).
        image_wh: (W, H) of the frames.

    Returns:
        Sorted positions p in 1..N-1.
    """
    n = len(cameras)
    if n < 2:
        return []
    scale = image_wh[0] / 960.0
    score = np.zeros(n)  # how sure we are of a cut at p (>= 1: certain)
    if signatures is not None:
        sig = np.asarray(signatures, dtype=np.float64)
        if len(sig) != n:
            raise ValueError(f"signatures has {len(sig)} rows, expected {n}")
        d = np.array([0.0] + [signature_distance(sig[i - 1], sig[i]) for i in range(1, n)])
        k = config.cut_context
        for p in range(1, n):
            ctx = np.concatenate([d[max(1, p - k) : p], d[p + 1 : p + 1 + k]])
            base = float(np.median(ctx)) if len(ctx) else 0.0
            rel = d[p] / max(base * config.cut_ratio, 1e-6)
            ab = d[p] / config.cut_distance
            score[p] = max(score[p], min(rel, ab))
    else:
        d = np.zeros(n)
    # camera jumps: nearest cameras on each side of the boundary (up to 2), consistent within each side
    valid = [i for i, c in enumerate(cameras) if c is not None]
    thr = config.cut_jump_px * scale
    for j in range(1, len(valid)):
        a_i, b_i = valid[j - 1], valid[j]
        ca, cb = cameras[a_i], cameras[b_i]
        assert ca is not None and cb is not None
        if b_i - a_i > 1 + 2 * config.window:
            continue  # too far apart to tell a pan from a cut
        jump = view_displacement_px(ca, cb, image_wh)
        if jump <= thr:
            continue
        left = [valid[x] for x in range(max(0, j - 2), j)]
        right = [valid[x] for x in range(j, min(len(valid), j + 2))]
        if len(left) < 2 or len(right) < 2:
            continue  # a single-frame excursion cannot be told from a cut; leave it to the histograms
        cl = [cameras[i] for i in left]
        cr = [cameras[i] for i in right]
        consistent = (
            view_displacement_px(cl[0], cl[1], image_wh) < thr  # type: ignore[arg-type]
            and view_displacement_px(cr[0], cr[1], image_wh) < thr  # type: ignore[arg-type]
            and all(view_displacement_px(x, y, image_wh) > thr for x in cl for y in cr)  # type: ignore[arg-type]
        )
        if not consistent:
            continue
        # put the cut at the boundary with the largest image change between the two cameras
        p = b_i if b_i - a_i == 1 else a_i + 1 + int(np.argmax(d[a_i + 1 : b_i + 1]))
        if signatures is not None:
            # the image must change too: consistent pairs of wrong cameras (a detector failing on a view)
            # otherwise look like a jump
            k = config.cut_context
            ctx = np.concatenate([d[max(1, p - k) : p], d[p + 1 : p + 1 + k]])
            base = float(np.median(ctx)) if len(ctx) else 0.0
            if d[p] < max(config.cut_jump_distance, 3.0 * base):
                continue
        score[p] = max(score[p], 1.0)
    cuts = [p for p in range(1, n) if score[p] >= 1.0]
    # enforce a minimum shot length: keep the stronger of two close cuts
    out: list[int] = []
    for p in cuts:
        if out and p - out[-1] < config.min_shot_frames:
            if score[p] > score[out[-1]]:
                out[-1] = p
            continue
        out.append(p)
    return out


# ---------------------------------------------------------------------------------------------- one shot
def _observations(
    res: FrameResult, cam: Camera, image_wh: tuple[int, int], config: VideoConfig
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


def _project_batch(
    world: FloatArray,
    rvec: FloatArray,
    centre: FloatArray,
    f: FloatArray,
    cx: float,
    cy: float,
    dist: FloatArray,
) -> FloatArray:
    """Project (M, 3) world points with per-point rotation vectors (M, 3), focal (M,), one centre: (M, 2) px."""
    from pitchcal.camera import distort_normalised

    r = Rotation.from_rotvec(rvec)
    pc = r.apply(world - centre)
    z = np.where(pc[:, 2] > 1e-3, pc[:, 2], 1e-3)
    xy = pc[:, :2] / z[:, None]
    if np.any(dist != 0):
        xy = distort_normalised(xy, dist)
    return np.column_stack([f * xy[:, 0] + cx, f * xy[:, 1] + cy])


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
            np.concatenate([Rotation.from_matrix(c.rotation).as_rotvec() for c in cams]),
            np.log([0.5 * (c.fx + c.fy) for c in cams]),
        ]
    )

    def unpack(x: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        d = np.array(distortion, dtype=np.float64)
        d[0] = x[3] / rc2
        return x[:3], d, x[ng : ng + 3 * nf].reshape(nf, 3), np.exp(x[ng + 3 * nf :])

    def fun(x: FloatArray) -> FloatArray:
        c, d, rv, f = unpack(x)
        uv = _project_batch(world, rv[owner], c, f[owner], cx, cy, d)
        return ((uv - pix) * wts[:, None]).ravel()

    m = len(world)
    sp = lil_matrix((2 * m, len(x0)), dtype=np.int8)
    rows = np.arange(2 * m)
    own2 = np.repeat(owner, 2)
    sp[:, :ng] = 1
    for k in range(3):
        sp[rows, ng + 3 * own2 + k] = 1
    sp[rows, ng + 3 * nf + own2] = 1
    # bounds keep a frame with bad points from running away (focal within x0.5..x2, rotation within 0.5 rad)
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
        Camera(fx=f[i], fy=f[i], cx=cx, cy=cy, rotation=Rotation.from_rotvec(rv[i]).as_matrix(), position=c,
               distortion=dist)
        for i in range(nf)
    ]  # fmt: skip
    r = np.linalg.norm((sol.fun.reshape(-1, 2) / wts[:, None]), axis=1)
    med = np.array([np.median(r[owner == i]) if counts[i] else np.nan for i in range(nf)])
    return c, out, med


def _robust_centre(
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


def _smooth_series(
    t: FloatArray, y: FloatArray, w: FloatArray, t_out: FloatArray, window: int
) -> tuple[FloatArray, FloatArray]:
    """Local-quadratic weighted regression (tricube kernel, half-width ``window``) of (N, D) y at t_out.

    Returns:
        ((T, D) values, (T,) support: the kernel weight sum; 0 where too few samples for a fit).
    """
    out = np.full((len(t_out), y.shape[1]), np.nan)
    support = np.zeros(len(t_out))
    hw = float(window) + 1.0
    for k, t0 in enumerate(t_out):
        sel = np.flatnonzero((np.abs(t - t0) < hw) & (w > 0))
        if len(sel) == 0:
            continue
        u = (t[sel] - t0) / hw
        kw = w[sel] * (1 - np.abs(u) ** 3) ** 3
        if kw.sum() <= 0:
            continue
        span_l, span_r = (t[sel] < t0).any(), (t[sel] > t0).any()
        deg = 2 if len(sel) >= 5 and span_l and span_r else (1 if len(sel) >= 3 else 0)
        if deg == 2 and not ((t[sel] <= t0).sum() >= 2 and (t[sel] >= t0).sum() >= 2):
            deg = 1
        a = np.vander(u, deg + 1, increasing=True)
        sw = np.sqrt(kw)
        coef, *_ = np.linalg.lstsq(a * sw[:, None], y[sel] * sw[:, None], rcond=None)
        out[k] = coef[0]
        support[k] = kw.sum()
    return out, support


_VELOCITY_FRAMES = 3  # the end velocity: smoothed track difference over this many frames


def _extrapolate_ends(
    ys: FloatArray, support: FloatArray, t_good: FloatArray, tau: float, rotation_only: int
) -> None:
    """Frames before the first / after the last inlier of a shot: continue the smoothed track with its end
    velocity, damped (``x_end + v tau (1 - exp(-k / tau))`` at ``k`` frames out), in place.

    The smoother's one-sided fits near an end are noisy and stop at its window; a constant beyond it lags a
    pan or zoom that goes on (on the default model's sequences the missed frames at a shot's end were mostly
    zooms in). Only the first ``rotation_only`` columns (rotation vector, log-focal) move; a free centre stays.

    Args:
        ys: (T, D) smoothed values at every frame of the shot (NaN where no fit), modified.
        support: (T,) the smoother's support, set > 0 where a value is written. t_good: inlier frame times.
        tau: damping in frames (0: constant at the end value).
    """
    if len(t_good) == 0:
        return
    n = len(ys)
    for end, step in ((int(t_good.max()), 1), (int(t_good.min()), -1)):
        if not np.all(np.isfinite(ys[end])):
            continue
        back = end - step * min(_VELOCITY_FRAMES, int(t_good.max() - t_good.min()))
        v = np.zeros(ys.shape[1])
        if back != end and np.all(np.isfinite(ys[back])):
            v[:rotation_only] = (ys[end, :rotation_only] - ys[back, :rotation_only]) / abs(end - back)
        k = np.arange(1, (n - end) if step > 0 else end + 1)  # every frame past the end, the last one too
        if len(k) == 0:
            continue
        gain = tau * (1.0 - np.exp(-k / tau)) if tau > 0 else np.zeros(len(k))
        idx = end + step * k
        ys[idx] = ys[end] + gain[:, None] * v[None, :]
        support[idx] = np.maximum(support[idx], 1e-6)


def _interp_fill(
    t: FloatArray, rots: Rotation, lf: FloatArray, t_out: FloatArray
) -> tuple[Rotation, FloatArray]:
    """Slerp / linear log-focal between the nearest samples; constant beyond the ends."""
    from scipy.spatial.transform import Slerp

    tc = np.clip(t_out, t[0], t[-1])
    if len(t) == 1:
        return Rotation.from_quat(np.repeat(rots.as_quat()[:1], len(t_out), axis=0)), np.full(
            len(t_out), lf[0]
        )
    return Slerp(t, rots)(tc), np.interp(tc, t, lf)


def consensus_frames(
    results: Sequence[FrameResult], image_wh: tuple[int, int], config: VideoConfig = VideoConfig()
) -> tuple[list[int], FloatArray | None]:
    """The largest set of a shot's per-frame cameras that fit one tripod centre (a RANSAC over centres).

    Each candidate centre (a frame's own centre: the most confident frames first, then frames spread over the
    shot) is tested by refitting every frame's observations (its inlier keypoints, or pseudo-points of its
    ground view) with the centre fixed there, rotation and focal free; the frames left within
    ``consensus_px`` are consistent with it. The pan/tilt/zoom of a shot leave the centre where it is, so this
    holds over the whole shot, unlike a comparison of views. The candidate with the most consistent frames
    (confidence breaks ties) wins; its own frame is always in.

    Returns:
        (positions in ``results`` of the consensus frames, in order; the winning centre (3,), None when the shot
        has no camera).
    """
    meas = [i for i, r in enumerate(results) if r.camera is not None]
    if not meas:
        return [], None
    cams: list[Camera] = [results[i].camera for i in meas]  # type: ignore[misc]
    conf = np.array([max(results[i].confidence, 0.0) for i in meas])
    best_single = [meas[int(np.argmax(conf))]]
    if len(meas) < 2:
        return best_single, cams[int(np.argmax(conf))].position
    scale = image_wh[0] / 960.0
    obs = [_observations(results[i], c, image_wh, config) for i, c in zip(meas, cams, strict=True)]
    usable = [k for k, o in enumerate(obs) if len(o[0]) >= 4]
    if not usable:
        return best_single, cams[int(np.argmax(conf))].position
    m = config.consensus_candidates
    by_conf = [usable[k] for k in np.argsort(-conf[usable], kind="stable")]
    cand = by_conf[: max(1, m // 2)]
    spread = [usable[int(round(x))] for x in np.linspace(0, len(usable) - 1, m)]
    cand += [k for k in spread if k not in cand][: m - len(cand)]
    # undistorted pixels of every usable frame (its own lens), for the closed-form fits below
    und = []
    for j in usable:
        c = cams[j]
        w, px, wt = obs[j]
        pp = np.array([c.cx, c.cy])
        if c.has_distortion:
            fj = 0.5 * (c.fx + c.fy)
            px = c.undistort_normalised((px - pp) / fj) * fj + pp
        und.append((w, px, wt, pp, 0.5 * (c.fx + c.fy)))
    best: tuple[float, list[int], FloatArray] | None = None
    for k in cand:
        centre = cams[k].position
        med = np.array([_fixed_centre_residual(w, px, wt, pp, f0, centre) for w, px, wt, pp, f0 in und])
        ok = {usable[j] for j in np.flatnonzero(med < config.consensus_px * scale)} | {k}
        score = float(sum(1.0 + conf[j] for j in ok))
        if best is None or score > best[0]:
            best = (score, sorted(ok), np.array(centre, dtype=np.float64))
    if best is None:
        return best_single, cams[int(np.argmax(conf))].position
    return [meas[j] for j in best[1]], best[2]


_LOG_F_GRID = np.linspace(-0.5, 0.5, 21)
_LOG_F_FINE = np.linspace(-0.05, 0.05, 11)


def _fixed_centre_residual(
    world: FloatArray, px: FloatArray, wt: FloatArray, pp: FloatArray, f0: float, centre: FloatArray
) -> float:
    """Median reprojection residual (px) of one frame's (undistorted) observations by the best camera with its
    centre at ``centre``: for each focal of a grid around ``f0`` (x0.6..x1.65, then refined) the rotation is
    the closed-form Wahba / Kabsch solution of the viewing directions. A few hundred microseconds per frame.

    Args:
        world: (M, 3) points. px: (M, 2) undistorted pixels. wt: (M,) weights. pp: (2,) principal point.
    """
    a = world - centre
    a /= np.linalg.norm(a, axis=1, keepdims=True)  # directions in the world
    d = px - pp

    def residual(log_f: FloatArray) -> FloatArray:
        f = f0 * np.exp(log_f)  # (G,)
        b = np.concatenate([d[None] / f[:, None, None], np.ones((len(f), len(d), 1))], axis=2)  # (G, M, 3)
        b /= np.linalg.norm(b, axis=2, keepdims=True)
        m = np.einsum("gmi,gmj->gij", b * wt[None, :, None], np.broadcast_to(a, b.shape))  # (G, 3, 3)
        u, _, vt = np.linalg.svd(m)
        sgn = np.sign(np.linalg.det(u @ vt))
        u[:, :, 2] *= sgn[:, None]
        r = u @ vt  # world -> camera rotations
        pc = np.einsum("gij,mj->gmi", r, world - centre)
        z = pc[:, :, 2]
        uv = pc[:, :, :2] / np.where(z > 1e-6, z, np.nan)[:, :, None] * f[:, None, None]
        e = np.linalg.norm(uv - d[None], axis=2)
        e = np.where(np.isfinite(e), e, 1e6)
        return np.median(e, axis=1)

    coarse = residual(_LOG_F_GRID)
    lf = _LOG_F_GRID[int(np.argmin(coarse))]
    fine = residual(lf + _LOG_F_FINE)
    return float(min(coarse.min(), fine.min()))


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
        obs = [_observations(results[i], c, image_wh, config) for i, c in zip(meas, cams0, strict=True)]
        usable = [k for k, o in enumerate(obs) if len(o[0]) >= 4]
        c0, near = _robust_centre(cams0, conf, config.centre_gate_m)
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
                own = np.array([_own_residual(cams0[k], obs[k]) for k in usable])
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
        ys, _sup = _smooth_series(t, y, w, t, config.window)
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
    ys_all, sup = _smooth_series(t, y, w, t_all, config.window)
    good = w > 0
    t_good = t[good] if good.any() else t
    rot_good = Rotation.from_rotvec(rv[good] if good.any() else rv)
    r_int, lf_int = _interp_fill(t_good, rot_good, (lf[good] if good.any() else lf), t_all)
    pos_good = pos[good] if good.any() else pos
    pos_int = np.column_stack(
        [np.interp(np.clip(t_all, t_good[0], t_good[-1]), t_good, pos_good[:, k]) for k in range(3)]
    )
    _extrapolate_ends(ys_all, sup, t_good, config.extrapolate_frames, rotation_only=3 + 1)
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
    neighbours (:func:`_fill_from_neighbours`); scale all confidences of the shot by the consensus share."""
    keep, _centre = consensus_frames(results, image_wh, config)
    n_meas = sum(r.camera is not None for r in results)
    share = len(keep) / max(n_meas, 1)
    if len(keep) < max(config.min_shot_inliers, config.min_inlier_share * n_meas):
        log.info(
            "shot %d: only %d of %d cameras agree (consensus %d); kept, and the others filled from them",
            shot_id, agreeing, n_meas, len(keep),
        )  # fmt: skip
        out = _fill_from_neighbours(results, image_wh, config, shot_id)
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


def _fill_from_neighbours(
    results: Sequence[FrameResult], image_wh: tuple[int, int], config: VideoConfig, shot_id: int
) -> list[StableFrame]:
    """Per-frame cameras kept; a frame without one gets the interpolation of its previous and next plausible
    (``plausible_confidence``) measured frames when those two agree (view displacement under ``outlier_px``),
    else the nearer one's camera. A shot with no plausible camera is filled from whatever cameras it has (the
    issue asks for complete shots; their low confidences, already scaled by the missing consensus, say how
    little to trust them); nothing only when the shot has no camera at all."""
    from scipy.spatial.transform import Slerp

    meas = [
        i
        for i, r in enumerate(results)
        if r.camera is not None and r.confidence >= config.plausible_confidence
    ]
    if not meas:
        meas = [i for i, r in enumerate(results) if r.camera is not None]
    thr = config.outlier_px * image_wh[0] / 960.0
    out = []
    for i, r in enumerate(results):
        if r.camera is not None:
            out.append(StableFrame(r.index, r.timestamp, r.camera, r.confidence, shot_id, "measured", None))
            continue
        if not meas:
            out.append(StableFrame(r.index, r.timestamp, None, 0.0, shot_id, "none", r.reason))
            continue
        k = int(np.searchsorted(meas, i))
        prev = meas[k - 1] if k > 0 else None
        nxt = meas[k] if k < len(meas) else None
        if prev is not None and nxt is not None:
            a, b = results[prev], results[nxt]
            assert a.camera is not None and b.camera is not None
            if view_displacement_px(a.camera, b.camera, image_wh) < thr:
                u = (i - prev) / (nxt - prev)
                rot = Slerp(
                    [0.0, 1.0], Rotation.from_matrix(np.array([a.camera.rotation, b.camera.rotation]))
                )(u)
                fi = math.exp((1 - u) * math.log(a.camera.fx) + u * math.log(b.camera.fx))
                near = a if u <= 0.5 else b
                assert near.camera is not None
                cam = replace(
                    near.camera, fx=fi, fy=fi * near.camera.fy / near.camera.fx, rotation=rot.as_matrix(),
                    position=(1 - u) * a.camera.position + u * b.camera.position,
                )  # fmt: skip
                conf = (1 - u) * a.confidence + u * b.confidence
                out.append(StableFrame(r.index, r.timestamp, cam, config.filled_confidence * conf, shot_id, "filled",
                                       r.reason))  # fmt: skip
                continue
        cands = [j for j in (prev, nxt) if j is not None]
        j = min(cands, key=lambda j: (abs(j - i), -results[j].confidence))
        src = results[j]
        out.append(StableFrame(r.index, r.timestamp, src.camera, config.filled_confidence * src.confidence, shot_id,
                               "filled", r.reason))  # fmt: skip
    return out


def _own_residual(cam: Camera, obs: tuple[FloatArray, FloatArray, FloatArray]) -> float:
    if len(obs[0]) == 0:
        return float("nan")
    return float(np.median(cam.reprojection_errors(obs[0], obs[1])))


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


# ---------------------------------------------------------------------------------------------- metrics
def projected_jitter_px(
    estimated: Sequence[Camera | None],
    truth: Sequence[Camera],
    image_wh: tuple[int, int],
    shots: Sequence[int] | None = None,
) -> float:
    """Median frame-to-frame jitter (px) of projected pitch points, relative to the ground truth's own motion.

    For each pair of consecutive frames of the same shot with both estimates present: ground points seen by the
    true camera of the second frame (a grid over the image, back-projected) are projected by both estimated
    cameras and both true ones; the jitter of the pair is the median of ``|Δestimated − Δtrue|``. Returns the
    median over pairs (NaN when there are none).
    """
    w, h = image_wh
    gx, gy = np.meshgrid(np.linspace(0.05, 0.95, 9) * w, np.linspace(0.05, 0.95, 6) * h)
    px = np.column_stack([gx.ravel(), gy.ravel()])
    vals = []
    for i in range(1, len(truth)):
        if shots is not None and shots[i] != shots[i - 1]:
            continue
        ea, eb = estimated[i - 1], estimated[i]
        if ea is None or eb is None:
            continue
        g = truth[i].image_to_pitch(px)
        g = g[np.all(np.isfinite(g), axis=1) & (np.linalg.norm(g - truth[i].position, axis=1) < 150)]
        if len(g) < 3:
            continue
        d_est = eb.pitch_to_image(g) - ea.pitch_to_image(g)
        d_true = truth[i].pitch_to_image(g) - truth[i - 1].pitch_to_image(g)
        e = np.linalg.norm(d_est - d_true, axis=1)
        e = e[np.isfinite(e)]
        if len(e):
            vals.append(float(np.median(e)))
    return float(np.median(vals)) if vals else float("nan")


def cut_precision_recall(
    found: Sequence[int], truth: Sequence[int], tolerance: int = 1
) -> tuple[float, float]:
    """Precision and recall of detected cut positions against true ones (a match within ``tolerance`` frames)."""
    found, truth = sorted(found), sorted(truth)
    used: set[int] = set()
    tp = 0
    for f in found:
        best = next((t for t in truth if abs(t - f) <= tolerance and t not in used), None)
        if best is not None:
            used.add(best)
            tp += 1
    precision = tp / len(found) if found else 1.0
    recall = tp / len(truth) if truth else 1.0
    return precision, recall


# ---------------------------------------------------------------------------------------------- video I/O
@dataclass
class VideoInfo:
    """What OpenCV (and, for an mp4, its index) says about a video before decoding it.

    Attributes:
        frame_count: from the container header (may be wrong or 0).
        complete_frames: for an mp4 with a readable index, the frames (from the start) whose data lies wholly in
            the file: fewer than ``frame_count`` when the file was cut short; None for other containers.
    """

    path: str
    fps: float
    frame_count: int
    width: int
    height: int
    complete_frames: int | None = None


class VideoError(RuntimeError):
    """The video cannot be opened at all."""


def _unopenable_reason(p: Path) -> str:
    """Why OpenCV could not open ``p``: a clearer message for an mp4 cut before its index was written."""
    from pitchcal.mp4 import Mp4Error, read_atoms

    try:
        atoms = read_atoms(p, allow_truncated=True)
    except (OSError, Mp4Error):
        atoms = []
    kinds = [a.kind for a in atoms]
    size = p.stat().st_size
    if atoms and atoms[0].kind == b"ftyp" and b"mdat" in kinds and b"moov" not in kinds:
        cut = " (the file ends inside its media data)" if atoms[-1].end > size else ""
        return (
            f"cannot open video {p}: the mp4 has no index (moov atom){cut}; it was cut short and was not written "
            "fast-start, so no frame can be located. pitchcal writes its mp4s fast-start, which keeps the "
            "complete frames of a cut file decodable"
        )
    return f"cannot open video {p} (not a video, or a codec OpenCV lacks)"


def probe_video(path: str | Path) -> VideoInfo:
    """Open a video and read its header. Raises :class:`VideoError` when OpenCV cannot open it."""
    from pitchcal.mp4 import complete_video_frames

    p = Path(path)
    if not p.is_file():
        raise VideoError(f"no such file: {p}")
    cap = cv2.VideoCapture(str(p))
    try:
        if not cap.isOpened():
            raise VideoError(_unopenable_reason(p))
        info = VideoInfo(
            str(p),
            float(cap.get(cv2.CAP_PROP_FPS) or 0.0),
            int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0),
            int(cap.get(cv2.CAP_PROP_FRAME_WIDTH) or 0),
            int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT) or 0),
        )
    finally:
        cap.release()
    if info.width <= 0 or info.height <= 0:
        raise VideoError(f"video {p} reports no frame size")
    extent = complete_video_frames(p)
    # trust the index only when it lists the frames the decoder announces (a fragmented mp4 keeps its sample
    # tables elsewhere and lists none)
    if extent is not None and extent[1] > 0 and extent[1] == info.frame_count:
        info.complete_frames = extent[0]
    return info


def iter_video(
    path: str | Path, every: int = 1, info: VideoInfo | None = None
) -> Iterator[tuple[int, float, np.ndarray]]:
    """Decode a video: ``(index, timestamp_s, frame BGR (H, W, 3))`` for every ``every``-th frame.

    Decoding stops quietly at the first frame OpenCV cannot read, and, for an mp4 cut short, before the first
    frame whose data is not wholly in the file (the decoder would return it half grey or smeared); the caller
    compares the count with the header to report truncation.
    """
    info = info if info is not None else probe_video(path)
    stop = info.complete_frames
    cap = cv2.VideoCapture(str(path))
    try:
        idx = 0
        while stop is None or idx < stop:
            if idx % every == 0:
                ok, img = cap.read()
            else:
                ok = cap.grab()
                img = None
            if not ok:
                break
            if img is not None:
                ts = idx / info.fps if info.fps > 0 else float(cap.get(cv2.CAP_PROP_POS_MSEC)) / 1000.0
                yield idx, ts, img
            idx += 1
    finally:
        cap.release()


class VideoWriter:
    """An mp4 writer (``mp4v``) that writes to a temp file, makes it fast-start and renames it on :meth:`close`.

    Fast-start (the index before the media data, :func:`pitchcal.mp4.faststart`) keeps a copy that gets cut short
    decodable up to where it ends; the rename makes the output atomic (:mod:`pitchcal._io`); :meth:`abort`
    removes the temp file.
    """

    def __init__(self, path: str | Path, fps: float, size_wh: tuple[int, int]) -> None:
        self.path = Path(path)
        self.tmp = temp_beside(self.path, suffix=".tmp" + self.path.suffix)  # OpenCV picks the container by name
        self.size_wh = size_wh
        self._w = cv2.VideoWriter(str(self.tmp), cv2.VideoWriter.fourcc(*"mp4v"), fps or 25.0, size_wh)
        if not self._w.isOpened():
            self.tmp.unlink(missing_ok=True)
            raise VideoError(f"cannot write video {self.path}")

    def write(self, frame: np.ndarray) -> None:
        if (frame.shape[1], frame.shape[0]) != self.size_wh:
            frame = cv2.resize(frame, self.size_wh, interpolation=cv2.INTER_AREA)
        self._w.write(np.ascontiguousarray(frame))

    def close(self) -> None:
        self._w.release()
        finish_mp4(self.tmp, self.path)

    def abort(self) -> None:
        self._w.release()
        self.tmp.unlink(missing_ok=True)


def finish_mp4(tmp: Path, path: Path) -> None:
    """Make the mp4 ``tmp`` fast-start and rename it to ``path`` (a failed rewrite keeps the file as written)."""
    from pitchcal.mp4 import Mp4Error, faststart

    try:
        faststart(tmp)
    except (Mp4Error, OSError) as e:
        log.warning("%s: not made fast-start (%s)", path, e)
    commit(tmp, path)


# ---------------------------------------------------------------------------------------------- pipeline
Detector = Callable[[list[np.ndarray]], list[FrameResult]]
"""Calibrates a batch of BGR frames; returns one result per frame (index/timestamp are set by the caller)."""


@dataclass
class VideoSummary:
    """What :func:`process_video` did (written as ``summary.json``)."""

    input: str
    frames_decoded: int = 0
    frames_header: int = 0
    frames_processed: int = 0
    frames_resumed: int = 0
    every: int = 1
    fps: float = 0.0
    image_wh: tuple[int, int] = (0, 0)
    truncated: bool = False
    error: str | None = None
    with_camera_per_frame: int = 0
    with_camera: int = 0
    filled: int = 0
    shots: list[dict[str, Any]] = field(default_factory=list)
    reasons: dict[str, int] = field(default_factory=dict)
    seconds: float = 0.0
    frames_per_second: float = 0.0
    smoothed: bool = True
    config: dict[str, Any] = field(default_factory=dict)
    image_check: dict[str, int] | None = None

    def to_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["image_wh"] = list(self.image_wh)
        return d


RAW_NAME = "raw.jsonl"


def _load_raw(path: Path, meta: dict[str, Any]) -> tuple[dict[int, FrameResult], dict[int, list[float]]]:
    """Results and signatures of an interrupted run (only when its meta line matches ours)."""
    results: dict[int, FrameResult] = {}
    sigs: dict[int, list[float]] = {}
    if not path.exists():
        return results, sigs
    lines = path.read_text().splitlines()
    if not lines:
        return results, sigs
    try:
        head = json.loads(lines[0])
    except json.JSONDecodeError:
        return results, sigs
    if head.get("meta") != meta:
        log.warning("%s belongs to another run (%s); starting again", path, head.get("meta"))
        return results, sigs
    for line in lines[1:]:
        try:
            rec = json.loads(line)
            r = FrameResult.from_record(rec)
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            continue  # a line cut by the interruption
        results[r.index] = r
        sigs[r.index] = rec.get("signature")
    return results, sigs


def process_video(
    input_path: str | Path,
    out_dir: str | Path,
    detect: Detector,
    config: VideoConfig = VideoConfig(),
    every: int = 1,
    batch: int = 8,
    overlay: bool = False,
    progress: Callable[[int, int | None], None] | None = None,
    detector: str = "",
    workers: int = 1,
) -> VideoSummary:
    """Calibrate a video frame by frame, stabilise the cameras and write ``cameras.jsonl`` and ``summary.json``.

    Per-frame results are appended to ``out_dir/raw.jsonl`` as batches finish, so an interrupted run resumes
    where it stopped (frames already there are not calibrated again). A video that stops decoding early is
    reported (``truncated``) and everything decoded is kept. With ``overlay``, ``overlay.mp4`` shows the
    stabilised pitch on each processed frame.

    Args:
        input_path: the video. out_dir: output folder. detect: the per-frame calibrator (a batch of BGR frames ->
            results). every: process every N-th frame. batch: frames per detector call. progress: called with
            (frames processed, expected total or None) after each batch. detector: what the per-frame results
            depend on (the weights, the Calibrator's settings, the version: ``pitchcal calibrate``'s run
            signature); a resumed run reuses ``raw.jsonl`` only when it matches, with the input, its size and
            ``every``. workers: batches in flight (:func:`pitchcal.run.ordered_map`): above 1, ``detect`` runs in
            that many threads (it must allow it, as :class:`pitchcal.inference.Calibrator` does) while this
            thread decodes the next frames and writes the results in frame order; the files are the same.

    Returns:
        The summary (also written to ``summary.json``).
    """
    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = VideoSummary(
        input=str(input_path), every=every, smoothed=config.smooth, config=dict(config.__dict__)
    )
    try:
        info = probe_video(input_path)
    except VideoError as e:
        summary.error = str(e)
        atomic_write(out / "summary.json", json.dumps(summary.to_dict(), indent=2))
        raise
    summary.fps, summary.frames_header, summary.image_wh = (
        info.fps,
        info.frame_count,
        (info.width, info.height),
    )
    st = os.stat(input_path)
    meta = {"input": os.path.abspath(input_path), "size": st.st_size, "every": every, "detector": detector}
    raw_path = out / RAW_NAME
    done, sigs = _load_raw(raw_path, meta)
    summary.frames_resumed = len(done)
    if not done:
        atomic_write(raw_path, json.dumps({"meta": meta}) + "\n")
    expected = (info.frame_count + every - 1) // every if info.frame_count > 0 else None
    order: list[int] = []
    timestamps: dict[int, float] = {}
    decoded = 0

    def batches() -> Iterator[list[tuple[int, float, np.ndarray]]]:
        nonlocal decoded
        pending: list[tuple[int, float, np.ndarray]] = []
        for idx, ts, img in iter_video(input_path, every, info):
            decoded = idx + 1
            order.append(idx)
            timestamps[idx] = ts
            if idx in done and sigs.get(idx) is not None:
                continue
            pending.append((idx, ts, img))
            if len(pending) >= batch:
                yield pending
                pending = []
        if pending:
            yield pending

    def run(
        pending: list[tuple[int, float, np.ndarray]],
    ) -> tuple[list[tuple[int, float, np.ndarray]], list[FrameResult]]:
        try:
            res = detect([p[2] for p in pending])
        except Exception as e:  # noqa: BLE001 - one failing batch must not lose the video
            log.exception("detector failed on frames %d..%d", pending[0][0], pending[-1][0])
            res = [
                FrameResult(p[0], None, 0.0, None, f"UNEXPECTED: {type(e).__name__}: {e}") for p in pending
            ]
        if len(res) != len(pending):
            log.error("detector returned %d results for %d frames", len(res), len(pending))
            res = [FrameResult(p[0], None, 0.0, None, "UNEXPECTED: detector result count") for p in pending]
        return pending, res

    from pitchcal.run import ordered_map

    with open(raw_path, "a") as raw:
        for pending, res in ordered_map(run, batches(), workers):
            for (idx, ts, img), r in zip(pending, res, strict=True):
                r = replace(r, index=idx, timestamp=ts)
                done[idx] = r
                sig = frame_signature(img)
                sigs[idx] = [round(float(v), 5) for v in sig]
                raw.write(json.dumps({**r.to_record(), "signature": sigs[idx]}) + "\n")
            raw.flush()
            os.fsync(raw.fileno())
            if progress is not None:
                progress(len(done), expected)
    summary.frames_decoded = decoded
    # ``decoded`` counts frames up to the last one read (with --every, up to the last sampled one)
    seen = decoded
    complete = info.complete_frames
    if complete is not None and complete < info.frame_count:
        summary.truncated = True
        summary.error = (
            f"truncated video: the file holds the data of {complete} of its {info.frame_count} frames; "
            f"decoded {len(order)} processed frames up to frame {max(seen - 1, 0)}, and kept them"
        )
    elif info.frame_count > 0 and seen + every - 1 < info.frame_count:
        summary.truncated = True
        summary.error = (
            f"decoding stopped at frame {seen} of {info.frame_count} (truncated or corrupt video); "
            "the frames decoded before are kept"
        )
    if summary.truncated:
        log.warning("%s: %s", input_path, summary.error)
    results = [done[i] for i in order if i in done]
    sig_arr = np.array([sigs[i] for i in order if i in done], dtype=np.float64) if results else None
    summary.frames_processed = len(results)
    cfg = config
    frames, shots = stabilise(results, sig_arr, (info.width, info.height), cfg) if results else ([], [])
    if cfg.check_images and cfg.smooth and frames:
        decoded_again = ((idx, img) for idx, _, img in iter_video(input_path, every, info))
        frames, checked = check_with_images(frames, results, decoded_again, (info.width, info.height))
        summary.image_check = checked.to_dict()
    atomic_write(out / "cameras.jsonl", "".join(json.dumps(f.to_record()) + "\n" for f in frames))
    summary.with_camera_per_frame = sum(r.camera is not None for r in results)
    summary.with_camera = sum(f.camera is not None for f in frames)  # after the image check
    summary.filled = sum(f.source == "filled" for f in frames)
    summary.shots = [s.to_dict(order) for s in shots]
    reasons: dict[str, int] = {}
    for r in results:
        if r.camera is None:
            key = (r.reason or "unknown").split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
    summary.reasons = reasons
    if overlay and frames:
        write_overlay_video(
            input_path, out / "overlay.mp4", frames, every, info.fps / every if info.fps else 25.0
        )
    summary.seconds = time.perf_counter() - t0
    new = summary.frames_processed - summary.frames_resumed
    summary.frames_per_second = new / summary.seconds if summary.seconds > 0 else 0.0
    atomic_write(out / "summary.json", json.dumps(summary.to_dict(), indent=2))
    return summary


def write_overlay_video(
    input_path: str | Path, out_path: Path, frames: Sequence[StableFrame], every: int, fps: float
) -> None:
    """Re-decode the video and write the processed frames with their stabilised pitch drawn on them."""
    from pitchcal.draw import draw_caption, draw_pitch_overlay

    by_index = {f.index: f for f in frames}
    writer: VideoWriter | None = None
    try:
        for idx, _ts, img in iter_video(input_path, every):
            f = by_index.get(idx)
            if f is None:
                break
            if writer is None:
                writer = VideoWriter(out_path, fps, (img.shape[1], img.shape[0]))
            im = draw_pitch_overlay(img, f.camera) if f.camera is not None else img
            txt = f"frame {idx}  shot {f.shot}  {f.source}" + (
                f"  conf {f.confidence:.2f}" if f.camera else ""
            )
            writer.write(draw_caption(im, txt))
        if writer is not None:
            writer.close()
    except BaseException:
        if writer is not None:
            writer.abort()
        raise


def read_cameras_jsonl(path: str | Path) -> dict[int, tuple[Camera | None, dict[str, Any]]]:
    """``cameras.jsonl`` (of :func:`process_video`) -> frame index -> (camera or None, the record)."""
    out: dict[int, tuple[Camera | None, dict[str, Any]]] = {}
    for n, line in enumerate(Path(path).read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            cam = rec.get("camera")
            out[int(rec["index"])] = (None if cam is None else Camera.from_dict(cam), rec)
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
            log.warning("%s line %d: %s", path, n, e)
    return out
