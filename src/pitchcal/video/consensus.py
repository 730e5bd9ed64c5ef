"""The largest set of a shot's cameras that fit one tripod centre (a RANSAC over candidate centres)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pitchcal.camera import Camera
from pitchcal.geometry.rotations import nearest_rotation
from pitchcal.video.bundle import shot_observations
from pitchcal.video.config import VideoConfig
from pitchcal.video.records import FloatArray, FrameCalibration

__all__ = ["consensus_frames"]


def consensus_frames(
    results: Sequence[FrameCalibration], image_wh: tuple[int, int], config: VideoConfig = VideoConfig()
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
    obs = [shot_observations(results[i], c, image_wh, config) for i, c in zip(meas, cams, strict=True)]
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
        r = nearest_rotation(m)  # world -> camera rotations (Wahba)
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
