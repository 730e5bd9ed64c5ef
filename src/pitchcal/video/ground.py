"""Stabilising what the image shows: the projected pitch, smoothed over a shot, then one camera per frame fitted to it.

Why not smooth the cameras' parameters? On real broadcast footage the per-frame cameras of one shot trade
position, zoom and lens distortion against each other (a narrow field of view hardly tells them apart): within
one 5-second main-camera shot their centres jump by up to 19 m, focal lengths range over 25 % and k1 from -0.03
to 0.71, while their images of the pitch are steady to a pixel. A smoother of those parameters (or one fixed
centre and lens per shot, as the synthetic tripod sequences suggest) then draws a pitch that none of the frames
sees, and the image check rightly prefers the frame's own camera. The observable quantity is the image of the
ground: so this step

1. projects a fixed grid of pitch points (every ``ground_step_m``, z = 0) with every frame's own camera,
2. smooths each point's image track over time with a robust local-quadratic smoother (tricube kernel over
   ``±window`` frames, bisquare weights per frame from its distance to the smoothed pitch; a frame further than
   ``outlier_px`` is an outlier and gets the smoothed pitch of its neighbours instead), and
3. fits one camera per frame to the smoothed points (rotation, focal, centre and k1), started from and held
   near the previous frame's fitted camera, so that the parameters the image cannot tell apart stay where
   they were instead of jumping.

Frames without support (no measured neighbour within the window) and frames before the shot's first or after its
last inlier keep what the parameter smoother gave them (its damped extrapolation follows a pan there).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from pitchcal.camera import Camera
from pitchcal.geometry.least_squares import fd_problem
from pitchcal.geometry.projection import project_points
from pitchcal.geometry.rotations import rotations_about
from pitchcal.video.config import VideoConfig
from pitchcal.video.records import FloatArray, FrameCalibration, StableFrame

__all__ = ["GroundOutcome", "alignment_weights", "ground_grid", "ground_window", "smooth_points", "stabilise_ground"]


def ground_grid(step_m: float = 4.0, margin_m: float = 4.0) -> FloatArray:
    """(P, 3) pitch points every ``step_m`` over the pitch and ``margin_m`` around it, z = 0."""
    xs = np.arange(-52.5 - margin_m, 52.5 + margin_m + 1e-9, step_m)
    ys = np.arange(-34.0 - margin_m, 34.0 + margin_m + 1e-9, step_m)
    x, y = np.meshgrid(xs, ys)
    return np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])


def smooth_points(
    uv: FloatArray, w: FloatArray, window: int | FloatArray, degree: int = 2
) -> tuple[FloatArray, FloatArray]:
    """Local-quadratic weighted regression of every point's image track (tricube kernel over ``±window`` frames).

    Args:
        uv: (T, P, 2) image positions, NaN where the point is not observed. w: (T,) frame weights.
        window: the kernel's half-width in frames, one for all or (T,) one per frame smoothed (narrower where
            the camera moves faster than the kernel can follow: :mod:`pitchcal.video.narrow`).

    Returns:
        ((T, P, 2) smoothed positions, NaN without support; (T, P) support: the kernel weight sum). A point is
        fitted with a quadratic where it has two observations on each side of the frame, a line where it has
        two in all, else its one value.
    """
    t_n, p_n = uv.shape[:2]
    valid = np.isfinite(uv).all(axis=2)
    m = np.where(valid, w[:, None], 0.0)
    y = np.where(valid[..., None], uv, 0.0)
    win = np.broadcast_to(np.asarray(window, dtype=np.float64), (t_n,))
    s, b, n_left, n_right = _kernel_moments(m, y, win)
    out = np.full((t_n, p_n, 2), np.nan)
    sup = s[0]
    const = sup > 0
    out[const] = b[0][const] / sup[const][:, None]
    # linear: [[s0, s1], [s1, s2]] c = [b0, b1]
    det1 = s[0] * s[2] - s[1] ** 2
    lin = (n_left + n_right >= 2) & (det1 > 1e-9 * np.maximum(s[0], 1e-12) ** 2)
    out[lin] = ((s[2][..., None] * b[0] - s[1][..., None] * b[1]) / np.where(det1, det1, 1)[..., None])[lin]
    quad = (n_left >= 2) & (n_right >= 2) & (degree >= 2)
    if quad.any():
        # [[s0, s1, s2], [s1, s2, s3], [s2, s3, s4]] c = [b0, b1, b2]; only c0 (the value at the frame) is wanted:
        # the first row of the symmetric matrix's adjugate over its determinant, for all points at once
        a0, a1, a2 = s[2] * s[4] - s[3] ** 2, s[2] * s[3] - s[1] * s[4], s[1] * s[3] - s[2] ** 2
        det = s[0] * a0 + s[1] * a1 + s[2] * a2
        ok = quad & (np.abs(det) > 1e-12 * np.maximum(s[0], 1e-12) ** 3)
        c0 = (a0[..., None] * b[0] + a1[..., None] * b[1] + a2[..., None] * b[2]) / np.where(ok, det, 1.0)[..., None]
        good = ok & np.isfinite(c0).all(-1)
        out[good] = c0[good]
    return out, sup


def _kernel_moments(
    m: FloatArray, y: FloatArray, win: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The weighted moments of :func:`smooth_points`' local regressions: (5, T, P) ``s_j = Σ_o k m u^j``, (3, T, P, 2)
    ``b_j = Σ_o k m u^j y`` (u = o / (window + 1), k the tricube weight of the offset o, m and y at frame t + o),
    and (T, P) the observations before and after each frame that have weight.

    Each moment is one ``einsum`` over a sliding window of the frames (a view, no copy). With the closed-form
    quadratic of :func:`smooth_points` this made the smoother 2-5x faster on a shot of 817 frames than summing offset
    by offset and solving each point's 3x3 system, with the same values to 5e-10 px."""
    from numpy.lib.stride_tricks import sliding_window_view

    t_n, p_n = m.shape
    reach = int(win.max()) if t_n else 0
    o = np.arange(-reach, reach + 1, dtype=np.float64)
    hw = (win + 1.0)[:, None]
    t = np.arange(t_n)[:, None]
    inside = (t + o >= 0) & (t + o < t_n) & (np.abs(o) <= win[:, None])  # (T, R): frame t + o is in the kernel
    k = np.where(inside, (1 - np.abs(o / hw) ** 3) ** 3, 0.0)
    coef = k[..., None] * (o / hw)[..., None] ** np.arange(5)  # (T, R, 5): k u^j
    pad = ((reach, reach),)
    m_win = sliding_window_view(np.pad(m, pad + ((0, 0),)), 2 * reach + 1, axis=0)  # (T, P, R)
    my_win = sliding_window_view(np.pad(m[..., None] * y, pad + ((0, 0), (0, 0))), 2 * reach + 1, axis=0)
    s = np.einsum("tpr,trj->jtp", m_win, coef)
    b = np.einsum("tpcr,trj->jtpc", my_win, coef[:, :, :3])
    n_left = np.zeros((t_n, p_n))
    n_right = np.zeros((t_n, p_n))
    for r, off in enumerate(o.astype(int)):
        if off != 0:
            (n_left if off < 0 else n_right)[:] += (k[:, r, None] * m_win[:, :, r]) > 0
    return s, b, n_left, n_right


