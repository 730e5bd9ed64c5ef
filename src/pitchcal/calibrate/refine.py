"""Joint non-linear refinement of a camera over keypoints, line points and conic points.

Parameters: one focal length f (fx = fy, principal point fixed at the image centre), the world->camera
rotation (Rodrigues vector), the camera centre C and, optionally, radial distortion k1 (and k2). Residuals:

* per inlier keypoint (crossbar points included), the 2D reprojection error (px);
* per detected line or conic point, its distance (px) to the projected pitch marking of its class: the marking
  is sampled densely in 3D, projected with the distortion, and the point-to-polyline distance is taken;
* weak Gaussian priors on the distortion terms and on the camera's roll (broadcast cameras are levelled:
  the image x axis of the 2,444 SN23 cameras is within 0.3 deg of horizontal in the median, 0.9 deg at p90).

scipy's ``least_squares`` minimises a robust loss of these; the refined camera is kept only when it lowers the
robust cost of the starting camera and passes the sanity limits. Otherwise the caller keeps the start.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from pitchcal.calibrate.camera_params import (
    camera_from_params,
    param_rotations,
    param_scale,
    params_from_camera,
    project_params,
    roll_sines,
)
from pitchcal.calibrate.config import SolverConfig
from pitchcal.calibrate.sanity import camera_problem
from pitchcal.camera import Camera
from pitchcal.geometry.least_squares import FiniteDifferenceProblem
from pitchcal.pitch import SOCCERNET_PITCH, Marking

FloatArray = np.ndarray
_CAP_PX = 200.0  # distance given to a point whose marking is entirely behind the camera
_N_DIST = {"none": 0, "k1": 1, "k1k2": 2}


@lru_cache(maxsize=256)  # every marking x the few sample counts in use
def marking_samples(marking: Marking, n_line: int, n_circle: int) -> FloatArray:
    """(S, 3) world samples along a marking; the full centre circle is closed (first sample repeated)."""
    if marking.is_conic:
        c = SOCCERNET_PITCH.circles[marking]
        span = c.to_angle - c.from_angle
        n = max(8, int(math.ceil(n_circle * span / (2 * math.pi)))) + 1
        pts = c.points(np.linspace(c.from_angle, c.to_angle, n))
    else:
        a, b = SOCCERNET_PITCH.segments[marking]
        pts = a + np.linspace(0.0, 1.0, n_line)[:, None] * (b - a)
    pts.setflags(write=False)
    return pts


@dataclass(frozen=True)
class _Group:
    """Markings of one kind padded to a common sample count, and the observations on them."""

    samples: FloatArray  # (C, S, 3) world samples, padded by repeating the last one
    obs: FloatArray  # (M, 2) observed pixels
    cls: np.ndarray  # (M,) index into samples

    @property
    def all_segments(self) -> np.ndarray:
        """(M, S - 1): every segment index, for each observation (the full search)."""
        return _all_segments(len(self.cls), self.samples.shape[1])


@lru_cache(maxsize=64)
def _all_segments(m: int, s: int) -> np.ndarray:
    seg = np.ascontiguousarray(np.broadcast_to(np.arange(s - 1), (m, s - 1)))
    seg.setflags(write=False)
    return seg


_WINDOW = np.array([-1, 0, 1])


def _build_group(observations: Mapping[Marking, FloatArray], n_line: int, n_circle: int) -> _Group | None:
    blocks, obs, cls = [], [], []
    for marking, pts in observations.items():
        if len(pts) == 0:
            continue
        blocks.append(marking_samples(marking, n_line, n_circle))
        obs.append(pts)
        cls.append(np.full(len(pts), len(blocks) - 1))
    if not blocks:
        return None
    s = max(len(b) for b in blocks)
    padded = np.stack([np.concatenate([b, np.repeat(b[-1:], s - len(b), axis=0)]) for b in blocks])
    return _Group(padded, np.concatenate(obs), np.concatenate(cls))


def _polyline_distances(
    proj: FloatArray, group: _Group, window: np.ndarray | None = None
) -> tuple[FloatArray, np.ndarray]:
    """Distance of each observation to its class's projected polyline.

    Args:
        proj: (B, C*S, 2) projected samples of the group.
        window: (M,) segment index per observation: only that segment and its two neighbours are searched
            (the Jacobian's perturbed evaluations; the nearest segment does not change for tiny steps).

    Returns:
        ``(d (B, M), nearest (M,) segment index of the first batch row)``.

    The refinement evaluates this tens of times per solve on a few hundred points, so it is written for few
    numpy calls (the two-component dot products spelled out: the same arithmetic as summing over the last axis).
    """
    s_ = group.samples.shape[1]
    if window is None:
        seg = group.all_segments
    else:
        seg = np.minimum(np.maximum(window[:, None] + _WINDOW, 0), s_ - 2)
    start = group.cls[:, None] * s_ + seg  # flat index of each segment's first sample
    u, v = np.ascontiguousarray(proj[..., 0]), np.ascontiguousarray(proj[..., 1])
    ax, ay = np.take(u, start, axis=1), np.take(v, start, axis=1)  # (B, M, segments); take beats fancy indexing
    abx, aby = np.take(u, start + 1, axis=1) - ax, np.take(v, start + 1, axis=1) - ay
    px, py = group.obs[None, :, None, 0], group.obs[None, :, None, 1]
    denom = np.maximum(abx * abx + aby * aby, 1e-12)
    t = np.minimum(np.maximum(((px - ax) * abx + (py - ay) * aby) / denom, 0.0), 1.0)
    dx = px - (ax + t * abx)
    dy = py - (ay + t * aby)
    d = np.sqrt(dx * dx + dy * dy)
    np.copyto(d, np.inf, where=np.isnan(d))  # a segment with a sample behind the camera is never the nearest
    k = np.argmin(d[0], axis=1)
    nearest = seg[np.arange(len(k)), k]
    dmin = d.min(axis=2)
    np.copyto(dmin, _CAP_PX, where=np.isinf(dmin))
    return dmin, nearest


@dataclass
class _Problem:
    world: FloatArray  # (N, 3) keypoints
    pixels: FloatArray  # (N, 2)
    groups: list[_Group]
    pp: FloatArray
    n_dist: int
    line_weight: float
    prior_sigma: float
    keypoint_weight: float = 1.0
    roll_sigma: float = 0.0
    point_weights: FloatArray | None = None  # (N,) per-keypoint weights (detector confidence), None = 1

    def __post_init__(self) -> None:
        self._pts = np.concatenate([self.world] + [g.samples.reshape(-1, 3) for g in self.groups])
        w = np.ones(len(self.world)) if self.point_weights is None else np.asarray(self.point_weights, float)
        self._kp_w = self.keypoint_weight * np.repeat(w, 2)
        self._fd = FiniteDifferenceProblem(self.residuals_batch, _refine_steps, uses_context=True)

    def residuals_batch(
        self, xb: FloatArray, windows: list[np.ndarray] | None = None
    ) -> tuple[FloatArray, list[np.ndarray]]:
        """(B, D) parameters -> (B, R) residuals (one vectorised projection of every point) and, per marking
        group, the nearest segment of each observation under ``xb[0]``."""
        rot = param_rotations(xb)
        proj = project_params(xb, self.n_dist, self.pp, self._pts, rot)
        n = len(self.world)
        kp = proj[:, :n] - self.pixels
        np.copyto(kp, _CAP_PX, where=np.isnan(kp))
        if not np.isfinite(kp).all():  # an overflowed pixel: as np.nan_to_num
            kp = np.nan_to_num(kp)
        parts = [self._kp_w * kp.reshape(len(xb), -1)]
        nearest = []
        off = n
        for i, g in enumerate(self.groups):
            size = g.samples.shape[0] * g.samples.shape[1]
            d, near = _polyline_distances(
                proj[:, off : off + size], g, None if windows is None else windows[i]
            )
            parts.append(self.line_weight * d)
            nearest.append(near)
            off += size
        if self.n_dist:
            parts.append(xb[:, 7 : 7 + self.n_dist] / self.prior_sigma)
        if self.roll_sigma > 0:
            parts.append(roll_sines(xb, rot) / self.roll_sigma)
        return np.concatenate(parts, axis=1), nearest

    def residuals(self, x: FloatArray) -> FloatArray:
        return self._fd.fun(x)

    def jacobian(self, x: FloatArray) -> FloatArray:
        """Forward-difference Jacobian, all perturbations in one batched evaluation whose distance residuals
        only search the segments next to the nearest one at ``x`` (the context of
        :class:`~pitchcal.geometry.least_squares.FiniteDifferenceProblem`); the residuals at ``x`` are reused
        from the :meth:`residuals` call ``least_squares`` has just made there."""
        return self._fd.jac(x)

    def keypoint_errors(self, x: FloatArray) -> FloatArray:
        err = np.linalg.norm(project_params(x[None], self.n_dist, self.pp, self.world)[0] - self.pixels, axis=1)
        return np.nan_to_num(err, nan=np.inf)


def _refine_steps(x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Forward steps of the refinement's Jacobian (also its divisors): 1e-6 relative (at least 1e-6), 1e-7 rad for
    the rotation vector."""
    steps = 1e-6 * np.maximum(1.0, np.abs(x))
    steps[1:4] = 1e-7
    return steps, steps


def robust_cost(residuals: FloatArray, loss: str, scale: float) -> float:
    """``0.5 Σ scale² ρ(r²/scale²)`` with scipy's loss functions (the quantity ``least_squares`` minimises)."""
    z = (residuals / scale) ** 2
    if loss == "linear":
        rho = z
    elif loss == "soft_l1":
        rho = 2.0 * (np.sqrt(1.0 + z) - 1.0)
    elif loss == "huber":
        rho = np.where(z <= 1.0, z, 2.0 * np.sqrt(z) - 1.0)
    elif loss == "cauchy":
        rho = np.log1p(z)
    elif loss == "arctan":
        rho = np.arctan(z)
    else:
        raise ValueError(f"unknown loss {loss!r}")
    return float(0.5 * scale**2 * np.sum(rho))


@dataclass(frozen=True)
class RefineOutcome:
    """Result of :func:`refine_camera`.

    Attributes:
        camera: the refined camera, or the start when not accepted. accepted: whether the refinement was kept.
        cost_before, cost_after: robust costs (same residuals). nfev: residual evaluations.
        keypoint_inliers: (N,) bool over the given keypoints, within ``refine_inlier_px`` of ``camera``.
        n_marking_points: line/conic observations used.
    """

    camera: Camera
    accepted: bool
    cost_before: float
    cost_after: float
    nfev: int
    keypoint_inliers: np.ndarray
    n_marking_points: int


def _confidence_weights(confidence: FloatArray | None, keep: np.ndarray, power: float) -> FloatArray | None:
    if confidence is None or power == 0:
        return None
    c = np.clip(np.nan_to_num(np.asarray(confidence, dtype=np.float64)[keep], nan=0.0), 1e-3, 1.0)
    return c**power


def _gated_marking_groups(
    markings: Mapping[Marking, FloatArray], pp: FloatArray, n_dist: int, x0: FloatArray, config: SolverConfig
) -> list[_Group]:
    """The straight and the conic observations as two groups, each without the points farther from their
    marking under the start camera ``x0`` than ``max(refine_gate_px, 2 x the group's median distance)``."""
    n_line = config.refine_line_samples if n_dist else 2
    straight = {m: p for m, p in markings.items() if not m.is_conic and len(p)}
    conic = {m: p for m, p in markings.items() if m.is_conic and len(p)}
    groups = [g for g in (_build_group(straight, n_line, 0), _build_group(conic, 0, config.refine_circle_samples))
              if g is not None]  # fmt: skip
    gated: list[_Group] = []
    for g in groups:
        d = _polyline_distances(project_params(x0[None], n_dist, pp, g.samples.reshape(-1, 3)), g)[0][0]
        gate = max(config.refine_gate_px, 2.0 * float(np.median(d)))
        keep = d < gate
        if keep.any():
            gated.append(_Group(g.samples, g.obs[keep], g.cls[keep]))
    return gated


def refine_camera(
    camera: Camera,
    world: FloatArray,
    pixels: FloatArray,
    markings: Mapping[Marking, FloatArray],
    image_wh: tuple[int, int],
    config: SolverConfig,
    confidence: FloatArray | None = None,
) -> RefineOutcome:
    """Jointly refine f, R, C (and k1/k2 per ``config.distortion``) of ``camera``.

    Args:
        camera: the start (principal point at the image centre is enforced).
        world: (N, 3) keypoint world coordinates. pixels: (N, 2) their pixels.
        markings: class -> (M, 2) pixels of detected line/conic points (may be empty).
        image_wh: (W, H).
        confidence: (N,) detector confidences in [0, 1]; each keypoint's residual is weighted by
            ``confidence ** config.refine_confidence_power`` (a detector's low peaks are its noisy ones);
            None = all 1 (annotations).

    Returns:
        A :class:`RefineOutcome`; ``accepted`` False means ``camera`` is returned unchanged.
    """
    from scipy.optimize import least_squares  # imported here: `import pitchcal` stays light
    n_dist = _N_DIST[config.distortion]
    n_marking_given = sum(len(p) for p in markings.values())
    if n_marking_given == 0 and len(world) < config.distortion_min_keypoints:
        n_dist = 0  # too few observations to tell distortion from noise
    pp = np.array([image_wh[0] / 2, image_wh[1] / 2])
    start = Camera(
        fx=camera.fx,
        fy=camera.fx,
        cx=pp[0],
        cy=pp[1],
        rotation=camera.rotation,
        position=camera.position,
        distortion=camera.distortion,
    )
    x0 = params_from_camera(start, n_dist)
    full = _Problem(world, pixels, [], pp, n_dist, config.refine_line_weight, config.distortion_prior_sigma)
    kp_err = full.keypoint_errors(x0)
    finite_err = kp_err[np.isfinite(kp_err)]
    kp_gate = max(config.refine_inlier_px, 2.0 * float(np.median(finite_err)) if len(finite_err) else 0.0)
    kp_in = kp_err < kp_gate
    gated = _gated_marking_groups(markings, pp, n_dist, x0, config)
    n_mark = sum(len(g.obs) for g in gated)
    problem = _Problem(
        world[kp_in],
        pixels[kp_in],
        gated,
        pp,
        n_dist,
        config.refine_line_weight,
        config.distortion_prior_sigma,
        config.refine_keypoint_weight if gated else 1.0,
        math.sin(math.radians(config.roll_prior_deg)),
        _confidence_weights(confidence, kp_in, config.refine_confidence_power),
    )
    n_obs = int(kp_in.sum()) * 2 + n_mark
    scale = config.refine_loss_scale_lines_px if gated else config.refine_loss_scale_px
    cost0 = robust_cost(problem.residuals(x0), config.refine_loss, scale)
    if n_obs < max(config.min_points_for_refinement, 7 + n_dist):
        return RefineOutcome(start, False, cost0, cost0, 0, kp_err < config.refine_inlier_px, n_mark)
    sol = least_squares(
        problem.residuals, x0, jac=problem.jacobian, ftol=config.refine_ftol, xtol=1e-7, loss=config.refine_loss,
        f_scale=scale, x_scale=param_scale(x0, n_dist), max_nfev=config.refine_max_nfev, method="trf",
    )  # fmt: skip
    bounded = bool(np.all(np.abs(sol.x[7:]) <= config.max_abs_distortion))
    cost1 = robust_cost(problem.residuals(sol.x), config.refine_loss, scale)
    refined = camera_from_params(sol.x, n_dist, pp)
    accepted = bool(
        bounded and np.isfinite(cost1) and cost1 < cost0 and camera_problem(refined, config) is None
    )
    out = refined if accepted else start
    x_out = sol.x if accepted else x0
    inl = full.keypoint_errors(x_out) < config.refine_inlier_px
    return RefineOutcome(out, accepted, cost0, cost1, int(sol.nfev), inl, n_mark)


def marking_distances(
    camera: Camera, markings: Mapping[Marking, FloatArray], config: SolverConfig
) -> FloatArray:
    """Distance (px) of every line/conic observation to the camera's projection of its marking.

    Args:
        markings: class -> (N, 2) pixels.

    Returns:
        (sum N,) float64, in the order of ``markings`` (``_CAP_PX`` where the marking is behind the camera).
    """
    given = [(m, p) for m, p in markings.items() if len(p)]
    if not given:
        return np.zeros(0)
    n_line = max(config.refine_line_samples, 2)
    # the straight markings share a sample count: one projection and one search for all of them (the same
    # numbers as one marking at a time); an arc is its own group (padding would add zero-length segments)
    batches = [[(m, p) for m, p in given if not m.is_conic]] + [[(m, p)] for m, p in given if m.is_conic]
    dist: dict[Marking, FloatArray] = {}
    for batch in batches:
        group = _build_group(dict(batch), n_line, config.refine_circle_samples)
        if group is None:
            continue
        uv, _ = camera.project(group.samples.reshape(-1, 3))
        d = _polyline_distances(uv[None], group)[0][0]
        for k, (m, _) in enumerate(batch):
            dist[m] = d[group.cls == k]
    return np.concatenate([dist[m] for m, _ in given])
