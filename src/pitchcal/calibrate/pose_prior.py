"""The last rescue: a camera for a frame whose keypoints alone cannot determine one, from where real broadcast
cameras stand.

Three points in general position fix a rotation and a focal length once the camera position is known (four are
required, so that one checks the others), and broadcast cameras stand in few places (the main camera high on the
halfway line, the others near the 16 m lines and behind the goals). So when every other start fails (too few
points, a degenerate ground set, or outliers that make every candidate implausible), the rescue scores every camera
position of the shipped real pose table (:mod:`pitchcal.poses`, mirrored x -> -x too) without any rotation: the
angle between the rays to two points is the same seen from the world and from the camera, which fixes the focal
length of each position (a grid). The best positions get their closed-form rotation (Kabsch, alternating with the
closed-form focal length and dropping the points they do not explain), a truncated reprojection cost plus a roll
prior; the best few are refined on their points with the position held near its table value by a Gaussian prior,
and the lowest total cost wins. The result is a plausible camera, not a measured one: with four or five points its
accuracy away from them is what the prior makes it, which the result's confidence (few points) says.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from pitchcal.calibrate._points import PointSet
from pitchcal.calibrate.camera_params import camera_from_params, param_rotations, project_params, roll_sines
from pitchcal.calibrate.config import SolverConfig
from pitchcal.calibrate.planar import Fit, mean_error
from pitchcal.calibrate.result import FailReason
from pitchcal.calibrate.sanity import camera_problem
from pitchcal.camera import Camera
from pitchcal.geometry.least_squares import fd_problem
from pitchcal.geometry.rotations import nearest_rotation, rotation_vectors
from pitchcal.pitch import Plane
from pitchcal.poses import load_pose_table, reference_scale

FloatArray = np.ndarray
IntArray = np.ndarray

_FOCAL_GRID = np.geomspace(400.0, 12000.0, 32)
"""Focal lengths tried per position, in pixels at the pose table's 960 px width (scaled with the image)."""
_GRID_ROLL_SIGMA_DEG = 1.0
"""Roll prior of the grid stage (looser than the refinement's: the grid rotation is not yet the optimum)."""
_CANDIDATES = 3
"""Grid winners refined; they are taken from distinct positions (> 5 m apart)."""
_ANGLE_POINTS = 10
"""At most this many points (the most confident) score the positions by their pairwise angles."""

__all__ = ["fit_camera_pose_prior", "prior_positions"]


@lru_cache(maxsize=1)
def prior_positions() -> FloatArray:
    """(M, 3) camera positions of the real pose table and their mirror images (x -> -x), deduplicated to a 2 m grid.

    Near duplicates carry no extra information for the search; the table's density is not used as a
    weight (the reprojection error decides between positions that both explain the points)."""
    table = load_pose_table()
    pos = table[:, 3:6]
    both = np.concatenate([pos, pos * np.array([-1.0, 1.0, 1.0])])
    _, first = np.unique(np.round(both / 2.0), axis=0, return_index=True)
    out = both[np.sort(first)]
    out.setflags(write=False)
    return out


def _kabsch(world_dirs: FloatArray, image_dirs: FloatArray, weights: FloatArray) -> FloatArray:
    """Rotations R (world -> camera) with ``image_dirs ≈ R world_dirs``, batched.

    Args:
        world_dirs: (P, N, 3) unit rays from each candidate position to the points.
        image_dirs: (P, N, 3) unit camera rays of the pixels (each candidate's focal length).
        weights: (P, N) per-candidate, per-point weights.

    Returns:
        (P, 3, 3).
    """
    return nearest_rotation(np.einsum("pn,pni,pnj->pij", weights, image_dirs, world_dirs))


def _image_rays(pixels: FloatArray, pp: FloatArray, focals: FloatArray) -> FloatArray:
    """(F,) focal lengths -> (F, N, 3) unit camera rays of the pixels."""
    xy = (pixels - pp)[None] / focals[:, None, None]
    rays = np.concatenate([xy, np.ones(xy.shape[:2] + (1,))], axis=2)
    return rays / np.linalg.norm(rays, axis=2, keepdims=True)


def _pair_angles(dirs: FloatArray, i: IntArray, j: IntArray) -> FloatArray:
    """(B, N, 3) unit rays -> (B, Q) the angle between rays ``i[q]`` and ``j[q]``. The dot products are summed
    coordinate by coordinate, in the order ``np.sum(axis=-1)`` adds them (the same bits), without the (B, Q, 3)
    fancy-indexed copies: 5 ms -> 1 ms for the 1225 table positions."""
    x, y, z = dirs[..., 0], dirs[..., 1], dirs[..., 2]
    dot = x[:, i] * x[:, j]
    dot += y[:, i] * y[:, j]
    dot += z[:, i] * z[:, j]
    return np.arccos(np.clip(dot, -1.0, 1.0))