def alignment_weights(results: Sequence[FrameCalibration], window: int, scale: float) -> FloatArray:
    """(T,) weights in (0, 1] from each frame's share on the marking pixels against the best share within
    ``±window`` frames: ``exp(-((best - own) / scale)^2)`` (1 where a frame has no share).

    Why: on real footage the per-frame solutions of one shot often alternate between two lens / zoom modes
    (k1 -0.03 and 0.12 on a high camera behind the goal, frame after frame) whose pitch images differ by a few
    pixels. A smoother that averages them draws a pitch between the two that fits neither; weighting by the
    image's own verdict lets the better-fitting mode carry the track.
    """
    a = np.array([np.nan if r.on_marking is None or r.camera is None else float(r.on_marking) for r in results])
    out = np.ones(len(a))
    if scale <= 0 or not np.isfinite(a).any():
        return out
    for i in range(len(a)):
        if not np.isfinite(a[i]):
            continue
        near = a[max(0, i - window) : i + window + 1]
        best = float(np.nanmax(near))
        out[i] = math.exp(-(((best - a[i]) / scale) ** 2))
    return out


@dataclass
class GroundOutcome:
    """What the ground step did in one shot: frames whose camera it fitted, outliers, the median fit residual."""

    fitted: int = 0
    outliers: int = 0
    residual_px: float = float("nan")
    note: str = ""


def _in_box(uv: FloatArray, wh: tuple[int, int], margin: float) -> np.ndarray:
    w, h = wh
    return (
        np.isfinite(uv).all(-1) & (uv[..., 0] >= -margin * w) & (uv[..., 0] <= (1 + margin) * w)
        & (uv[..., 1] >= -margin * h) & (uv[..., 1] <= (1 + margin) * h)
    )  # fmt: skip