def _grid_search(
    world: FloatArray, pixels: FloatArray, weights: FloatArray, image_wh: tuple[int, int], config: SolverConfig
) -> list[FloatArray]:
    """Start parameter vectors [f, rvec, C], the most promising first, from distinct table positions.

    The angle between the rays to two points is the same seen from the world and from the camera, so a
    position and a focal length can be scored without any rotation: the focal length of each position is the
    one that best matches those angles (a grid). Only the best positions get their Kabsch rotation and a
    reprojection score (truncated, plus the roll prior)."""
    pp = np.array([image_wh[0] / 2, image_wh[1] / 2])
    positions = prior_positions()
    focals = _FOCAL_GRID * reference_scale(image_wh)
    rays = world[None] - positions[:, None]  # (P, N, 3)
    world_dirs = rays / np.linalg.norm(rays, axis=2, keepdims=True)
    image_dirs = _image_rays(pixels, pp, focals)  # (F, N, 3)
    # the angle stage on the most confident points only: its (P, F, pairs) array grows with the square
    top = np.sort(np.argsort(-weights, kind="stable")[:_ANGLE_POINTS])
    i, j = (top[k] for k in np.triu_indices(len(top), 1))
    pair_w = weights[i] * weights[j]
    ang_world = _pair_angles(world_dirs, i, j)  # (P, Q)
    ang_image = _pair_angles(image_dirs, i, j)  # (F, Q)
    # angle mismatch in pixels at the image centre (f * dtheta), truncated against outlier pairs
    # (float32: this (P, F, pairs) array, ~1.8M numbers, is the search's only big one: made once, worked in place)
    mismatch = ang_world[:, None, :].astype(np.float32) - ang_image[None].astype(np.float32)
    mismatch *= focals[None, :, None].astype(np.float32)
    tau = config.rescue_inlier_px
    np.abs(mismatch, out=mismatch)
    np.minimum(mismatch, tau, out=mismatch)
    np.square(mismatch, out=mismatch)
    angle_cost = np.einsum("pfq,q->pf", mismatch, pair_w.astype(np.float32))
    best_f = np.argmin(angle_cost, axis=1)
    order = np.argsort(angle_cost[np.arange(len(positions)), best_f], kind="stable")[: 8 * _CANDIDATES]
    f_sel = focals[best_f[order]]
    dirs_sel = world_dirs[order]
    w_sel = np.broadcast_to(weights, (len(order), len(weights)))
    centred = pixels - pp
    for _ in range(4):  # alternate Kabsch and the closed-form focal length on the points explained so far
        rot = _kabsch(dirs_sel, _image_rays(pixels, pp, f_sel), w_sel)
        cam = np.einsum("pij,pnj->pni", rot, dirs_sel)
        with np.errstate(divide="ignore", invalid="ignore"):  # NaN behind the camera
            q = cam[..., :2] / np.where(cam[..., 2] > 1e-6, cam[..., 2], np.nan)[..., None]
        q0 = np.nan_to_num(q, nan=0.0)
        num = np.einsum("pn,pnk,nk->p", w_sel, q0, centred)
        den = np.einsum("pn,pnk,pnk->p", w_sel, q0, q0)
        f_sel = np.where(den > 0, np.clip(num / np.where(den > 0, den, 1.0), focals[0], focals[-1]), f_sel)
        err = np.nan_to_num(np.linalg.norm(f_sel[:, None, None] * q - centred, axis=2), nan=np.inf)
        inl = err < 3 * tau
        w_sel = np.where(inl.sum(axis=1, keepdims=True) >= 3, weights * inl, w_sel)
    cost = np.sum(weights * np.minimum(err, tau) ** 2, axis=1)
    chosen: list[FloatArray] = []
    for k in np.argsort(cost, kind="stable"):
        c = positions[order[k]]
        if any(np.linalg.norm(c - x[4:7]) < 5.0 for x in chosen):
            continue
        chosen.append(np.concatenate([[f_sel[k]], rotation_vectors(rot[k]), c]))
        if len(chosen) == _CANDIDATES:
            break
    return chosen


def _robust(r: FloatArray, scale: float) -> FloatArray:
    """Residuals whose squares are the soft-L1 loss of ``r`` (so priors can stay quadratic beside them)."""
    return np.sign(r) * scale * np.sqrt(2.0 * (np.sqrt(1.0 + (r / scale) ** 2) - 1.0))


def _refine(
    x0: FloatArray,
    world: FloatArray,
    pixels: FloatArray,
    weights: FloatArray,
    image_wh: tuple[int, int],
    config: SolverConfig,
) -> tuple[float, FloatArray]:
    """Least squares over [f, rvec, C] with the table position as a Gaussian prior, on the points the start
    explains within 3 ``rescue_inlier_px`` (a soft loss still follows far outliers); (total cost, x)."""
    from scipy.optimize import least_squares  # imported here: `import pitchcal` stays light
    pp = np.array([image_wh[0] / 2, image_wh[1] / 2])
    err0 = np.nan_to_num(np.linalg.norm(project_params(x0[None], 0, pp, world)[0] - pixels, axis=1), nan=np.inf)
    keep = err0 < 3 * config.rescue_inlier_px
    if keep.sum() < 3:
        return float("inf"), x0
    world, pixels, weights = world[keep], pixels[keep], weights[keep]
    c0 = x0[4:7].copy()
    sigma_c = config.pose_prior_sigma_m
    roll_sigma = math.sin(math.radians(max(config.roll_prior_deg, 0.05)))
    sw = np.sqrt(weights)

    def residuals_batch(xb: FloatArray) -> FloatArray:
        rot = param_rotations(xb)  # one rotation per row serves the projection and the roll prior
        uv = project_params(xb, 0, pp, world, rot)
        r = (np.nan_to_num(uv - pixels, nan=1e3) * sw[:, None]).reshape(len(xb), -1)
        roll = roll_sines(xb, rot) / roll_sigma
        return np.concatenate([_robust(r, config.refine_loss_scale_px), (xb[:, 4:7] - c0) / sigma_c, roll], axis=1)

    fun, jac = fd_problem(residuals_batch)  # forward differences in one batched evaluation
    scale = np.concatenate([[0.01 * x0[0]], [0.01] * 3, [0.5] * 3])
    try:
        sol = least_squares(fun, x0, jac=jac, x_scale=scale, max_nfev=config.refine_max_nfev, method="trf")
    except (ValueError, np.linalg.LinAlgError):
        return float("inf"), x0
    dropped = 2 * float(_robust(np.array(config.rescue_inlier_px), config.refine_loss_scale_px)) ** 2
    return float(np.sum(sol.fun**2)) + dropped * int((~keep).sum()), sol.x


def _degenerate(points: PointSet, config: SolverConfig) -> FailReason | None:
    """Point sets no prior should be trusted with: collinear in space, or all on one goal plane (whose
    camera the goal frame alone would have to carry)."""
    world = points.world
    s = np.linalg.svd(world - world.mean(axis=0), compute_uv=False)
    if s[1] / math.sqrt(len(world)) < config.min_spread_m:
        return FailReason.DEGENERATE_PLANE
    for plane in (Plane.GOAL_LEFT, Plane.GOAL_RIGHT):
        if points.on_plane(plane).count == points.count:
            return FailReason.DEGENERATE_PLANE
    return None


def fit_camera_pose_prior(points: PointSet, image_wh: tuple[int, int], config: SolverConfig) -> Fit | FailReason:
    """A plausible camera for at least ``config.pose_prior_min_points`` keypoints (any planes, not collinear, not
    all on one goal plane), from the real camera positions (see the module docstring). Its ``used`` points are
    those it explains within ``config.rescue_inlier_px``.

    Returns:
        A :class:`Fit` named ``"pose-prior"``, or TOO_FEW_POINTS / DEGENERATE_PLANE / RMSE_TOO_HIGH when no
        candidate explains enough points.
    """
    n_min = max(config.pose_prior_min_points, 3)
    if points.count < n_min:
        return FailReason.TOO_FEW_POINTS
    problem = _degenerate(points, config)
    if problem is not None:
        return problem
    world, pixels = points.world, points.image
    weights = np.clip(points.confidence[points.mask], 1e-3, 1.0)
    best: tuple[float, Camera, np.ndarray] | None = None
    for x0 in _grid_search(world, pixels, weights, image_wh, config):
        cost, x = _refine(x0, world, pixels, weights, image_wh, config)
        if not np.isfinite(cost) or (best is not None and cost >= best[0]):
            continue
        cam = camera_from_params(x, 0, np.array([image_wh[0] / 2, image_wh[1] / 2]))
        if camera_problem(cam, config) is not None:
            continue
        err = np.nan_to_num(cam.reprojection_errors(world, pixels), nan=np.inf)
        inl = err < config.rescue_inlier_px
        if inl.sum() < n_min:
            continue
        best = (cost, cam, inl)
    if best is None:
        return FailReason.RMSE_TOO_HIGH
    used = np.zeros_like(points.mask)
    used[points.indices[best[2]]] = True
    cam = best[1]
    return Fit(cam, "pose-prior", mean_error(cam, points.with_mask(used)), used)