def ground_window(config: VideoConfig, narrow: np.ndarray | None = None) -> int | FloatArray:
    """The ground smoother's half-width (``ground_window``, or ``window`` when 0); with ``narrow`` (T,) bool, per
    frame: ``narrow_window`` (where narrower) at the frames it marks, where the image check would put the per-frame
    camera back (:mod:`pitchcal.video.narrow`)."""
    base = config.ground_window or config.window
    if narrow is None or not narrow.any():
        return base
    return np.where(narrow, float(min(config.narrow_window, base)), float(base))


def _robust_track(
    uv: FloatArray,
    conf: FloatArray,
    obs: np.ndarray,
    image_wh: tuple[int, int],
    config: VideoConfig,
    narrow: np.ndarray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray, np.ndarray]:
    """Three rounds of bisquare reweighting of the frames against the smoothed pitch (the smoother's half-width
    ``narrow_window`` at the ``narrow`` frames, :func:`ground_window`).

    Returns:
        (smoothed (T, P, 2), support (T, P), final weights (T,), outlier frames (T,) bool).
    """
    scale = image_wh[0] / 960.0
    win = ground_window(config, narrow)
    w = np.where(obs, conf, 0.0)
    resid = np.full(len(uv), np.inf)
    for _ in range(3):
        sm, sup = smooth_points(uv, w, win, config.ground_degree)
        d = np.linalg.norm(uv - sm, axis=2)
        inside = _in_box(uv, image_wh, 0.0) & np.isfinite(d)
        resid = np.array([float(np.median(d[i][inside[i]])) if inside[i].any() else np.inf for i in range(len(uv))])
        resid[~obs] = np.inf
        fin = np.isfinite(resid)
        if not fin.any():
            break
        s = max(6.0 * float(np.median(resid[fin])), 3.0 * scale)
        w = np.where(fin, conf * np.clip(1 - (resid / s) ** 2, 0, None) ** 2, 0.0)
        w[resid > config.outlier_px * scale] = 0.0
        if not (w > 0).any():
            w = np.where(obs, conf, 0.0)
            break
    sm, sup = smooth_points(uv, w, win, config.ground_degree)
    return sm, sup, w, obs & (w <= 0)


_PRIOR = np.array([3e2, 3e2, 3e2, 30.0, 0.3, 0.3, 0.3, 30.0])
"""Pixels of residual per unit of the fitted parameters' change from the previous frame (rotation vector rad,
log-focal, centre m, k1): weak, so that only what the image cannot tell (centre against zoom against k1) is
held where it was."""


_FIT_POINTS = 64
"""Smoothed grid points a frame's camera is fitted to at most."""


def _camera_at(base: Camera, x: FloatArray) -> Camera:
    rot = rotations_about(x[:3]) @ base.rotation
    g = math.exp(float(x[3]))
    dist = np.array(base.distortion)
    dist[0] += x[7]
    return replace(base, fx=base.fx * g, fy=base.fy * g, rotation=rot, position=base.position + x[4:7],
                   distortion=dist)  # fmt: skip


def _project_at(base: Camera, xs: FloatArray, world: FloatArray) -> FloatArray:
    """(B, 8) parameter steps of :func:`_camera_at` -> (B, P, 2) pixels of ``world``: B cameras in one projection."""
    rot = rotations_about(xs[:, :3]) @ base.rotation
    g = np.exp(xs[:, 3])
    nz = np.flatnonzero(base.distortion)
    dist = np.repeat(base.distortion[None, : max(1, int(nz[-1]) + 1 if len(nz) else 1)], len(xs), axis=0)
    dist[:, 0] += xs[:, 7]
    uv, _ = project_points(world, rot, base.position + xs[:, 4:7], np.column_stack([base.fx * g, base.fy * g]),
                           np.array([base.cx, base.cy]), dist)  # fmt: skip
    return uv


def fit_camera(start: Camera, world: FloatArray, target: FloatArray, prior_scale: float = 1.0) -> tuple[Camera, float]:
    """The camera near ``start`` whose projection of ``world`` best matches ``target`` -> (camera, median px).

    The Jacobian is SciPy's forward differences with its own steps, its 8 shifted cameras projected in one batched
    call (:func:`pitchcal.geometry.least_squares.fd_problem`: 2.4x faster than SciPy's ``'2-point'``)."""
    from scipy.optimize import least_squares  # imported here: `import pitchcal` stays light

    prior = prior_scale * _PRIOR

    def residuals(xs: FloatArray) -> FloatArray:
        r = np.nan_to_num(_project_at(start, xs, world) - target, nan=1e3).reshape(len(xs), -1)
        return np.concatenate([r, prior * xs], axis=1)

    fun, jac = fd_problem(residuals)
    sol = least_squares(fun, np.zeros(8), jac=jac, method="lm", max_nfev=200, x_scale=1.0 / _PRIOR)
    cam = _camera_at(start, sol.x)
    err = np.linalg.norm(cam.pitch_to_image(world) - target, axis=1)
    return cam, float(np.median(err)) if len(err) else float("inf")


def stabilise_ground(
    results: Sequence[FrameCalibration],
    frames: list[StableFrame],
    image_wh: tuple[int, int],
    config: VideoConfig,
    narrow: np.ndarray | None = None,
) -> tuple[list[StableFrame], GroundOutcome]:
    """Replace one shot's stabilised cameras by cameras fitted to its smoothed pitch image (module docstring).

    Args:
        results: the shot's per-frame results. frames: what the parameter smoother made of them (same order);
            frames the ground step cannot reach keep these. narrow: (T,) bool, the frames smoothed with
            ``narrow_window`` (:mod:`pitchcal.video.narrow`; default none).

    Returns:
        (the frames, what the step did).
    """
    n = len(results)
    obs = np.array([r.camera is not None for r in results])
    outcome = GroundOutcome()
    if obs.sum() < 3:
        outcome.note = "fewer than 3 cameras: not smoothed"
        return frames, outcome
    grid = ground_grid(config.ground_step_m)
    uv = np.full((n, len(grid), 2), np.nan)
    for i, r in enumerate(results):
        if r.camera is not None:
            p = r.camera.pitch_to_image(grid)
            uv[i] = np.where(_in_box(p, image_wh, 0.5)[:, None], p, np.nan)
    conf = np.array([max(r.confidence, 0.05) if r.camera is not None else 0.0 for r in results])
    conf = conf * alignment_weights(results, config.window, config.ground_alignment_scale)
    sm, sup, w, outlier = _robust_track(uv, conf, obs, image_wh, config, narrow)
    outcome.outliers = int(outlier.sum())
    out = list(frames)
    prev: Camera | None = None
    resids = []
    scale = image_wh[0] / 960.0
    inl = np.flatnonzero(obs & ~outlier)
    first, last = (int(inl[0]), int(inl[-1])) if len(inl) else (n, -1)
    for i in range(n):
        use = _in_box(sm[i], image_wh, 0.1) & (sup[i] > 0)
        if use.sum() < 6 or not first <= i <= last:  # beyond the shot's ends: the parameter extrapolation
            prev = out[i].camera if out[i].camera is not None else prev
            continue
        if results[i].camera is None and out[i].camera is None:  # left without a camera by the step before
            continue
        own = results[i].camera if obs[i] and not outlier[i] else None
        starts = [c for c in (prev, own, out[i].camera) if c is not None]
        if not starts:
            continue
        pick = np.flatnonzero(use)
        if len(pick) > _FIT_POINTS:  # evenly thinned: the fit's cost, not its answer (a smooth field)
            pick = pick[np.linspace(0, len(pick) - 1, _FIT_POINTS).astype(int)]
        best: tuple[Camera, float] | None = None
        for k, st in enumerate(starts):
            cam, err = fit_camera(st, grid[pick], sm[i][pick])
            if best is None or err < best[1]:
                best = (cam, err)
            if k == 0 and err < 0.5 * scale:
                break
        assert best is not None
        cam, err = best
        resids.append(err)
        prev = cam
        outcome.fitted += 1
        r = results[i]
        alt = out[i]
        if own is not None:
            out[i] = replace(out[i], camera=cam, confidence=r.confidence, source="measured", reason=None, alternative=alt)
        elif r.camera is not None:  # an outlier: the neighbours' pitch instead
            out[i] = replace(out[i], camera=cam, confidence=config.filled_confidence * r.confidence,
                             source="filled", reason="outlier", alternative=alt)  # fmt: skip
        else:
            c = out[i].confidence if out[i].source == "filled" else config.filled_confidence * float(np.max(conf))
            out[i] = replace(out[i], camera=cam, confidence=c, source="filled", reason=r.reason, alternative=alt)
    outcome.residual_px = float(np.median(resids)) if resids else float("nan")
    return out, outcome
